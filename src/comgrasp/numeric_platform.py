"""What decides the last bits of a computation here: CPU kind, numeric libraries and their kernels.

The twin's sessions are the same bytes only where this descriptor is the same (the contract in
docs/determinism.md); ``scripts/fixtures.sh`` stores it beside the committed fixtures so the
tests know whether a byte-for-byte regeneration is promised on the machine they run on.
``python -m comgrasp.numeric_platform`` prints it as canonical JSON.
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import platform
from typing import Any

#: Replayed stability metrics agree with the recorded ones within these on another platform
#: (docs/determinism.md); on the same platform they are the same bits.
REPLAY_TOLERANCE_DEG = 1e-9
REPLAY_TOLERANCE_M = 1e-12

#: Distributions whose compiled kernels produce the twin's numbers.
_LIBRARIES = ("numpy", "scipy", "numba", "llvmlite", "mujoco", "open3d", "trimesh")


def numpy_simd_targets() -> tuple[list[str], dict[str, bool]]:
    """numpy's dispatchable SIMD targets and the CPU features it found (after disabling)."""
    import importlib

    try:
        umath = importlib.import_module("numpy._core._multiarray_umath")
    except ImportError:  # numpy 1.x
        umath = importlib.import_module("numpy.core._multiarray_umath")
    return list(umath.__cpu_dispatch__), dict(umath.__cpu_features__)


def _numpy_simd() -> list[str]:
    """numpy's dispatched SIMD targets in use (after ``NPY_DISABLE_CPU_FEATURES``)."""
    dispatch, features = numpy_simd_targets()
    return sorted(name for name in dispatch if features.get(name))


def _blas() -> list[str]:
    """Each BLAS/LAPACK library loaded by numpy, with the kernel set it picked for this CPU."""
    from threadpoolctl import threadpool_info

    return sorted(
        f"{i.get('internal_api')} {i.get('version')} {i.get('architecture', '')}".strip()
        for i in threadpool_info()
        if i.get("user_api") == "blas"
    )


def _numba_cpu() -> str:
    name = os.environ.get("NUMBA_CPU_NAME")
    if name:
        return name
    import llvmlite.binding as llvm

    return str(llvm.get_host_cpu_name())


def _version(dist: str) -> str:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return "absent"


def numeric_platform() -> dict[str, Any]:
    """The CPU kind and numeric stack, as plain JSON values (no paths, no host names)."""
    import numpy  # noqa: F401  (load both BLAS libraries that threadpoolctl reports)
    import scipy.linalg  # noqa: F401

    return {
        "machine": platform.machine(),
        "libc": " ".join(platform.libc_ver()),
        "python": platform.python_version(),
        "numpy_simd": _numpy_simd(),
        "blas": _blas(),
        "numba_cpu": _numba_cpu(),
        "libraries": {name: _version(name) for name in _LIBRARIES},
    }


def platform_differences(recorded: dict[str, Any], current: dict[str, Any]) -> list[str]:
    """``key: recorded -> current`` for every part that differs (empty: the same platform)."""
    keys = sorted(set(recorded) | set(current))
    return [
        f"{k}: {recorded.get(k)!r} -> {current.get(k)!r}"
        for k in keys
        if recorded.get(k) != current.get(k)
    ]


def main() -> None:
    """Print the descriptor as canonical JSON (sorted keys, one line)."""
    print(json.dumps(numeric_platform(), sort_keys=True))


if __name__ == "__main__":
    main()
