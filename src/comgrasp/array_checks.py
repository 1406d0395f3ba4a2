"""The shape checks of the arrays every layer hands on: 4 x 4 transforms and 3-D point clouds.

One check each, written once, so a bad array gets the same one-line ValueError (naming the
argument) wherever it enters: the twin, the recorder, the planner or the analysis.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def matrix4(
    value: npt.ArrayLike, name: str, *, noun: str = "transform", finite: bool = True
) -> FloatArray:
    """``value`` as a float64 4 x 4 array.

    ValueError ``<name> must be a finite 4 x 4 <noun>, got shape (..)`` when it is not 4 x 4
    or (with ``finite``, the default) holds a NaN or an infinity.
    """
    m = np.asarray(value, dtype=np.float64)
    if m.shape != (4, 4) or (finite and not np.all(np.isfinite(m))):
        qualifier = "finite " if finite else ""
        msg = f"{name} must be a {qualifier}4 x 4 {noun}, got shape {m.shape}"
        raise ValueError(msg)
    return m


def points3(value: object, name: str = "points", *, floating: bool = False) -> NDArray[Any]:
    """``value`` as an array of 3-D points, organized (H, W, 3) or (N, 3), not copied.

    ValueError naming ``name`` for another shape, and (with ``floating``) for a dtype that
    is not floating point; NaN holes are allowed.
    """
    arr = np.asarray(value)
    if arr.ndim not in (2, 3) or arr.shape[-1] != 3:
        msg = f"{name} must be (H, W, 3) or (N, 3), got shape {arr.shape}"
        raise ValueError(msg)
    if floating and not np.issubdtype(arr.dtype, np.floating):
        msg = f"{name} must be floating point, got dtype {arr.dtype}"
        raise ValueError(msg)
    return arr


__all__ = ["matrix4", "points3"]
