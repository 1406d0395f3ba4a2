"""A lab's own object through the twin: ``objects add`` of a fresh STL, then ``record --sim``
of 25 trials, with the first convex decomposition; then the truth table of docs/twin.md.

Prints the wall time of add + record (fresh catalogue, decomposition included) against the
baseline measured in the same run: the same 25-trial record of the built-in bar_a_center.
``--quick``: the timing only, no truth table.

    PYTHONPATH=src python bench/catalog.py [--quick] [--out DIR]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from comgrasp import wellknown as wk
from comgrasp.catalog import Catalog
from comgrasp.sim.catalog_truth import TRUTH_SEEDS, make_catalog, markdown, truth_table
from comgrasp.sim.cell import TwinConfig, run_twin_session


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    root = args.out or Path(tempfile.mkdtemp(prefix="comgrasp-catalog-"))
    root.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    run_twin_session(TwinConfig(object_id="bar_a_center", trials=25, validate=0, seed=7),
                     root / "baseline", overwrite=True)  # fmt: skip
    baseline = time.perf_counter() - t0
    folder = Path(tempfile.mkdtemp(prefix="catalog-", dir=root))  # fresh: no cached pieces
    t0 = time.perf_counter()
    catalog = make_catalog(folder, root / "stl")  # objects add of three fresh STLs
    run_twin_session(
        TwinConfig(object_id="notched", strategy=wk.STRATEGY_GRID, trials=25, validate=0, seed=7,
                   catalog=catalog),
        root / "fresh", overwrite=True,
    )  # fmt: skip
    fresh = time.perf_counter() - t0
    print(f"baseline: 25 trials of bar_a_center: {baseline:.1f} s")
    print(f"objects add (3 STLs) + 25 trials of a concave lab object, first decomposition: "
          f"{fresh:.1f} s (ratio {fresh / baseline:.2f}; must stay under 60 s)")  # fmt: skip
    if args.quick:
        return
    paths = []
    for obj_name, strategy in (("wedge", wk.STRATEGY_MAJOR_AXIS),
                               ("cylinder", wk.STRATEGY_MAJOR_AXIS),
                               ("notched", wk.STRATEGY_GRID)):  # fmt: skip
        for seed in TRUTH_SEEDS:
            out = root / f"{obj_name}_{seed}"
            if not out.exists():
                run_twin_session(
                    TwinConfig(object_id=obj_name, strategy=strategy, trials=25, validate=5,
                               seed=seed, catalog=Catalog(folder)),
                    out,
                )  # fmt: skip
            paths.append(out)
    print(markdown(truth_table(paths)))


if __name__ == "__main__":
    main()
