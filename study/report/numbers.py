"""Number formats of the report: fixed formats per quantity, and Monte Carlo or MCMC estimates printed to the
digits their standard error supports, with the standard errors they are printed by.

Every number of a report goes through :func:`num` (deterministic values: a fixed format per quantity) or
:func:`estimate` (a Monte Carlo or MCMC estimate with its standard error); a word decided by an estimate near a
threshold goes through :func:`choice`.  Within :func:`marked_estimates` the last two mark what they print, so
that the golden test compares the deterministic text exactly and each estimate within its standard error.
"""

from __future__ import annotations

import base64
import contextlib
import contextvars
import json
import math
import statistics

__all__ = ["num", "estimate", "choice", "set_choice", "marked_estimates", "toml_value", "MARK_OPEN", "MARK_SEP", "MARK_CLOSE",
           "se_mean", "se_sd", "se_quantile", "se_proportion", "se_decimal"]


def num(x, spec: str = ".3f") -> str:
    """Fixed-format number; '-' for None/NaN; zero without a sign."""
    if x is None or not math.isfinite(x := float(x)):
        return "-"
    text = format(x, spec)
    return text[1:] if text[0] in "+-" and float(text) == 0.0 else text


#: Markers around an estimate in the marked rendering (:func:`marked_estimates`): text, value, standard error.
MARK_OPEN, MARK_SEP, MARK_CLOSE = "\u27e6", "\u00a6", "\u27e7"
_MARKING = contextvars.ContextVar("topomod_marked_estimates", default=False)


@contextlib.contextmanager
def marked_estimates():
    """Within this context :func:`_est` wraps every estimate as ``MARK_OPEN text MARK_SEP value MARK_SEP se
    MARK_CLOSE`` (value and se as ``repr`` floats), so that a golden test can compare the deterministic text
    exactly and each Monte Carlo or MCMC estimate within its standard error."""
    token = _MARKING.set(True)
    try:
        yield
    finally:
        _MARKING.reset(token)


def se_decimal(se: float) -> int:
    """Power of ten of the last digit an estimate with standard error ``se`` supports: the decade of the
    error's leading digit, one decade finer when that digit is 1..3.5 (the Particle Data Group's rule of
    one or two significant digits of the error)."""
    q = math.floor(math.log10(se))
    return q - 1 if se / 10.0 ** q < 3.55 else q


def estimate(value, se, spec: str = ".4g", *, integer: bool = False) -> str:
    """A Monte Carlo or MCMC estimate printed to the digits its standard error ``se`` supports.

    The notation follows ``spec`` (for 'g': scientific below 1e-3 and from 1e6), so a column keeps one:
    fixed to the error's last digit (a whole number at least to the unit), or scientific with as many
    significant digits as the error allows; ``integer`` prints a count
    whole.  Without a finite positive ``se`` the value is printed with ``spec``; '-' for None/NaN.
    """
    if value is None or not math.isfinite(value := float(value)):
        return "-"
    finite = se is not None and math.isfinite(se := float(se)) and se > 0.0
    if integer:
        text = str(int(round(value)))
    elif not finite:
        text = num(value, spec)
    else:
        q = se_decimal(se)
        kind = spec[-1]
        small = value != 0.0 and (abs(value) < 1e-3 or abs(value) >= 1e6)
        if (kind == "e" or (kind == "g" and small)) and abs(value) > 10.0 ** q:
            digits = max(math.floor(math.log10(abs(value))) - q + 1, 1)
            text = num(value, f".{digits - 1}e")
        else:
            text = num(round(value, -q) if q > 0 else value, f".{max(-q, 0)}f")
    if not _MARKING.get() or not finite:
        return text
    return f"{MARK_OPEN}{text}{MARK_SEP}{value!r}{MARK_SEP}{se!r}{MARK_CLOSE}"


def choice(text: str, alternatives) -> str:
    """A word or sentence decided by a Monte Carlo or MCMC estimate near a threshold: ``text``, which a rerun
    on another machine may replace by one of ``alternatives`` (marked as ``MARK_OPEN text MARK_SEP "choice:"
    base64(JSON list) MARK_CLOSE`` within :func:`marked_estimates`; base64 survives the renderers' escaping)."""
    others = sorted(set(alternatives) - {text})
    if not _MARKING.get() or not others:
        return text
    code = base64.b64encode(json.dumps([text, *others]).encode("utf-8")).decode("ascii")
    return f"{MARK_OPEN}{text}{MARK_SEP}choice:{code}{MARK_CLOSE}"



def set_choice(sentence, certain: list, borderline: list, order: list) -> str:
    """``sentence(members)`` for the members decided now, with the sentences for every subset of the
    ``borderline`` names flipped as alternatives (at most 2^4; more borderline names flip all at once)."""
    now = [n for n in order if n in set(certain)]
    flips = borderline if len(borderline) <= 4 else [tuple(borderline)]
    options = set()
    for mask in range(2 ** len(flips)):
        chosen = set(now)
        for i, name in enumerate(flips):
            if mask >> i & 1:
                chosen ^= set(name) if isinstance(name, tuple) else {name}
        options.add(sentence([n for n in order if n in chosen]))
    return choice(sentence(now), options)


# Standard errors of the estimates the report prints (n: independent or effective samples).

def se_mean(sd, n) -> float:
    """Of a mean: sd / sqrt(n)."""
    return float(sd) / math.sqrt(n) if n and n > 0 and sd is not None else math.nan


def se_sd(sd, n) -> float:
    """Of a standard deviation (normal approximation): sd / sqrt(2 (n - 1))."""
    return float(sd) / math.sqrt(2.0 * (n - 1)) if n and n > 1 and sd is not None else math.nan


def se_quantile(sd, p: float, n) -> float:
    """Of the p-quantile, by the normal approximation of the density: sd sqrt(p (1 - p) / n) / phi(z_p)."""
    if not n or n <= 0 or sd is None:
        return math.nan
    z = statistics.NormalDist().inv_cdf(p)
    return float(sd) * math.sqrt(p * (1.0 - p) / n) / statistics.NormalDist().pdf(z)


def se_proportion(p, n) -> float:
    """Of a proportion estimated from n samples: sqrt(p (1 - p) / n), with p at least 1/n so that a count
    of zero still has an error."""
    if not n or n <= 0 or p is None or not math.isfinite(p):
        return math.nan
    p = min(max(float(p), 1.0 / n), 1.0 - 1.0 / n) if n > 1 else 0.5
    return math.sqrt(p * (1.0 - p) / n)


def toml_value(value) -> str:
    """A study-file value as TOML writes it."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    return str(value)


