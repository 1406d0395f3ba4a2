"""The determinism contract of docs/determinism.md, checked so that it can fail on this machine.

1. The stability measurement uses no CPU-dispatched kernel (no BLAS/LAPACK call, no numpy
   transcendental ufunc): an AST check of the modules it runs.
2. Its replay gives the same bits on an emulated other CPU kind: numpy's dispatched SIMD targets
   switched off (``NPY_DISABLE_CPU_FEATURES``), OpenBLAS forced to another kernel set
   (``OPENBLAS_CORETYPE``) and numba compiling for a generic x86-64 (``NUMBA_CPU_NAME``).
"""

from __future__ import annotations

import ast
import inspect
import json
import subprocess
import sys
import textwrap
from pathlib import Path
from types import ModuleType

import numpy as np
import polars as pl
import pytest

from comgrasp import numerics, transforms
from comgrasp.analysis import clouds, stability, tf_buffer
from comgrasp.analysis.stability.replay import remeasure_table
from comgrasp.numeric_platform import numeric_platform
from cpu_kinds import other_cpu_environment

#: numpy functions whose kernels differ between CPU kinds (BLAS/LAPACK, SVML transcendentals).
DISPATCHED = {
    "dot", "vdot", "inner", "matmul", "einsum", "tensordot", "outer_product",
    "sin", "cos", "tan", "arcsin", "arccos", "arctan", "arctan2", "sinh", "cosh", "tanh",
    "exp", "exp2", "expm1", "log", "log2", "log10", "log1p", "power", "cbrt", "hypot",
}  # fmt: skip
#: What the measurement runs: whole modules, and the functions it calls from transforms.
MEASUREMENT_MODULES: tuple[ModuleType, ...] = (clouds, stability, tf_buffer, numerics)
MEASUREMENT_TRANSFORMS = ("matrix_from_quat", "quat_from_matrix", "matrix_from_tq", "invert")

METRICS = ("theta_deg", "z_m", "delta_theta_deg", "delta_z_m", "n_lift")


def _dispatched_calls(source: str, where: str) -> list[str]:
    found: list[str] = []
    for node in ast.walk(ast.parse(textwrap.dedent(source))):
        if isinstance(node, ast.BinOp) and isinstance(node.op, ast.MatMult):
            found.append(f"{where}:{node.lineno}: '@' (BLAS)")
        if isinstance(node, ast.Attribute):
            chain = ast.unparse(node)
            if chain.startswith(("np.linalg.", "numpy.linalg.")):
                found.append(f"{where}:{node.lineno}: {chain} (LAPACK)")
            elif chain.startswith(("np.", "numpy.")) and chain.split(".")[-1] in DISPATCHED:
                found.append(f"{where}:{node.lineno}: {chain} (CPU-dispatched)")
    return found


def test_the_measurement_uses_no_cpu_dispatched_kernel() -> None:
    found: list[str] = []
    for module in MEASUREMENT_MODULES:
        found += _dispatched_calls(inspect.getsource(module), module.__name__)
    for name in MEASUREMENT_TRANSFORMS:
        found += _dispatched_calls(inspect.getsource(getattr(transforms, name)), name)
    assert not found, "\n".join(found)


def test_the_check_finds_what_it_looks_for() -> None:
    source = "import numpy as np\ny = a @ b\nw, v = np.linalg.eigh(c)\nt = np.arctan2(y, x)\n"
    assert len(_dispatched_calls(source, "m")) == 3


def test_eigh_symmetric3_matches_lapack_and_is_exactly_reproducible() -> None:
    rng = np.random.default_rng(7)
    for _ in range(200):
        x = rng.normal(size=(40, 3)) * rng.uniform(1e-4, 1.0, size=3)
        cov = x.T @ x / 40
        values, vectors = numerics.eigh_symmetric3(cov)
        ref_values, ref_vectors = np.linalg.eigh(cov)
        scale = float(np.abs(ref_values).max())
        assert np.abs(values - ref_values).max() <= 1e-13 * scale
        assert np.abs(np.abs(np.sum(vectors * ref_vectors, axis=0)) - 1.0).max() < 1e-12
        assert np.abs(cov @ vectors - vectors * values).max() <= 1e-13 * scale
        assert (vectors[np.abs(vectors).argmax(axis=0), range(3)] > 0).all()  # sign rule
    degenerate = numerics.eigh_symmetric3(np.diag([2.0, 1.0, 1.0]))
    assert degenerate[0].tolist() == [1.0, 1.0, 2.0]
    assert np.isnan(numerics.eigh_symmetric3(np.full((3, 3), np.nan))[0]).all()
    with pytest.raises(ValueError, match="3 x 3"):
        numerics.eigh_symmetric3(np.eye(2))


def test_small_products_equal_numpy_within_rounding() -> None:
    rng = np.random.default_rng(3)
    a, b, v = rng.normal(size=(4, 4)), rng.normal(size=(4, 4)), rng.normal(size=4)
    np.testing.assert_allclose(numerics.matmul(a, b), a @ b, rtol=1e-14, atol=1e-14)
    np.testing.assert_allclose(numerics.matvec(a, v), a @ v, rtol=1e-14, atol=1e-14)
    assert numerics.norm(v) == pytest.approx(float(np.linalg.norm(v)), rel=1e-15)
    with pytest.raises(ValueError, match="matmul of shapes"):
        numerics.matmul(a, np.eye(3))


REPLAY_SCRIPT = """
import json, sys
from pathlib import Path
from comgrasp.analysis.stability.replay import remeasure_table
from comgrasp.numeric_platform import numeric_platform
sessions = [Path(p) for p in sys.argv[2:]]
remeasure_table(sessions, workers=1).write_parquet(sys.argv[1])
print(json.dumps(numeric_platform()))
"""


@pytest.mark.slow
def test_replay_gives_the_same_bits_on_an_emulated_other_cpu_kind(
    repo_root: Path, tmp_path: Path
) -> None:
    sessions = sorted((repo_root / "datasets" / "fixtures").iterdir())
    assert sessions, "datasets/fixtures/ is empty: run make fixtures"
    out = tmp_path / "other_cpu.parquet"
    done = subprocess.run(
        [sys.executable, "-c", REPLAY_SCRIPT, str(out), *map(str, sessions)],
        env=other_cpu_environment(),
        capture_output=True,
        text=True,
        timeout=240,
        check=False,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    emulated = json.loads(done.stdout.strip().splitlines()[-1])
    here = numeric_platform()
    assert emulated["numba_cpu"] == "generic"
    assert emulated["blas"] != here["blas"], "OPENBLAS_CORETYPE had no effect"
    assert not emulated["numpy_simd"], "NPY_DISABLE_CPU_FEATURES had no effect"

    local = remeasure_table(sessions, workers=1)
    other = pl.read_parquet(out)
    assert local.height == other.height > 0
    for name in METRICS:
        a, b = local[name].to_numpy(), other[name].to_numpy()
        if a.dtype.kind == "f":  # bits, so NaN == NaN and -0.0 != 0.0
            a, b = a.view(np.uint64), b.view(np.uint64)
        np.testing.assert_array_equal(a, b, err_msg=name)
