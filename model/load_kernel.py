"""Compiled kernel of the load solve (numba): the bracketed Newton in ln F_max of :mod:`topomod.model.load`, per sample.

The same steps as the numpy solver ``topomod.model.load._solve`` (which stays the reference of the
tests), one sample at a time instead of one chunk of samples at a time: the loaded pins sorted by the
approach tau_i = Delta_i/(l_i/r'_c) at which they start to carry load, the cumulative stiffness sums
A_k, B_k over the sorted pins, the bracket from "every pin in contact with zero clearance" grown by
factors of 2 in F_max, then Newton in x = ln F_max kept inside the bracket, with the same stopping
rules, tolerances and iteration cap.  Then the pin forces F_i = F_max (delta_i - Delta_i)/delta_max.

:func:`solve_torques` takes K disc torques per sample (``(n, K)``): a sample's pins are sorted and their sums
formed once (:func:`_sorted_pins`, which does not depend on the torque), then each torque has its own bracket
and Newton (:func:`_newton`), and the pin forces are formed for one torque column only (the load at T_c; the
others are wind-ups, which need F_max alone).  :func:`solve` is its one-torque case.

The numpy solver pays about fifteen array passes per Newton step over a whole chunk (and the chunk
waits for its slowest sample); here a sample's step is a loop over its ~20 pins in registers.  The
set-up (W(F) = alpha F (beta - ln F), the arms, the columns) and everything after the forces (contact
stress, residual, the result arrays) stay in numpy, in :mod:`topomod.model.load`, one definition each.

The two agree to rounding, not bit for bit (numpy's exp and log and its summation of tied pins may
differ from these by an ulp): tests/model/test_load_kernel.py.  The samples are independent, so the
result does not depend on the number of threads; :func:`solve` runs the parallel loop on large batches
from the main thread and the serial one otherwise (numba's ``workqueue`` threading layer, the fallback where
neither OpenMP nor TBB is installed, aborts the process when two threads launch parallel work at once,
as the threads of a Dask worker would).
"""

from __future__ import annotations

import math
import threading

import numba
import numpy as np

__all__ = ["solve", "solve_torques"]

#: Samples per block of the parallel loop: each block allocates its scratch arrays once.
BLOCK = 256

#: Smallest batch given to the parallel loop: below it there are at most two blocks to share, and a process
#: that makes only small calls (``topomod evaluate``) compiles only the serial kernel on its first use after an
#: install (the parallel one takes as long again: 4-10 s each on the loaded 2-core machine).  From a warm
#: cache it makes no difference: the first kernel loaded, either, takes 0.4-0.9 s, the second 0.01-0.04 s.
PARALLEL_MIN = 2 * BLOCK

#: Bracket growth steps (the cap of the numpy solver's loop).
GROWTH_CAP = 200


@numba.njit(cache=True, error_model="numpy")
def _residual(x, alpha, beta, torque, tau, big_a, big_b, m):
    """h(x) = F*G(W)/W - T_c and dh/dx of one sample (the numpy solver's ``residual``, same operations)."""
    force = math.exp(x)
    w = alpha * force * (beta - x)
    dw = w - alpha * force  # dW/dx
    k = 0
    while k < m and tau[k] < w:  # tau sorted: the count of pins with tau_i < W
        k += 1
    a_k, b_k = big_a[k], big_b[k]
    g = w * a_k - b_k
    ratio = force / w  # F/W
    return ratio * g - torque, (ratio - ratio * dw / w) * g + ratio * a_k * dw


@numba.njit(cache=True, error_model="numpy")
def _sorted_pins(unit, lev, clr, tau, big_a, big_b):
    """Sort the loaded pins (lev > 0) of one sample by tau into ``tau`` (P) and put the cumulative stiffness sums
    A_k, B_k into ``big_a``, ``big_b`` (P + 1); returns m, the number of loaded pins.  Independent of the torque."""
    # insertion sort (~20 pins); big_a, big_b hold the terms first
    m = 0
    for i in range(lev.size):
        if lev[i] > 0:
            t, a, b = clr[i] / unit[i], unit[i] * lev[i], clr[i] * lev[i]
            j = m
            while j > 0 and tau[j - 1] > t:
                tau[j], big_a[j + 1], big_b[j + 1] = tau[j - 1], big_a[j], big_b[j]
                j -= 1
            tau[j], big_a[j + 1], big_b[j + 1] = t, a, b
            m += 1
    big_a[0] = 0.0
    big_b[0] = 0.0
    for k in range(1, m + 1):  # cumulative sums in the sorted order
        big_a[k] += big_a[k - 1]
        big_b[k] += big_b[k - 1]
    return m


@numba.njit(cache=True, error_model="numpy")
def _newton(torque, alpha, beta, tol, max_iter, step_tol, ln_start, ln_grow, tau, big_a, big_b, m):
    """x = ln F_max, Newton iterations and the convergence flag of one sample at disc torque ``torque`` [N*mm],
    from its sorted pins (:func:`_sorted_pins`)."""
    # the bracket: h(lo) <= 0 with every pin in contact at zero clearance; grow hi until h(hi) > 0
    lo = math.log(torque / big_a[m])
    hi = lo + ln_start
    h_hi = _residual(hi, alpha, beta, torque, tau, big_a, big_b, m)[0]
    for _ in range(GROWTH_CAP):
        if not h_hi <= 0:
            break
        lo = hi
        hi = hi + ln_grow
        h_hi = _residual(hi, alpha, beta, torque, tau, big_a, big_b, m)[0]
    x = 0.5 * (lo + hi)
    iterations = 0
    for _ in range(max_iter):
        h, dh = _residual(x, alpha, beta, torque, tau, big_a, big_b, m)
        solved = abs(h) <= tol * torque
        la = x if h < 0 else lo
        ha = x if h > 0 else hi
        newton = x - h / dh
        bad = not math.isfinite(newton) or newton < la or newton > ha
        new = 0.5 * (la + ha) if bad else newton
        iterations += 1
        # Newton converges quadratically: after a step below step_tol the error is ~step_tol^2
        finished = solved or (not bad and abs(new - x) < step_tol) or (ha - la < tol)
        if not solved:
            x = new
        lo, hi = la, ha
        if finished:
            return x, iterations, True
    return x, iterations, False


@numba.njit(cache=True, error_model="numpy")
def _block(start, stop, unit, lev, clr, torques, alpha, beta, tol, max_iter, step_tol, ln_start, ln_grow,
           force_column, x, iterations, done, forces):
    """Samples start ... stop - 1, every torque column k, into x, iterations, done ``(n, K)``, and the pin forces
    of the column ``force_column`` into forces (if it has rows).  The pins are sorted once per sample."""
    pins = lev.shape[1]
    tau, big_a, big_b = np.empty(pins), np.empty(pins + 1), np.empty(pins + 1)
    for s in range(start, stop):
        m = _sorted_pins(unit[s], lev[s], clr[s], tau, big_a, big_b)
        for k in range(torques.shape[1]):
            xs, its, ok = _newton(torques[s, k], alpha[s], beta[s], tol, max_iter, step_tol, ln_start, ln_grow,
                                  tau, big_a, big_b, m)
            x[s, k], iterations[s, k], done[s, k] = xs, its, ok
            if k != force_column or forces.shape[0] == 0:
                continue
            force = math.exp(xs)
            w = alpha[s] * force * (beta[s] - xs)
            for i in range(pins):
                excess = unit[s, i] * w - clr[s, i]
                forces[s, i] = force * excess / w if excess > 0 else 0.0


@numba.njit(cache=True, error_model="numpy", parallel=True)
def _kernel_parallel(unit, lev, clr, torques, alpha, beta, tol, max_iter, step_tol, ln_start, ln_grow, force_column,
                     x, iterations, done, forces):
    """:func:`_block` over blocks of BLOCK samples in parallel (the samples are independent)."""
    n = lev.shape[0]
    for b in numba.prange((n + BLOCK - 1) // BLOCK):
        _block(b * BLOCK, min(n, (b + 1) * BLOCK), unit, lev, clr, torques, alpha, beta, tol, max_iter, step_tol,
               ln_start, ln_grow, force_column, x, iterations, done, forces)


@numba.njit(cache=True, error_model="numpy")
def _kernel_serial(unit, lev, clr, torques, alpha, beta, tol, max_iter, step_tol, ln_start, ln_grow, force_column,
                   x, iterations, done, forces):
    """:func:`_block` over all samples in this thread."""
    _block(0, lev.shape[0], unit, lev, clr, torques, alpha, beta, tol, max_iter, step_tol, ln_start, ln_grow,
           force_column, x, iterations, done, forces)


def solve_torques(unit, lev, clr, torques, alpha, beta, *, tol: float, max_iter: int, step_tol: float,
                  force_column: int | None, parallel: bool | None = None):
    """The load solves of n samples on P pin columns at K disc torques each, by the compiled kernel.

    ``unit`` = l_i/r'_c [-], ``lev`` = l_i [mm] (0 for a pin that takes no part) and ``clr`` = Delta_i [mm]
    (inf for such a pin) ``(n, P)``; ``torques`` T [N*mm] ``(n, K)``; ``alpha`` [mm/N] and ``beta`` [-] of
    W(F) = alpha F (beta - ln F) ``(n,)``.  A sample's pins are sorted (and their stiffness sums formed) once for
    its K torques; each torque's Newton is the one of :func:`solve`, so the columns are bit for bit the K
    separate solves.  ``force_column`` k: also the pin forces at the torque column k, ``(n, P)`` [N] (None: none).
    ``parallel`` as in :func:`solve`.  Returns x = ln F_max, the Newton iterations and the convergence flags, each
    ``(n, K)``, and the pin forces (or None).
    """
    n, pins = np.shape(lev)
    as_float = lambda v: np.ascontiguousarray(v, dtype=np.float64)
    torques = as_float(torques)
    # numba has no bounds checks: a torque array of another shape would be read past its end
    if torques.ndim != 2 or torques.shape[0] != n or not (force_column is None or 0 <= force_column < torques.shape[1]):
        raise ValueError(f"torques of shape {torques.shape} for {n} samples, force_column {force_column}")
    k = torques.shape[1]
    x, iterations, done = np.empty((n, k)), np.empty((n, k), np.int64), np.empty((n, k), np.bool_)
    out = np.empty((0, pins) if force_column is None else (n, pins))
    if parallel is None:
        parallel = n >= PARALLEL_MIN and threading.current_thread() is threading.main_thread()
    kernel = _kernel_parallel if parallel else _kernel_serial
    # the numpy solver's constants ln 1.5 and ln 2, by numpy's log, so that both brackets start alike
    kernel(as_float(unit), as_float(lev), as_float(clr), torques, as_float(alpha), as_float(beta),
           float(tol), int(max_iter), float(step_tol), float(np.log(1.5)), float(np.log(2.0)),
           -1 if force_column is None else int(force_column), x, iterations, done, out)
    return x, iterations, done, (None if force_column is None else out)


def solve(unit, lev, clr, torque, alpha, beta, *, tol: float, max_iter: int, step_tol: float, forces: bool,
          parallel: bool | None = None):
    """The load solve of n samples on P pin columns by the compiled kernel.

    ``unit`` = l_i/r'_c [-], ``lev`` = l_i [mm] (0 for a pin that takes no part) and ``clr`` = Delta_i [mm]
    (inf for such a pin) ``(n, P)``; ``torque`` T_c [N*mm], ``alpha`` [mm/N] and ``beta`` [-] of
    W(F) = alpha F (beta - ln F) ``(n,)``.  ``parallel`` None: the parallel loop for n >= PARALLEL_MIN
    from the main thread, else the serial one (the same bits).  Returns x = ln F_max ``(n,)``, the Newton
    iterations ``(n,)``, the convergence flags ``(n,)`` and, if ``forces``, the pin forces ``(n, P)`` [N] (else
    None).  :func:`solve_torques` with one torque column.
    """
    torques = np.broadcast_to(np.asarray(torque, dtype=np.float64), np.shape(lev)[:1])[:, None]
    x, iterations, done, out = solve_torques(unit, lev, clr, torques, alpha, beta, tol=tol, max_iter=max_iter,
                                             step_tol=step_tol, force_column=0 if forces else None, parallel=parallel)
    return x[:, 0], iterations[:, 0], done[:, 0], out
