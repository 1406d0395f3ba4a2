"""Emulating another CPU kind on this machine, for the determinism checks (docs/determinism.md)."""

from __future__ import annotations

import os

from comgrasp.numeric_platform import numeric_platform, numpy_simd_targets


def other_cpu_environment() -> dict[str, str]:
    """This environment with numpy SIMD targets off, another OpenBLAS kernel, generic numba."""
    blas = " ".join(numeric_platform()["blas"])
    env = dict(os.environ)
    env["NPY_DISABLE_CPU_FEATURES"] = " ".join(numpy_simd_targets()[0])
    env["OPENBLAS_CORETYPE"] = "Nehalem" if "Prescott" in blas else "Prescott"
    env["NUMBA_CPU_NAME"] = "generic"
    return env
