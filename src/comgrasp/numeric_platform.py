"""What decides the last bits of a computation here: CPU kind, numeric libraries and their kernels.

The twin's sessions are the same bytes only where this descriptor is the same (the contract in
docs/determinism.md); ``scripts/fixtures.sh`` stores it beside the committed fixtures so the
tests know whether a byte-for-byte regeneration is promised on the machine they run on.
``python -m comgrasp.numeric_platform`` prints it as canonical JSON.

The fixtures are made under :data:`FIXTURE_ENV`: numpy limited to its AVX2 targets, OpenBLAS
on its Haswell kernels and numba compiling for a generic x86-64. Those three are what an
environment variable can set, so any machine whose CPU has at least the fixtures' native
instruction set (``native_isa``: what MuJoCo's and Embree's own dispatch see) can produce the
fixtures' bits, whatever numpy, OpenBLAS and numba would pick on it by themselves.
``python -m comgrasp.numeric_platform --fixture-env`` prints the variables as ``NAME=VALUE``.
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import platform
import sys
from typing import Any

#: Replayed stability metrics agree with the recorded ones within these on another platform
#: (docs/determinism.md); on the same platform they are the same bits.
REPLAY_TOLERANCE_DEG = 1e-9
REPLAY_TOLERANCE_M = 1e-12

#: The numeric settings the fixtures are made under (see the module's docstring). numpy >= 2.4
#: names its AVX-512 group X86_V4 and ignores the older names; both are listed for older ones.
FIXTURE_ENV: dict[str, str] = {
    "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR AVX512F AVX512CD AVX512_SKX "
    "AVX512_CLX AVX512_CNL",
    "OPENBLAS_CORETYPE": "Haswell",
    "NUMBA_CPU_NAME": "generic",
}

#: x86-64 micro-architecture levels by the CPU features each needs (the psABI's table), highest
#: first; the level is what the libraries that dispatch on their own (Embree in open3d, MuJoCo)
#: can choose from, and no environment variable changes it.
_X86_LEVELS: tuple[tuple[str, frozenset[str]], ...] = (
    ("x86-64-v4", frozenset({"avx512f", "avx512bw", "avx512cd", "avx512dq", "avx512vl"})),
    ("x86-64-v3", frozenset({"avx", "avx2", "bmi", "bmi2", "f16c", "fma", "lzcnt", "movbe"})),
    ("x86-64-v2", frozenset({"cx16", "popcnt", "sse3", "sse4.1", "sse4.2", "ssse3"})),
)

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


def native_isa() -> str:
    """The CPU's instruction-set level (``x86-64-v3``, ...; the machine name elsewhere).

    Read from LLVM's view of the host, which no environment variable of numpy, OpenBLAS or
    numba changes; a level needs all the levels below it too.
    """
    machine = platform.machine()
    if machine not in ("x86_64", "AMD64"):
        return machine
    import llvmlite.binding as llvm

    have = {name.lstrip("+") for name, on in llvm.get_host_cpu_features().items() if on}
    level = "x86-64"
    for name, needs in reversed(_X86_LEVELS):  # lowest first: a level needs those below it
        if not needs <= have:
            break
        level = name
    return level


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
        "native_isa": native_isa(),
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


def main(argv: list[str] | None = None) -> None:
    """Print the descriptor as canonical JSON (sorted keys, one line), or ``--fixture-env``."""
    args = sys.argv[1:] if argv is None else argv
    if args == ["--fixture-env"]:
        for name, value in FIXTURE_ENV.items():
            print(f"{name}={value}")
        return
    print(json.dumps(numeric_platform(), sort_keys=True))


if __name__ == "__main__":
    main()
