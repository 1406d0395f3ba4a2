"""Stability settings beyond the seed: off by default, out of the seed's configs."""

from __future__ import annotations

import pytest

from comgrasp.dataset.stability_params import StabilityParams


def test_the_refit_slab_is_off_by_default_and_kept_out_of_the_seeds_config() -> None:
    import numpy as np

    from comgrasp.analysis.stability.measure import refit_slab

    assert "refit_slab_m" not in StabilityParams().to_dict()  # the seed's configs' bytes
    on = StabilityParams(refit_slab_m=0.0015)
    assert on.to_dict()["refit_slab_m"] == 0.0015
    assert StabilityParams.from_dict(on.to_dict()) == on
    with pytest.raises(ValueError, match="refit_slab_m"):
        StabilityParams(refit_slab_m=-0.001)
    # a face on z = 0 with an edge fringe 2.5 mm above it: inside the 3 mm slab of a first
    # plane, outside a 1.5 mm slab around the refit
    rng = np.random.default_rng(0)
    face = np.column_stack([rng.uniform(-0.05, 0.05, (800, 2)), rng.normal(0, 2e-4, 800)])
    fringe = np.column_stack(
        [rng.uniform(0.04, 0.05, 100), rng.uniform(-0.05, 0.05, 100), np.full(100, 0.0025)]
    )
    points = np.vstack([face, fringe])
    mask = refit_slab(points, (0.0, 0.0, 1.0, 0.0), 0.0015)
    assert mask[:800].mean() > 0.99 and not mask[800:].any()
