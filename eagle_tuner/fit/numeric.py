"""The few numerical routines the fit needs, in numpy and the standard library.

They replace scipy.signal.lfilter, scipy.optimize.minimize_scalar(method="bounded"),
scipy.stats.t.ppf and scipy.stats.chi2.sf, whose imports cost ~1.3 s CPU together (scipy.stats
and scipy.signal pull in most of scipy), so that `eagle-tuner fit` and `review` of a log take a
fraction of that; each agrees with its scipy counterpart to ~1e-12 (tests/test_fit_numeric.py).

- `first_order(x, a, b, y0)`: y[0] = y0, y[n] = a y[n-1] + b x[n-1] (the ZOH motor model), exact,
  in blocks of a cumulative sum.
- `fminbound(f, lo, hi, xatol)`: Brent's bounded minimiser (golden section with parabolic steps;
  the algorithm of Forsythe, Malcolm and Moler that scipy's "bounded" method also implements).
- `t_ppf(p, df)`: quantiles of Student's t with integer degrees of freedom, by bisection on its
  closed-form CDF (Abramowitz and Stegun 26.7.3-26.7.4).
- `chi2_sf(x, df)`: the chi-square survival function for integer df (closed form).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

__all__ = ["first_order", "fminbound", "t_ppf", "t_cdf", "chi2_sf"]


def first_order(x: np.ndarray, a: float, b: float, y0: float | np.ndarray) -> np.ndarray:
    """y[0] = y0, y[n] = a y[n-1] + b x[n-1] along axis 0 of x (N,) or (N, C), 0 <= a < 1.

    Parameters
    ----------
    x : ndarray (N,) or (N, C)
        The input sequence (e.g. u, one column per axis).
    a : float
        The pole, in [0, 1) (e.g. exp(-Ts / tau)).
    b : float
        The input gain (e.g. (1 - a) k1).
    y0 : float or ndarray (C,)
        The first output.

    Returns
    -------
    ndarray, the shape of x
        The filtered sequence, as scipy.signal.lfilter([0, b], [1, -a], x, axis=0, zi=y0)[0].
    """
    x = np.asarray(x, dtype=float)
    y = np.empty_like(x)
    if x.shape[0] == 0:
        return y
    y[0] = y0
    n = x.shape[0] - 1
    if n == 0:
        return y
    d = b * x[:-1]
    if a <= 0.0:
        y[1:] = d
        return y
    # Inside a block of L samples y[s+1+j] = a^(j+1) y[s] + a^j cumsum_i(a^-i d[s+i]); the terms up
    # to j are scaled back by a^j, so the sum's rounding stays relative to |d|. L keeps a^-L finite.
    L = max(1, min(n, int(300.0 / max(-math.log(a), 1e-12))))
    k = np.arange(L + 1, dtype=float)
    pw = a**k
    inv = a ** (-k[:L])
    shape = (-1,) + (1,) * (x.ndim - 1)
    pw_col, inv_col = pw.reshape(shape), inv.reshape(shape)
    prev = y[0]
    for s in range(0, n, L):
        seg = d[s : s + L]
        m = seg.shape[0]
        c = np.cumsum(seg * inv_col[:m], axis=0)
        out = pw_col[1 : m + 1] * prev + pw_col[:m] * c
        y[s + 1 : s + 1 + m] = out
        prev = out[-1]
    return y


def fminbound(
    f: Callable[[float], float], lo: float, hi: float, xatol: float = 1e-5, maxiter: int = 500
) -> float:
    """The x in [lo, hi] minimising f (Brent's method; module doc).

    Parameters
    ----------
    f : callable float -> float
        The function (one minimum in the bracket for a meaningful answer).
    lo, hi : float
        The bracket.
    xatol : float
        Absolute tolerance on x.
    maxiter : int
        Most function evaluations.

    Returns
    -------
    float
        The minimiser found.
    """
    golden = 0.5 * (3.0 - math.sqrt(5.0))
    a, b = float(lo), float(hi)
    v = w = x = a + golden * (b - a)
    fv = fw = fx = f(x)
    d = e = 0.0
    for _ in range(maxiter):
        m = 0.5 * (a + b)
        tol1 = math.sqrt(np.finfo(float).eps) * abs(x) + xatol / 3.0
        tol2 = 2.0 * tol1
        if abs(x - m) <= tol2 - 0.5 * (b - a):
            break
        parabolic = False
        if abs(e) > tol1:
            r = (x - w) * (fx - fv)
            q = (x - v) * (fx - fw)
            p = (x - v) * q - (x - w) * r
            q = 2.0 * (q - r)
            if q > 0.0:
                p = -p
            q = abs(q)
            if abs(p) < abs(0.5 * q * e) and q * (a - x) < p < q * (b - x):
                e, d = d, p / q
                u = x + d
                if (u - a) < tol2 or (b - u) < tol2:
                    d = tol1 if x < m else -tol1
                parabolic = True
        if not parabolic:
            e = (b - x) if x < m else (a - x)
            d = golden * e
        u = x + (d if abs(d) >= tol1 else (tol1 if d > 0 else -tol1))
        fu = f(u)
        if fu <= fx:
            if u < x:
                b = x
            else:
                a = x
            v, fv, w, fw, x, fx = w, fw, x, fx, u, fu
        else:
            if u < x:
                a = u
            else:
                b = u
            if fu <= fw or w == x:
                v, fv, w, fw = w, fw, u, fu
            elif fu <= fv or v == x or v == w:
                v, fv = u, fu
    return x


def _t_abs_cdf(t: float, df: int) -> float:
    """P(|T| < t) for t >= 0 and integer df (A&S 26.7.3, 26.7.4)."""
    theta = math.atan(t / math.sqrt(df))
    s, c = math.sin(theta), math.cos(theta)
    if df % 2:
        if df == 1:
            return 2.0 * theta / math.pi
        term, total = c, c
        for k in range(3, df - 1, 2):
            term *= c * c * (k - 1) / k
            total += term
        return 2.0 / math.pi * (theta + s * total)
    term, total = 1.0, 1.0
    for k in range(2, df - 1, 2):
        term *= c * c * (k - 1) / k
        total += term
    return s * total


def t_cdf(t: float, df: int) -> float:
    """P(T <= t) of Student's t with integer df >= 1.

    Parameters
    ----------
    t : float
        The argument.
    df : int
        Degrees of freedom.

    Returns
    -------
    float
        The cumulative probability.
    """
    if df < 1 or int(df) != df:
        raise ValueError(f"df = {df!r}: expected an integer >= 1")
    a = _t_abs_cdf(abs(float(t)), int(df))
    return 0.5 * (1.0 + a) if t >= 0 else 0.5 * (1.0 - a)


def t_ppf(p: float, df: int) -> float:
    """The p quantile of Student's t with integer df (scipy.stats.t.ppf(p, df)).

    Parameters
    ----------
    p : float
        Probability in (0, 1).
    df : int
        Degrees of freedom, >= 1.

    Returns
    -------
    float
        t with P(T <= t) = p, to ~1e-12.
    """
    if not 0.0 < p < 1.0:
        raise ValueError(f"p = {p!r}: expected a probability in (0, 1)")
    if p < 0.5:
        return -t_ppf(1.0 - p, df)
    target = 2.0 * p - 1.0
    lo, hi = 0.0, 1.0
    while _t_abs_cdf(hi, int(df)) < target:
        hi *= 2.0
        if hi > 1e12:
            return math.inf
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        if _t_abs_cdf(mid, int(df)) < target:
            lo = mid
        else:
            hi = mid
        if hi - lo <= 1e-14 * max(1.0, hi):
            break
    return 0.5 * (lo + hi)


def chi2_sf(x: float, df: int) -> float:
    """P(X > x) of the chi-square distribution with integer df (scipy.stats.chi2.sf(x, df)).

    Parameters
    ----------
    x : float
        The statistic, >= 0.
    df : int
        Degrees of freedom, >= 1.

    Returns
    -------
    float
        The survival probability.
    """
    if df < 1 or int(df) != df:
        raise ValueError(f"df = {df!r}: expected an integer >= 1")
    if x <= 0:
        return 1.0
    h = 0.5 * x
    if df % 2 == 0:
        term, total = 1.0, 1.0
        for i in range(1, df // 2):
            term *= h / i
            total += term
        return math.exp(-h) * total
    total = math.erfc(math.sqrt(h))
    if df > 1:
        term = math.sqrt(2.0 * x / math.pi) * math.exp(-h)
        acc = term
        for i in range(2, (df - 1) // 2 + 1):
            term *= x / (2 * i - 1)
            acc += term
        total += acc
    return total
