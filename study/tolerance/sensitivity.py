"""Variance-based sensitivity of a study output, and intervals for a probability from counts.

Pure functions of arrays (numpy, scipy, pandas; nothing of ours is imported; the model, inputs
(N, D) to output (N,), is run elsewhere): pick-freeze designs A_B^g (:func:`ab_matrix`), grouped
Sobol indices and linear-regression variance shares (the intervals for a probability are in
:mod:`topomod.study.tolerance.intervals`).

NaN policy: a NaN output means "no result" (the design interferes).  :func:`sobol_indices` drops a
row for every group if any output of that row is NaN; :func:`regression_contributions` drops NaN
rows of y.  Both report the rows used.  Infinite outputs and non-finite inputs are refused.
"""

from __future__ import annotations

import operator

import numpy as np
import pandas as pd

__all__ = ["ab_matrix", "pick_freeze_matrices", "sobol_indices", "regression_contributions",
]

#: Largest bootstrap block, in array elements (G * replicates * N), to bound memory (16 MB).
_BLOCK = 2**21


def ab_matrix(a, b, columns) -> np.ndarray:
    """A_B^g, shape (N, D): a copy of ``a`` (N, D) with ``columns`` (ints) taken from ``b`` (N, D)."""
    a, b = np.asarray(a), np.asarray(b)
    if a.ndim != 2 or a.shape != b.shape:
        raise ValueError(f"a and b must be (N, D) of one shape, got {a.shape} and {b.shape}")
    cols = np.asarray(columns, dtype=np.intp).ravel()
    if np.any((cols < -a.shape[1]) | (cols >= a.shape[1])):
        raise ValueError(f"columns {cols.tolist()} outside 0..{a.shape[1] - 1}")
    out = a.copy()
    out[:, cols] = b[:, cols]
    return out


def pick_freeze_matrices(a, b, group_columns):
    """Yield A_B^g (N, D) for each group's columns in turn (memory-light; stacked: (G, N, D))."""
    for columns in group_columns:
        yield ab_matrix(a, b, columns)


def _indices(fa, fb, fab):
    """S, ST (G, ...) and V (...) from fa, fb (..., n) and fab (G, ..., n); rows on the last axis."""
    v = np.var(np.concatenate([fa, fb], axis=-1), axis=-1)
    first = np.mean(fb * (fab - fa), axis=-1)          # Saltelli et al. (2010), table 2 (b)
    total = 0.5 * np.mean((fa - fab) ** 2, axis=-1)    # Jansen (1999); Saltelli (2010) (f)
    ok = np.broadcast_to(v > 0, first.shape)
    nan = np.full(first.shape, np.nan)
    return (np.divide(first, v, out=nan.copy(), where=ok),
            np.divide(total, v, out=nan, where=ok), v)


def sobol_indices(f_a, f_b, f_ab, *, groups, n_bootstrap=200, confidence=0.95, seed=0):
    """Grouped first- and total-order Sobol indices by pick-freeze, with bootstrap intervals.

    S_g = mean(f_B (f_ABg - f_A)) / V (Saltelli et al. 2010), ST_g = mean((f_A - f_ABg)^2) / (2V)
    (Jansen 1999), V the variance of concat(f_A, f_B).  Rows i with a NaN in any of f_a[i],
    f_b[i], f_ab[:, i] are dropped for all groups.  Intervals: percentile bootstrap over rows
    (with replacement); replicates whose resampled output is constant are left out.

    Parameters
    ----------
    f_a, f_b : array_like, shape (N,), outputs at the independent sample matrices A and B
    f_ab : array_like, shape (G, N), row g the output at A_B^g (:func:`ab_matrix`)
    groups : sequence of str, length G
    n_bootstrap : int, bootstrap replicates (0: NaN intervals)
    confidence : float in (0, 1), level of the percentile intervals
    seed : int, numpy.random.SeedSequence or numpy.random.Generator
        Source of the resampling (``numpy.random.default_rng(seed)``); same seed, same intervals.

    Returns
    -------
    pandas.DataFrame, G rows
        Columns group, first_order, first_low, first_high, total_order, total_low, total_high,
        n_used.  ``attrs``: ``variance`` (V), ``constant_output`` (V = 0), ``note`` (why the
        indices are NaN: constant output or fewer than two complete rows; else ""), ``n_total``
        (N) and ``confidence``.
    """
    f_a, f_b, f_ab = (np.asarray(f, dtype=float) for f in (f_a, f_b, f_ab))
    if f_a.ndim != 1 or f_b.shape != f_a.shape:
        raise ValueError(f"f_a and f_b must be (N,) of one shape, got {f_a.shape} and {f_b.shape}")
    groups = [str(g) for g in groups]
    if not groups or f_ab.shape != (len(groups), f_a.size):
        raise ValueError(f"f_ab must be (G, N) = ({len(groups)}, {f_a.size}) with G >= 1 group "
                         f"names, got {f_ab.shape}")
    n_bootstrap = operator.index(n_bootstrap)
    if n_bootstrap < 0:
        raise ValueError(f"n_bootstrap must be >= 0, got {n_bootstrap}")
    _check_confidence(confidence)
    if any(np.isinf(f).any() for f in (f_a, f_b, f_ab)):
        raise ValueError("outputs contain +-inf; only NaN (no result) is allowed as missing")
    keep = ~(np.isnan(f_a) | np.isnan(f_b) | np.isnan(f_ab).any(axis=0))
    fa, fb, fab = f_a[keep], f_b[keep], f_ab[:, keep]
    n, nan = fa.size, np.full(len(groups), np.nan)
    cols = dict(first_order=nan, first_low=nan, first_high=nan,
                total_order=nan, total_low=nan, total_high=nan)
    if n < 2:
        note, v = f"fewer than two complete rows ({n}): indices undefined", np.nan
    elif np.ptp(np.concatenate([fa, fb])) == 0:
        note, v = "constant output (V = 0): indices undefined", 0.0
    else:
        note = ""
        cols["first_order"], cols["total_order"], v = _indices(fa, fb, fab)
        if n_bootstrap > 0:
            cols.update(_bootstrap(fa, fb, fab, n_bootstrap, confidence, seed))
    out = pd.DataFrame({"group": groups, **cols, "n_used": np.full(len(groups), n, np.int64)})
    out.attrs.update(variance=float(v), constant_output=bool(v == 0), note=note,
                     n_total=int(f_a.size), confidence=float(confidence))
    return out


def _bootstrap(fa, fb, fab, n_bootstrap, confidence, seed):
    """Percentile intervals of S and ST, resampling rows in blocks of at most _BLOCK elements."""
    rng = np.random.default_rng(seed)
    per_block = max(1, _BLOCK // (fab.shape[0] * fa.size))
    parts = []
    for start in range(0, n_bootstrap, per_block):
        idx = rng.integers(0, fa.size, size=(min(per_block, n_bootstrap - start), fa.size))
        parts.append(_indices(fa[idx], fb[idx], fab[:, idx]))
    first, total, v = (np.concatenate(p, axis=-1) for p in zip(*parts))   # (G, B), (G, B), (B,)
    valid = v > 0                          # a resample of constant outputs has no index
    if not valid.any():
        return {}
    q = [(1.0 - confidence) / 2.0, (1.0 + confidence) / 2.0]
    lo_s, hi_s = np.quantile(first[:, valid], q, axis=1)
    lo_t, hi_t = np.quantile(total[:, valid], q, axis=1)
    return dict(first_low=lo_s, first_high=hi_s, total_low=lo_t, total_high=hi_t)


def regression_contributions(x, y, groups):
    """Share of the variance of y explained by each input group through a linear regression.

    Ordinary least squares with intercept (``numpy.linalg.lstsq`` on centred, scaled columns,
    identical to an intercept column and better conditioned for inputs in physical units); NaN rows
    of y are dropped.  Share of group g: var(x[:, cols_g] @ beta_g) / var(y).  For independent
    inputs the shares of a partition of the columns add up to R^2; with correlated groups they
    need not (covariance terms are assigned to no group), and with collinear columns the split
    is that of the minimum-norm solution.

    Parameters
    ----------
    x : array_like, shape (N, D), inputs (physical or standardised: shares do not depend on units)
    y : array_like, shape (N,), output; NaN marks no result
    groups : sequence of (str, sequence of int)
        Group name and its column indices; columns in no group still enter the fit.

    Returns
    -------
    shares : pandas.DataFrame
        Columns group, share; ``attrs``: ``r2``, ``n_used``, ``rank``.
    r2 : float
        Coefficient of determination of the fit (NaN if y is constant, as are the shares).

    Raises
    ------
    ValueError
        Bad shapes, non-finite x, infinite y, or N <= D + 1 usable rows (D slopes and intercept).
    """
    x, y, groups = np.asarray(x, dtype=float), np.asarray(y, dtype=float), list(groups)
    if x.ndim != 2 or y.shape != (x.shape[0],):
        raise ValueError(f"x must be (N, D) and y (N,), got {x.shape} and {y.shape}")
    if not np.isfinite(x).all() or np.isinf(y).any():
        raise ValueError("x must be finite and y finite or NaN")
    keep = ~np.isnan(y)
    x, y = x[keep], y[keep]
    n, d = x.shape
    if n <= d + 1:
        raise ValueError(f"regression needs N > D + 1 rows: N = {n} usable rows (NaN outputs "
                         f"dropped) but D + 1 = {d + 1} coefficients (D = {d} inputs and intercept)")
    names = [str(name) for name, _ in groups]
    cols = [np.asarray(columns, dtype=np.intp).ravel() for _, columns in groups]
    for name, c in zip(names, cols):
        if np.any((c < 0) | (c >= d)):
            raise ValueError(f"group {name!r}: columns {c.tolist()} outside 0..{d - 1}")
    # a constant column is collinear with the intercept (tested exactly: its float std need not be 0)
    scale = np.where(np.ptp(x, axis=0) > 0, x.std(axis=0), 1.0)
    xs = (x - x.mean(axis=0)) / scale
    yc = y - y.mean()
    beta, _, rank, _ = np.linalg.lstsq(xs, yc, rcond=None)
    var_y = float(np.mean(yc**2))
    if var_y > 0:
        r2 = 1.0 - float(np.mean((yc - xs @ beta) ** 2)) / var_y
        share = [float(np.var(xs[:, c] @ beta[c])) / var_y for c in cols]
    else:
        r2, share = np.nan, [np.nan] * len(cols)
    out = pd.DataFrame({"group": names, "share": np.asarray(share, dtype=float)})
    out.attrs.update(r2=r2, n_used=int(n), rank=int(rank))
    return out, r2


def _check_confidence(confidence):
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must be in (0, 1), got {confidence!r}")


