"""Exact zero-order-hold discretisation in plain numpy, for the blocks' constructors.

``zoh(A, B, T)`` returns ``(Ad, Bd)`` with ``Ad = exp(A T)`` and
``Bd = int_0^T exp(A s) ds B``, both read off one matrix exponential of the augmented
matrix ``[[A, B], [0, 0]] T`` (Van Loan): what ``control.c2d(sys, T, "zoh")`` computes
(through ``scipy.signal.cont2discrete``), without importing python-control, scipy.signal
or scipy.linalg on a run's path (about a second of start-up) and without a BLAS call
large enough to wake OpenBLAS' worker threads (the matrices here are at most 7 x 7).

:func:`expm` is the scaling-and-squaring Pade method of Al-Mohy and Higham (2009), "A
new scaling and squaring algorithm for the matrix exponential", SIAM J. Matrix Anal.
Appl. 31(3), Algorithm 5.1 (the one ``scipy.linalg.expm`` implements), with the exact
1-norms of the powers of A in place of norm estimates (the matrices are tiny). The Pade
degree m in {3, 5, 7, 9, 13} and the number of squarings come from ``||A^k||^(1/k)``,
not from ``||A||``: the drivetrain's model is badly scaled (``||A T||_1`` ~ 650 at 1 ms
while its fastest mode turns 1.5 rad per step), and bounding by ``||A||`` would square
the result 7 times instead of none and lose 3 digits. ``tests/plant/test_blocks.py`` checks
each block's ``(Ad, Bd)`` against ``control.c2d`` and this function against
``scipy.linalg.expm``.
"""

from __future__ import annotations

import math

import numpy as np

# Higham (2005), Table 2.3: the largest norm for which Pade degree m is accurate to
# double-precision unit roundoff.
_THETA = {3: 1.495585217958292e-2, 5: 2.539398330063230e-1, 7: 9.504178996162932e-1,
          9: 2.097847961257068e0, 13: 5.371920351148152e0}
# 1 / |c_{2m+1}|, the leading coefficient of the Pade error series (Al-Mohy & Higham
# 2009, eq 3.8; the values of scipy.linalg's implementation of the same algorithm)
_C_RECIP = {3: 100800.0, 5: 10059033600.0, 7: 4487938430976000.0,
            9: 5914384781877411840000.0, 13: 113250775606021113483283660800000000.0}

# Pade coefficients b_0..b_m of exp (Higham 2005, eq 2.1 / Algorithm 2.3).
_B = {
    3: (120.0, 60.0, 12.0, 1.0),
    5: (30240.0, 15120.0, 3360.0, 420.0, 30.0, 1.0),
    7: (17297280.0, 8648640.0, 1995840.0, 277200.0, 25200.0, 1512.0, 56.0, 1.0),
    9: (17643225600.0, 8821612800.0, 2075673600.0, 302702400.0, 30270240.0, 2162160.0,
        110880.0, 3960.0, 90.0, 1.0),
    13: (64764752532480000.0, 32382376266240000.0, 7771770303897600.0,
         1187353796428800.0, 129060195264000.0, 10559470521600.0, 670442572800.0,
         33522128640.0, 1323241920.0, 40840800.0, 960960.0, 16380.0, 182.0, 1.0),
}


def _pade(a: np.ndarray, m: int, a2: np.ndarray, a4: np.ndarray,
          a6: np.ndarray) -> np.ndarray:
    b = _B[m]
    eye = np.eye(a.shape[0])
    if m == 13:
        u = a @ (a6 @ (b[13] * a6 + b[11] * a4 + b[9] * a2)
                 + b[7] * a6 + b[5] * a4 + b[3] * a2 + b[1] * eye)
        v = (a6 @ (b[12] * a6 + b[10] * a4 + b[8] * a2)
             + b[6] * a6 + b[4] * a4 + b[2] * a2 + b[0] * eye)
    else:
        powers = [eye, a2, a4, a6, a4 @ a4][: m // 2 + 1]
        u = a @ sum(b[2 * k + 1] * powers[k] for k in range(m // 2 + 1))
        v = sum(b[2 * k] * powers[k] for k in range(m // 2 + 1))
    return np.linalg.solve(v - u, v + u)


def _norm1(a: np.ndarray) -> float:
    return float(np.abs(a).sum(axis=0).max())


def _ell(a: np.ndarray, m: int) -> int:
    """Extra squarings that keep Pade degree m's truncation error below the unit
    roundoff for this (possibly very non-normal) A (Al-Mohy & Higham 2009, eq 3.8)."""
    norm = _norm1(a)
    if norm == 0.0:
        return 0
    abs_a = np.abs(a)
    p = np.linalg.matrix_power(abs_a, 2 * m + 1)
    alpha = _norm1(p) / _C_RECIP[m] / norm
    if not 0.0 < alpha < math.inf:  # exact in degree m, or |A|^(2m+1) overflows
        return 0
    return max(0, math.ceil(math.log2(alpha / 2.0**-53) / (2 * m)))


def expm(a) -> np.ndarray:
    """The matrix exponential of a square float matrix (Al-Mohy & Higham 2009)."""
    a = np.array(a, dtype=float)
    if a.ndim != 2 or a.shape[0] != a.shape[1]:
        raise ValueError(f"expm: a square matrix is needed, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError("expm: the matrix has non-finite entries")
    if a.size == 0:
        return a.copy()
    # the exact 1-norms of powers of A (the matrices are tiny) bound the series far
    # tighter than powers of ||A|| for the drivetrain's badly scaled model
    a2 = a @ a
    a4 = a2 @ a2
    a6 = a4 @ a2
    d4, d6 = _norm1(a4) ** 0.25, _norm1(a6) ** (1.0 / 6.0)
    eta1 = max(d4, d6)
    for m in (3, 5):
        if eta1 <= _THETA[m] and _ell(a, m) == 0:
            return _pade(a, m, a2, a4, a6)
    a8 = a4 @ a4
    d8 = _norm1(a8) ** 0.125
    eta3 = max(d6, d8)
    for m in (7, 9):
        if eta3 <= _THETA[m] and _ell(a, m) == 0:
            return _pade(a, m, a2, a4, a6)
    d10 = _norm1(a4 @ a6) ** 0.1
    eta5 = min(eta3, max(d8, d10))
    s = max(0, math.ceil(math.log2(eta5 / _THETA[13]))) if eta5 > 0.0 else 0
    s += _ell(a / 2.0**s, 13)
    f = 2.0**-s
    e = _pade(a * f, 13, a2 * f**2, a4 * f**4, a6 * f**6)
    for _ in range(s):
        e = e @ e
    if not np.all(np.isfinite(e)):
        raise ValueError("expm: the exponential overflows")
    return e


_ZOH_CACHE: dict = {}
_ZOH_CACHE_MAX = 64


def zoh(a, b, period_s: float) -> tuple[np.ndarray, np.ndarray]:
    """``(Ad, Bd)`` of ``x' = A x + B u`` with ``u`` held over ``period_s`` (exact ZOH).

    The last few results are kept (a sweep builds the same blocks for every run: 1 ms of
    matrix exponentials each time); each call returns its own copies."""
    a = np.atleast_2d(np.asarray(a, dtype=float))
    b = np.asarray(b, dtype=float).reshape(a.shape[0], -1)
    key = (a.shape, b.shape, a.tobytes(), b.tobytes(), float(period_s))
    hit = _ZOH_CACHE.get(key)
    if hit is None:
        n, m = b.shape
        aug = np.zeros((n + m, n + m))
        aug[:n, :n] = a
        aug[:n, n:] = b
        e = expm(aug * float(period_s))
        hit = (e[:n, :n].copy(), e[:n, n:].copy())
        if len(_ZOH_CACHE) >= _ZOH_CACHE_MAX:
            _ZOH_CACHE.pop(next(iter(_ZOH_CACHE)))
        _ZOH_CACHE[key] = hit
    return hit[0].copy(), hit[1].copy()
