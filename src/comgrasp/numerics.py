"""Small linear algebra whose bits do not depend on the CPU kind.

numpy hands ``@``, ``np.linalg.norm`` and ``np.linalg.eigh`` to OpenBLAS/LAPACK, which pick
their kernels at run time from the CPU (Haswell, SkylakeX with AVX-512, Zen, ...); the kernels
add products in different orders and with or without fused multiply-adds, so the last bits of
a 4 x 4 transform product or of a 3 x 3 eigenvector differ between machines. The stability
measurement feeds such values into the recorded metrics, so it uses these functions instead:
only IEEE-754 additions, multiplications, divisions and square roots (correctly rounded on
every CPU), evaluated in a fixed order. See docs/determinism.md.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

#: Jacobi sweeps before giving up (a 3 x 3 matrix converges in 4-6; more means NaN/inf input).
_MAX_SWEEPS = 50


def matmul(a: FloatArray, b: FloatArray) -> FloatArray:
    """``a @ b`` for small matrices, summed over the inner index in order (no BLAS)."""
    x = np.asarray(a, dtype=np.float64)
    y = np.asarray(b, dtype=np.float64)
    if x.ndim != 2 or y.ndim != 2 or x.shape[1] != y.shape[0]:
        msg = f"matmul of shapes {x.shape} and {y.shape}"
        raise ValueError(msg)
    out = x[:, 0:1] * y[0:1, :]
    for k in range(1, x.shape[1]):
        out = out + x[:, k : k + 1] * y[k : k + 1, :]
    return np.asarray(out, dtype=np.float64)


def matvec(a: FloatArray, v: FloatArray) -> FloatArray:
    """``a @ v`` for a small matrix and a vector, summed in order (no BLAS)."""
    x = np.asarray(a, dtype=np.float64)
    y = np.asarray(v, dtype=np.float64)
    if x.ndim != 2 or y.shape != (x.shape[1],):
        msg = f"matvec of shapes {x.shape} and {y.shape}"
        raise ValueError(msg)
    out = x[:, 0] * y[0]
    for k in range(1, x.shape[1]):
        out = out + x[:, k] * y[k]
    return np.asarray(out, dtype=np.float64)


def dot(a: FloatArray, b: FloatArray) -> float:
    """Dot product of two short vectors, summed left to right (no BLAS)."""
    total = 0.0
    for x, y in zip(np.asarray(a, dtype=np.float64).tolist(), np.asarray(b).tolist(), strict=True):
        total += x * y
    return total


def norm(v: FloatArray) -> float:
    """Euclidean norm of a short vector: ``sqrt(dot(v, v))``."""
    return math.sqrt(dot(v, v))


def eigh_symmetric3(matrix: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Eigenvalues (ascending) and unit eigenvectors (columns) of a symmetric 3 x 3 matrix.

    Cyclic Jacobi rotations (Golub and Van Loan, Algorithm 8.5.3) in Python floats: accurate to a
    few ulps like LAPACK's ``dsyevd``, and the same bits on every CPU. Each eigenvector's largest
    component is made positive, so the sign does not depend on the rotation sequence.
    Non-finite input gives NaN.
    """
    m = np.asarray(matrix, dtype=np.float64)
    if m.shape != (3, 3):
        msg = f"eigh_symmetric3 needs a 3 x 3 matrix, got shape {m.shape}"
        raise ValueError(msg)
    if not np.all(np.isfinite(m)):
        return np.full(3, np.nan), np.full((3, 3), np.nan)
    a = [[float(m[i][j]) for j in range(3)] for i in range(3)]
    v = [[1.0 if i == j else 0.0 for j in range(3)] for i in range(3)]
    for _ in range(_MAX_SWEEPS):
        off = a[0][1] * a[0][1] + a[0][2] * a[0][2] + a[1][2] * a[1][2]
        if off == 0.0:
            break
        for p, q in ((0, 1), (0, 2), (1, 2)):
            apq = a[p][q]
            if apq == 0.0:
                continue
            tau = (a[q][q] - a[p][p]) / (2.0 * apq)
            t = (1.0 if tau >= 0.0 else -1.0) / (abs(tau) + math.sqrt(1.0 + tau * tau))
            c = 1.0 / math.sqrt(1.0 + t * t)
            s = t * c
            for k in range(3):  # A <- A J (columns p, q)
                akp, akq = a[k][p], a[k][q]
                a[k][p] = c * akp - s * akq
                a[k][q] = s * akp + c * akq
            for k in range(3):  # A <- J^T A (rows p, q)
                apk, aqk = a[p][k], a[q][k]
                a[p][k] = c * apk - s * aqk
                a[q][k] = s * apk + c * aqk
            a[p][q] = a[q][p] = 0.0
            for k in range(3):  # V <- V J
                vkp, vkq = v[k][p], v[k][q]
                v[k][p] = c * vkp - s * vkq
                v[k][q] = s * vkp + c * vkq
    values = [a[0][0], a[1][1], a[2][2]]
    order = sorted(range(3), key=lambda i: (values[i], i))
    vectors = np.empty((3, 3), dtype=np.float64)
    for col, i in enumerate(order):
        column = [v[0][i], v[1][i], v[2][i]]
        big = max(range(3), key=lambda k: (abs(column[k]), -k))
        sign = -1.0 if column[big] < 0.0 else 1.0
        vectors[:, col] = [sign * x for x in column]
    return np.array([values[i] for i in order], dtype=np.float64), vectors


__all__ = ["dot", "eigh_symmetric3", "matmul", "matvec", "norm"]
