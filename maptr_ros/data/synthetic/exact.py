"""Float64 arithmetic for the synthetic ground truth whose bits do not depend on the CPU.

numpy picks SIMD kernels for ``sin``/``cos``/``tan``/``arctan2``/``power`` per CPU (AVX-512 machines
get other last bits than AVX2 ones), and ``@``/``np.dot``/``np.convolve`` go through BLAS, whose
kernels differ per CPU model in summation order and fused multiply-adds. The functions here avoid
both: transcendentals are evaluated element by element with the C library's scalar functions (the
``math`` module), products and sums are written out as plain IEEE multiplications and additions.
"""

from __future__ import annotations

import math

import numpy as np


def _elementwise(fn, *args) -> np.ndarray | float:
    arrays = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in args))
    if arrays[0].ndim == 0:
        return float(fn(*(float(a) for a in arrays)))
    flat = [a.ravel().tolist() for a in arrays]
    return np.array([fn(*v) for v in zip(*flat)], dtype=np.float64).reshape(arrays[0].shape)


def cos(x):
    """cos of ``x`` (any shape; a float for a scalar)."""
    return _elementwise(math.cos, x)


def sin(x):
    """sin of ``x`` (any shape; a float for a scalar)."""
    return _elementwise(math.sin, x)


def tan(x):
    """tan of ``x`` (any shape; a float for a scalar)."""
    return _elementwise(math.tan, x)


def arctan2(y, x):
    """The angle of (x, y) in radians, elementwise over the broadcast of ``y`` and ``x``."""
    return _elementwise(math.atan2, y, x)


def cube(x) -> np.ndarray:
    """``x * x * x`` (numpy's ``x ** 3`` is a per-CPU SIMD ``pow``)."""
    x = np.asarray(x, dtype=np.float64)
    return x * x * x


def dot2(a, b) -> float:
    """a . b of two 2-vectors, as a[0] b[0] + a[1] b[1]."""
    return float(a[0]) * float(b[0]) + float(a[1]) * float(b[1])


def matmul(a, b) -> np.ndarray:
    """a @ b of small matrices (..., n, k) @ (..., k, m), summed over k in order."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    out = a[..., :, 0, None] * b[..., 0, None, :]
    for j in range(1, a.shape[-1]):
        out = out + a[..., :, j, None] * b[..., j, None, :]
    return out


def moving_average(x: np.ndarray, n: int) -> np.ndarray:
    """The mean of every window of ``n`` samples of ``x`` (M,) padded by its edge values: (M - n + 1 +
    2 (n // 2),), the "valid" convolution with ``ones(n) / n`` summed in order."""
    padded = np.pad(np.asarray(x, dtype=np.float64), n // 2, mode="edge")
    m = len(padded) - n + 1
    w = 1.0 / n
    out = padded[:m] * w
    for j in range(1, n):
        out = out + padded[j : j + m] * w
    return out
