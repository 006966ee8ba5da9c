"""Streaming reduction of Monte Carlo chunks: output statistics, violation counts, the stop rule.

The main process feeds chunks strictly in chunk order; every result is a deterministic
function of that sequence (bit for bit), memory stays bounded whatever the sample count,
and the statistics are exact while the sample fits in memory.

NaN policy (where data enters, :meth:`OutputAccumulator.add`): a non-finite output value
(NaN, +-inf) means "no result" for that sample (e.g. an interfering design); it is counted
in ``n_nan`` and left out of every other statistic.  Violation flags are booleans; deciding
whether a sample without result violates is the caller's business (topomod.study.studyfile.tolerances).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping

import numpy as np
import pandas as pd

from topomod.model.errors import ModelInputError
from topomod.study.tolerance.intervals import INTERVALS

__all__ = ["OutputAccumulator", "ViolationCounter", "stop_rule", "Reduction"]


class OutputAccumulator:
    """Running statistics of one output over chunks of samples.

    Count, mean and M2 (sum of squared deviations) are merged chunk by chunk with the
    parallel formula of Chan, Golub & LeVeque (1979); min and max are exact.  While the
    number of finite values stays <= ``keep_limit`` the values are kept and percentiles
    are exact (:func:`numpy.percentile`, ``method='linear'``).  The chunk that takes the
    count above ``keep_limit`` switches to a fixed histogram of ``bins`` equal bins on
    [min - span/4, max + span/4] (span = max - min of the values seen so far, including
    that chunk; [v - |v|/4, v + |v|/4], or [-1/4, 1/4] for v = 0, when span = 0); the kept
    values are binned and released, and later values outside the range go to the
    underflow / overflow counters.

    Parameters
    ----------
    keep_limit : int
        Most values kept for exact percentiles (8 bytes each).
    bins : int
        Bins of the fixed histogram.
    """

    def __init__(self, keep_limit: int = 2_000_000, bins: int = 20_000):
        for name, v, low in (("keep_limit", keep_limit, 0), ("bins", bins, 1)):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < low:
                raise ModelInputError(f"{name} = {v!r} must be an integer >= {low}")
        self.keep_limit, self.bins = int(keep_limit), int(bins)
        self.n, self.n_nan, self.mean, self.m2, self.min, self.max = 0, 0, 0.0, 0.0, math.nan, math.nan
        self._kept: list[np.ndarray] = []
        self._counts, self._range = None, (math.nan, math.nan)   # fixed histogram (bins,) int64, its range
        self.underflow = self.overflow = 0

    exact = property(lambda self: self._counts is None, doc="True while the values are kept (exact percentiles).")
    n_kept = property(lambda self: sum(a.size for a in self._kept),
                      doc="Number of values held in memory (0 after the switch to the histogram).")
    resolution = property(lambda self: None if self.exact else (self._range[1] - self._range[0]) / self.bins,
                          doc="Bin width of the fixed histogram [output unit], None while exact.")

    def add(self, values) -> None:
        """Add one chunk of values, shape ``(n,)``; non-finite values count as "no result"."""
        x = np.asarray(values, dtype=float)
        if x.ndim != 1:
            raise ModelInputError(f"output values must be a 1-D array (n,), got shape {x.shape}")
        xf = x[np.isfinite(x)]                         # a copy: the caller may reuse its buffer
        self.n_nan += x.size - xf.size
        if xf.size == 0:
            return
        nb, mb, na, n = xf.size, float(np.mean(xf)), self.n, self.n + xf.size
        delta = mb - self.mean                        # Chan, Golub & LeVeque (1979), pairwise update
        self.mean += delta * (nb / n)
        self.m2 += float(np.sum((xf - mb) ** 2)) + delta * delta * (na * nb / n)
        lo, hi, self.n = float(xf.min()), float(xf.max()), n
        self.min, self.max = (lo, hi) if na == 0 else (min(self.min, lo), max(self.max, hi))
        if self._counts is not None:
            self._bin(xf)
        elif n <= self.keep_limit:
            self._kept.append(xf)
        else:                                         # the switch: fix the bins, bin the kept values
            pad = 0.25 * (self.max - self.min) if self.max > self.min else (0.25 * abs(self.min) or 0.25)
            self._range, self._counts = (self.min - pad, self.max + pad), np.zeros(self.bins, dtype=np.int64)
            for a in [*self._kept, xf]:
                self._bin(a)
            self._kept = []

    def _bin(self, xf: np.ndarray) -> None:
        lo, hi = self._range
        self._counts += np.histogram(xf, bins=self.bins, range=(lo, hi))[0]
        self.underflow += int(np.count_nonzero(xf < lo))
        self.overflow += int(np.count_nonzero(xf > hi))

    def _values(self) -> np.ndarray:
        self._kept = [np.concatenate(self._kept)] if len(self._kept) > 1 else self._kept  # same order
        return self._kept[0] if self._kept else np.empty(0)

    def percentiles(self, q) -> tuple[np.ndarray, bool]:
        """Percentiles ``q`` [%] and whether one fell outside the histogram (then NaN there).

        Exact mode: :func:`numpy.percentile` with ``method='linear'``.  Histogram mode: the
        same linear interpolation between order statistics i = floor/ceil((n-1) q/100), each
        placed at its rank within its bin (counts spread evenly over the bin), then clipped
        to [min, max]: the error is below one bin width (:attr:`resolution`) as long as
        both order statistics lie inside the histogram range, else the result is NaN.
        """
        q = np.asarray(q, dtype=float)
        if q.ndim != 1 or not np.all((q >= 0) & (q <= 100)):
            raise ModelInputError(f"percentiles = {q.tolist()} must be a sequence of values in [0, 100]")
        if self.n == 0:
            return np.full(q.shape, np.nan), False
        if self.exact:
            return np.percentile(self._values(), q, method="linear"), False
        k = (self.n - 1) * q / 100.0
        i0, i1 = np.floor(k).astype(np.int64), np.ceil(k).astype(np.int64)
        r = np.stack([i0, i1]) - self.underflow      # ranks among the values inside the histogram
        ok = (r >= 0) & (r < self.n - self.underflow - self.overflow)
        r, cum = np.where(ok, r, 0), np.cumsum(self._counts)
        j = np.searchsorted(cum, r, side="right")    # bin of each order statistic, placed at its rank
        pos = j + (r - (cum[j] - self._counts[j]) + 0.5) / self._counts[j]
        x = np.where(ok, self._range[0] + pos * self.resolution, np.nan)
        p = np.clip(x[0] + (k - i0) * (x[1] - x[0]), self.min, self.max)
        return p, bool(np.any(np.isnan(p)))

    def summary(self, percentiles=(1, 5, 50, 95, 99)) -> dict:
        """Statistics of the values so far.

        Returns
        -------
        dict
            ``n``, ``n_nan``, ``mean``, ``sd`` (ddof=1), ``min``, ``max``, ``p01`` ... per percentile
            (key ``f"p{q:02g}"``), ``exact_percentiles``, ``resolution`` (bin width [output unit],
            None when exact; percentiles are then within one bin width), ``percentile_outside_histogram``,
            ``underflow``, ``overflow`` (value counts).  NaN where undefined (no values; sd with n < 2).
        """
        p, outside = self.percentiles(list(percentiles))
        return {"n": self.n, "n_nan": self.n_nan, "mean": self.mean if self.n else math.nan,
                "sd": math.sqrt(self.m2 / (self.n - 1)) if self.n > 1 else math.nan, "min": self.min,
                "max": self.max, **{f"p{q:02g}": float(v) for q, v in zip(percentiles, p)},
                "exact_percentiles": self.exact, "resolution": self.resolution,
                "percentile_outside_histogram": outside, "underflow": self.underflow, "overflow": self.overflow}

    def histogram(self, bins: int = 60) -> tuple[np.ndarray, np.ndarray]:
        """Counts ``(bins,)`` and edges ``(bins + 1,)`` over [min, max], for plotting.

        Exact mode bins the kept values; histogram mode re-bins the fixed histogram by
        bin centre (clipped to [min, max]), leaving out the underflow / overflow values,
        whose positions are unknown.
        """
        rng = (self.min, self.max) if self.n else (0.0, 1.0)
        if self.exact:
            return np.histogram(self._values(), bins=bins, range=rng)
        centres = self._range[0] + (np.arange(self.bins) + 0.5) * self.resolution
        counts, edges = np.histogram(np.clip(centres, *rng), bins=bins, range=rng, weights=self._counts)
        return np.rint(counts).astype(np.int64), edges


class ViolationCounter:
    """Violation counts per requirement and for ``'any'`` (at least one), in chunk order.

    Parameters
    ----------
    names : sequence of str, optional
        Requirement names; by default those of the first chunk.
    intervals : mapping of str to callable, optional
        Interval functions by method name (``'wilson'``, ``'clopper-pearson'``), each
        ``f(k, n, confidence) -> (low, high)``; by default those of
        :data:`topomod.study.tolerance.intervals.INTERVALS`.
    """

    def __init__(self, names=None, *, intervals: Mapping[str, Callable] | None = None):
        self.names, self.intervals = None if names is None else self._check_names(names), dict(intervals or {})
        self.samples, self.counts = 0, {}
        self._history: list[tuple[int, dict]] = []    # (samples, counts) after each chunk: O(chunks)

    @staticmethod
    def _check_names(names) -> tuple:
        if "any" in (names := tuple(names)) or len(set(names)) != len(names):
            raise ModelInputError(f"requirement names {list(names)} must be unique and not 'any'")
        return names

    def add(self, flags: Mapping[str, np.ndarray], n: int | None = None) -> None:
        """Add one chunk: boolean violation flags ``(n,)`` per requirement (``n`` if none)."""
        if self.names is None:
            self.names = self._check_names(flags)
        if set(flags) != set(self.names):
            raise ModelInputError(f"violation flags {sorted(flags)} must be those of {sorted(self.names)}")
        arrays = {k: np.asarray(flags[k]) for k in self.names}
        sizes = {a.shape for a in arrays.values()} | ({(n,)} if n is not None else set())
        if len(sizes) != 1 or len(next(iter(sizes))) != 1 or any(a.dtype != bool for a in arrays.values()):
            raise ModelInputError(f"violation flags must be boolean arrays of one shape (n,), got {sorted(sizes)}")
        size = next(iter(sizes))[0]
        arrays["any"] = np.logical_or.reduce([np.zeros(size, bool), *arrays.values()])  # at least one
        self.counts = {k: self.counts.get(k, 0) + int(np.count_nonzero(a)) for k, a in arrays.items()}
        self.samples += size
        self._history.append((self.samples, dict(self.counts)))

    def _name(self, name: str) -> str:
        if name != "any" and name not in (self.names or ()):
            raise ModelInputError(f"unknown requirement {name!r}; known: {['any', *(self.names or ())]}")
        return name

    def probability(self, name: str = "any") -> float:
        """Estimated violation probability k/n (NaN before any sample; the interval is then (0, 1))."""
        k = self.counts.get(self._name(name), 0)
        return k / self.samples if self.samples else math.nan

    def _interval(self, k: int, n: int, method: str, confidence: float) -> tuple[float, float]:
        if not 0 < confidence < 1:
            raise ModelInputError(f"confidence = {confidence!r} must be in (0, 1)")
        f = self.intervals.get(method, INTERVALS.get(method))
        if f is None:
            raise ModelInputError(f"interval method {method!r} is not known; allowed: wilson, clopper-pearson")
        return tuple(float(v) for v in f(k, n, confidence))

    def interval(self, name: str = "any", method: str = "wilson", confidence: float = 0.95) -> tuple[float, float]:
        """Confidence interval (low, high) of the violation probability of ``name``."""
        return self._interval(self.counts.get(self._name(name), 0), self.samples, method, confidence)

    def estimate_history(self, name: str = "any", method: str = "wilson", confidence: float = 0.95) -> pd.DataFrame:
        """Estimate after each chunk: columns chunk, samples, violations, p, low, high."""
        self._name(name)
        rows = [(chunk, n, c[name], c[name] / n if n else math.nan, *self._interval(c[name], n, method, confidence))
                for chunk, (n, c) in enumerate(self._history)]
        return pd.DataFrame(rows, columns=["chunk", "samples", "violations", "p", "low", "high"])


def stop_rule(counter: ViolationCounter, *, halfwidth: float | None = None, max_samples: int | None = None,
              names=("any",), method: str = "wilson", confidence: float = 0.95) -> bool:
    """True when every named interval is narrower than ``2 * halfwidth`` or ``max_samples`` is reached.

    A function of the counter's cumulative counts only, so of the chunk prefix; the caller
    evaluates it after each chunk, in order.
    """
    if halfwidth is None and max_samples is None:
        raise ModelInputError("stop_rule needs halfwidth or max_samples")
    if max_samples is not None and counter.samples >= max_samples:
        return True
    return halfwidth is not None and counter.samples > 0 and all(
        high - low < 2.0 * halfwidth for low, high in (counter.interval(n, method, confidence) for n in names))


def _json_safe(v):
    if isinstance(v, dict):
        return {k: _json_safe(x) for k, x in v.items()}
    if isinstance(v, (list, tuple, np.ndarray)):
        return [_json_safe(x) for x in v]
    v = v.item() if isinstance(v, np.generic) else v
    return None if isinstance(v, float) and not math.isfinite(v) else v


class Reduction:
    """The reduction of a run: one :class:`OutputAccumulator` per output and a :class:`ViolationCounter`.

    A chunk is ``{"outputs": {name: (n,) float}, "violations": {requirement: (n,) bool}}``
    (either may be empty); the names are fixed by the first chunk.
    """

    def __init__(self, *, keep_limit: int = 2_000_000, bins: int = 20_000, intervals=None):
        OutputAccumulator(keep_limit, bins)           # validate now, not at the first chunk
        self.keep_limit, self.bins, self.outputs = keep_limit, bins, None
        self.violations = ViolationCounter(intervals=intervals)

    def add_chunk(self, chunk: Mapping) -> None:
        """Add one chunk (see the class docstring), in chunk order."""
        outputs, flags = dict(chunk.get("outputs", {})), dict(chunk.get("violations", {}))
        sizes = {np.shape(v) for v in [*outputs.values(), *flags.values()]}
        if len(sizes) != 1 or len(next(iter(sizes))) != 1:
            raise ModelInputError(f"a chunk needs outputs / violations arrays of one shape (n,), got {sorted(sizes)}")
        if self.outputs is None:
            self.outputs = {k: OutputAccumulator(self.keep_limit, self.bins) for k in outputs}
        if set(outputs) != set(self.outputs):
            raise ModelInputError(f"chunk outputs {sorted(outputs)} must be those of {sorted(self.outputs)}")
        for name, acc in self.outputs.items():
            acc.add(outputs[name])
        self.violations.add(flags, n=next(iter(sizes))[0])

    def to_dict(self, method: str = "wilson", confidence: float = 0.95) -> dict:
        """JSON-safe record (NaN and inf as None): samples, output summaries, violation estimates."""
        v = self.violations
        viol = {name: {"violations": v.counts.get(name, 0), "samples": v.samples, "p": v.probability(name),
                       "interval": v.interval(name, method, confidence)}
                for name in ["any", *(v.names or ())]}
        return _json_safe({"samples": v.samples, "interval_method": method, "confidence": confidence,
                           "outputs": {k: a.summary() for k, a in (self.outputs or {}).items()},
                           "violations": viol})
