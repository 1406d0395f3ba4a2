"""PointCloud2 point records (x, y, z float32 [+ packed rgb]) in one compiled pass.

Why: interleaving a D415 cloud (407 k points) into 16-byte records with numpy takes five
strided passes over the 6.5 MB output, and ``is_dense`` needs one more over the points; that
was the recorder's largest cost after the disk itself. One numba loop writes each record once
and notes any NaN on the way. Words are stored in the host's byte order, so the kernels are
used on little-endian hosts only (``COMPILED_PACKING``); elsewhere ``ros_messages`` keeps its
numpy path. numba is imported and the kernels loaded at their first use (or
:func:`warm_up_packing`): they cost the process about 100 MB resident, which a live
recording of clouds already in the session's layout never needs.
"""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable
from typing import Any, Final

import numpy as np
from numpy.typing import NDArray

#: The kernels write native 32-bit words, which are the little-endian bytes only here.
COMPILED_PACKING: Final = sys.byteorder == "little"


def _is_nan_word_py(word: np.uint32) -> bool:
    # a float32 is NaN when its exponent bits are all set and its mantissa is not zero
    return bool((word & np.uint32(0x7FFFFFFF)) > np.uint32(0x7F800000))


def _pack_rgb_records_py(
    xyz: NDArray[np.uint32], rgb: NDArray[np.uint8], out: NDArray[np.uint32]
) -> bool:
    """out[4i:4i+3] = the xyz words, out[4i+3] = 0x00RRGGBB (bytes B, G, R, 0); any NaN."""
    n = rgb.shape[0] // 3
    has_nan = False
    for i in range(n):
        x, y, z = xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2]
        out[4 * i] = x
        out[4 * i + 1] = y
        out[4 * i + 2] = z
        has_nan |= _is_nan_word(x) | _is_nan_word(y) | _is_nan_word(z)
        r = np.uint32(rgb[3 * i])
        g = np.uint32(rgb[3 * i + 1])
        b = np.uint32(rgb[3 * i + 2])
        out[4 * i + 3] = (r << 16) | (g << 8) | b
    return has_nan


def _copy_words_py(xyz: NDArray[np.uint32], out: NDArray[np.uint32]) -> bool:
    """out = xyz; any NaN."""
    has_nan = False
    for i in range(xyz.shape[0]):
        word = xyz[i]
        out[i] = word
        has_nan |= _is_nan_word(word)
    return has_nan


#: The kernels call this by its global name: the compiled one once :func:`_kernels` ran.
_is_nan_word: Any = _is_nan_word_py


@functools.cache
def _kernels() -> tuple[Callable[..., bool], Callable[..., bool]]:
    """The compiled (pack_rgb_records, copy_words), from numba's cache or compiled now."""
    global _is_nan_word
    import numba

    _is_nan_word = numba.njit(cache=True, nogil=True, inline="always")(_is_nan_word_py)
    pack = numba.njit(cache=True, nogil=True)(_pack_rgb_records_py)
    copy = numba.njit(cache=True, nogil=True)(_copy_words_py)
    return pack, copy


def pack_records(
    points: NDArray[np.floating], rgb: NDArray[np.uint8] | None, out: NDArray[np.uint8]
) -> bool:
    """Write the records of ``points`` (N x 3) and ``rgb`` (N x 3 uint8 or None) into ``out``
    (16 or 12 bytes per point, 4-byte aligned); return True when a coordinate is NaN."""
    xyz = np.ascontiguousarray(points, dtype=np.float32).reshape(-1).view(np.uint32)
    n = xyz.size // 3
    step = 12 if rgb is None else 16
    if out.size != step * n or out.ctypes.data % 4:
        msg = f"out must be {step * n} bytes, 4-byte aligned, for {n} points; got {out.size}"
        raise ValueError(msg)
    words = out.view(np.uint32)
    pack, copy = _kernels()
    if rgb is None:
        return bool(copy(xyz, words))
    colour = np.ascontiguousarray(rgb, dtype=np.uint8).reshape(-1)
    if colour.size != xyz.size:
        msg = f"{colour.size // 3} colours for {n} points"
        raise ValueError(msg)
    return bool(pack(xyz, colour, words))


def warm_up_packing() -> None:
    """Load the compiled kernels (from numba's cache, or compile them) with a one-point cloud."""
    if COMPILED_PACKING:
        point = np.zeros((1, 3), dtype=np.float32)
        pack_records(point, np.zeros((1, 3), dtype=np.uint8), np.empty(16, dtype=np.uint8))
        pack_records(point, None, np.empty(12, dtype=np.uint8))


__all__ = ["COMPILED_PACKING", "pack_records", "warm_up_packing"]
