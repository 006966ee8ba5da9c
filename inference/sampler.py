"""Posterior mode (nlopt multi-start) and emcee sampling with exact, crash-safe resume.

``log_post`` is any vectorised ``(W, P) -> (W,)`` function, ``-inf`` outside the support (NaN is
taken as ``-inf``).  Resume: the chain lives in an in-memory emcee ``Backend``; every ``check_every``
steps it is written in ``emcee.backends.HDFBackend``'s layout (group ``mcmc``; the sampler's
``RandomState`` as attributes ``random_state_0..4``, as emcee stores it) in memory, then through a uniquely named
temporary file beside ``backend`` (:func:`topomod.files.write_atomic`), fsync'ed and moved over ``backend``: a killed
process leaves the last complete checkpoint, never a torn HDF5 file (cost: one O(chain size) rewrite per
checkpoint).  Resuming loads chain, counts and random state and continues from the last state as
``run_mcmc(None, n)`` does; checks fall on multiples of ``check_every`` and depend on the stored chain only:
the chain is bit-identical.  The checkpoint also stores the caller's *fingerprint* of the posterior
(``{what: value}``); a resume under another fingerprint, seed or shape is refused (:func:`check_resume`).
"""

from __future__ import annotations

import io
import json
import re
from dataclasses import dataclass
from pathlib import Path

import emcee
import h5py
import nlopt
import numpy as np

from topomod import streams
from topomod.files import write_atomic
from topomod.model.errors import ModelInputError
from topomod.progress import reporter

#: Objective given to nlopt (which minimises -log_post) where log_post is -inf.
PENALTY = 1e30
#: Local optimisers tried in turn on each start: BOBYQA, then Nelder-Mead if BOBYQA fails.
ALGORITHMS = (nlopt.LN_BOBYQA, nlopt.LN_NELDERMEAD)
#: Status: converged if chain >= 50 tau_max, every tau changed by < 1 % since the previous check
#: and mean acceptance in [0.15, 0.7]; else tentative if chain >= 20 tau_max; else unreliable.
CONVERGED_TAUS, TENTATIVE_TAUS, TAU_CHANGE, ACCEPTANCE = 50.0, 20.0, 0.01, (0.15, 0.7)


def _require(ok: bool, message: str) -> None:
    if not ok:
        raise ModelInputError(message)


def _integer(name: str, value, minimum: int = 1) -> int:
    _require(not isinstance(value, bool) and isinstance(value, (int, np.integer)) and value >= minimum,
             f"{name} must be an integer >= {minimum}, got {value!r}")
    return int(value)


def _box(bounds) -> np.ndarray:
    b = np.asarray(bounds, dtype=float)
    _require(b.ndim == 2 and b.shape[1] == 2 and np.all(np.isfinite(b)) and np.all(b[:, 0] < b[:, 1]),
             f"bounds must be a finite (P, 2) array of [lo, hi] with lo < hi, got {bounds!r}")
    return b


def _vectorised(log_post):
    def wrapped(theta):
        out = np.asarray(log_post(theta), dtype=float)
        _require(out.shape == theta.shape[:1], f"log_post must map {theta.shape} to ({len(theta)},), got {out.shape}")
        return np.where(np.isnan(out), -np.inf, out)
    return wrapped


def _local_run(objective, x0: np.ndarray, lo: np.ndarray, width: np.ndarray, max_eval: int) -> dict:
    """One local run from ``x0`` in the unit cube of the box; its ``details`` record."""
    u0 = (x0 - lo) / width
    for algorithm in ALGORITHMS:
        opt = nlopt.opt(algorithm, u0.size)
        for option, value in (("lower_bounds", 0.0), ("upper_bounds", 1.0), ("initial_step", 0.1),
                              ("xtol_abs", 1e-10), ("ftol_abs", 1e-12), ("maxeval", max_eval)):
            getattr(opt, "set_" + option)(value)
        opt.set_min_objective(objective)
        try:
            u, value = np.clip(opt.optimize(u0), 0.0, 1.0), -opt.last_optimum_value()
        except nlopt.ForcedStop as exc:  # log_post raised: its error, not an nlopt failure
            raise exc.__cause__ from None
        except Exception:  # nlopt failure (round-off limited, invalid arguments): next algorithm
            continue
        if value > -PENALTY:
            name = nlopt.algorithm_name(algorithm).split()[0]
            break
    else:
        u, value, name = u0, -np.inf, "failed"
    return {"start": x0.tolist(), "theta": (lo + width * u).tolist(), "value": float(value), "algorithm": name,
            "n_eval": opt.get_numevals()}


def map_estimate(log_post, bounds, *, starts: int = 8, rng: np.random.Generator, max_eval: int = 2000,
                 sample=None):
    """Maximum a posteriori point by multi-start bounded local optimisation (nlopt).

    Parameters
    ----------
    log_post : callable
        ``(W, P) -> (W,)``; nlopt calls it with ``W = 1`` (searching the unit cube of ``bounds``).
    bounds : array_like, shape (P, 2)
        Finite ``[lo, hi]`` per parameter.
    starts, max_eval : int
        Local runs and the evaluation cap of each: the first ``starts`` of ``4 * starts`` draws
        by ``sample(rng, n) -> (n, P)`` (the prior; default uniform in the box) that lie in the
        box with finite ``log_post``.

    Returns
    -------
    theta, value, details : ndarray (P,), float, dict
        Best point, its log_post, and ``starts`` (each: ``start``, ``theta``, ``value``,
        ``algorithm``, ``n_eval``), ``n_eval``, ``algorithm`` of the best, ``n_agree`` (starts
        within 1e-6 relative of the best).
    """
    b, n = _box(bounds), 4 * _integer("starts", starts)
    lo, width, fn, max_eval = b[:, 0], b[:, 1] - b[:, 0], _vectorised(log_post), _integer("max_eval", max_eval)
    draws = sample(rng, n) if sample is not None else lo + width * rng.random((n, len(b)))
    draws = np.asarray(draws, dtype=float).reshape(n, len(b))
    draws = draws[np.all((draws >= b[:, 0]) & (draws <= b[:, 1]), axis=1)]
    good = draws[np.isfinite(fn(draws))][:starts] if len(draws) else draws
    _require(len(good) > 0, f"no start with a finite log posterior among {n} draws in {b.tolist()}")

    def objective(u, grad):
        try:
            value = fn((lo + width * u)[None, :])[0]
        except Exception as exc:
            raise nlopt.ForcedStop("log_post raised") from exc
        return -value if np.isfinite(value) else PENALTY

    runs = [_local_run(objective, x0, lo, width, max_eval) for x0 in good]
    best = max(runs, key=lambda r: r["value"])
    _require(np.isfinite(best["value"]), "every local optimisation failed (nlopt BOBYQA and Nelder-Mead)")
    agree = sum(best["value"] - r["value"] <= 1e-6 * max(1.0, abs(best["value"])) for r in runs)
    return np.array(best["theta"]), best["value"], {"starts": runs, "n_eval": sum(r["n_eval"] for r in runs),
                                                    "algorithm": best["algorithm"], "n_agree": agree}


def convergence_status(n_steps: int, tau, tau_previous, acceptance: float) -> str:
    """``converged``, ``tentative`` or ``unreliable`` (rules above) from ``tau`` (P,) at ``n_steps``,
    ``tau_previous`` (P,) at the previous check (None: not converged) and the mean acceptance."""
    if not np.all(np.isfinite(tau := np.asarray(tau, dtype=float))):
        return "unreliable"
    stable = tau_previous is not None and np.all(np.abs(np.asarray(tau_previous) - tau) < TAU_CHANGE * tau)
    if n_steps >= CONVERGED_TAUS * tau.max() and stable and ACCEPTANCE[0] <= acceptance <= ACCEPTANCE[1]:
        return "converged"
    return "tentative" if n_steps >= TENTATIVE_TAUS * tau.max() else "unreliable"


def _assess(chain: np.ndarray, acceptance: float, check_every: int, cache: dict):
    """Status and tau [steps] at ``len(chain)``, against tau at the previous multiple of
    ``check_every``: emcee's ``get_autocorr_time(tol=0)`` estimate (walker-averaged, window c = 5,
    no length check); ``cache`` maps a length n to the tau of ``chain[:n]``."""
    n = len(chain)
    for m in {n, ((n - 1) // check_every) * check_every} - set(cache) - {0}:
        with np.errstate(invalid="ignore", divide="ignore"):  # a chain of a few steps: tau is NaN, said by the status
            cache[m] = emcee.autocorr.integrated_time(chain[:m], tol=0)
    previous = cache.get(((n - 1) // check_every) * check_every)
    return convergence_status(n, cache[n], previous, acceptance), cache[n]


@dataclass(frozen=True, eq=False)
class FitResult:
    """An emcee run and its diagnostics.  Burn-in ``burn = int(2 tau_max)`` (at most half the chain),
    thinning ``thin = max(1, int(tau_min / 2))``, as emcee's documentation has it; ``samples`` is emcee's
    ``get_chain(discard=burn, thin=thin, flat=True)``; ``ess = (n_steps - burn) * n_walkers / tau``."""

    chain: np.ndarray  #: (n_steps, n_walkers, P)
    log_prob: np.ndarray  #: (n_steps, n_walkers)
    samples: np.ndarray  #: (n_samples, P), flat, after burn-in and thinning
    tau: np.ndarray  #: (P,) integrated autocorrelation time [steps]
    ess: np.ndarray  #: (P,) effective sample size after burn-in
    acceptance: float  #: mean acceptance fraction
    n_steps: int
    n_walkers: int
    status: str  #: converged, tentative or unreliable
    burn: int
    thin: int

    @staticmethod
    def burn_in(tau, n: int) -> int:
        """Burn-in of a chain of ``n`` steps with autocorrelation times ``tau``: int(2 tau_max), at most n // 2."""
        return min(int(2 * tau.max()), n // 2) if np.all(np.isfinite(tau)) else n // 2

    @classmethod
    def from_chain(cls, chain, log_prob, accepted, *, check_every: int = 100, tau_cache=None) -> FitResult:
        """Diagnose ``chain`` (N, W, P), ``log_prob`` (N, W) and accepted counts (W,) (see _assess)."""
        chain, log_prob = np.asarray(chain, dtype=float), np.asarray(log_prob, dtype=float)
        n, walkers, ndim = chain.shape
        acceptance = float(np.mean(accepted) / n)
        status, tau = _assess(chain, acceptance, check_every, {} if tau_cache is None else tau_cache)
        finite = np.all(np.isfinite(tau))
        burn = cls.burn_in(tau, n)
        thin = max(1, int(0.5 * tau.min())) if finite else 1
        samples = chain[burn + thin - 1::thin].reshape(-1, ndim)
        return cls(chain, log_prob, samples, tau, (n - burn) * walkers / tau, acceptance, n, walkers, status,
                   burn, thin)

    def summary(self, names) -> dict[str, dict[str, float]]:
        """``{name: {mean, sd, q05, q50, q95}}`` of ``samples``, one name per parameter."""
        names, s = list(names), self.samples
        _require(len(names) == s.shape[1], f"summary needs {s.shape[1]} names, got {names!r}")
        stats = {"mean": s.mean(axis=0), "sd": s.std(axis=0, ddof=1),
                 **dict(zip(("q05", "q50", "q95"), np.quantile(s, [0.05, 0.5, 0.95], axis=0)))}
        return {k: {key: float(v[i]) for key, v in stats.items()} for i, k in enumerate(names)}

    def diagnostics(self) -> dict:
        """JSON-ready tau, n_steps, n_walkers, ess, acceptance, status, burn and thin."""
        keys = ("tau", "n_steps", "n_walkers", "ess", "acceptance", "status", "burn", "thin")
        return {k: v.tolist() if isinstance(v := getattr(self, k), np.ndarray) else v for k in keys}


def _write_checkpoint(path: Path, mem: emcee.backends.Backend, seed_key: str, fingerprint: dict | None) -> None:
    """The checkpoint as an HDF5 file in memory (h5py on a BytesIO: the HDF5 library never writes to disk, so a full
    disk cannot fail inside it; a failing HDF5 write used to end in a segfault), then written by Python
    (:func:`topomod.files.write_atomic`: a full disk is an OSError naming ``path``, no temporary file left)."""
    it = mem.iteration
    image = io.BytesIO()
    h5py.File(image, "w").close()  # an empty HDF5 file in memory
    hdf = emcee.backends.HDFBackend(image)  # emcee's own layout: HDFBackend(path) reads the file
    hdf.reset(mem.nwalkers, mem.ndim)
    hdf.grow(it, None)
    with hdf.open("a") as f:
        g = f[hdf.name]
        g["chain"][...], g["log_prob"][...], g["accepted"][...] = mem.chain[:it], mem.log_prob[:it], mem.accepted
        g.attrs.update({"iteration": it, "topomod_seed": seed_key,
                        **({} if fingerprint is None else {"topomod_fingerprint": json.dumps(fingerprint)}),
                        **{f"random_state_{i}": value for i, value in enumerate(mem.random_state)}})
    write_atomic(path, image.getvalue())


def _seed_key(seed) -> str:
    seq = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(_integer("seed", seed, 0))
    return json.dumps({"entropy": str(seq.entropy), "spawn_key": list(seq.spawn_key)})


def _short(value) -> str:
    """A fingerprint value for a message: sha256 digests cut to 12 hex digits."""
    return re.sub(r"\b([0-9a-f]{12})[0-9a-f]{52}\b", r"\1..", str(value))


def fingerprint_differences(held: dict, now: dict) -> list[str]:
    """What differs between the fingerprint stored in a chain (``held``) and the current one (``now``), key by
    key in the order of ``now`` (then the keys only the chain has): one phrase per difference."""
    out = []
    for key in [*now, *(k for k in held if k not in now)]:
        if key not in held:
            out.append(f"{key} is new ({_short(now[key])} now, not in the chain)")
        elif key not in now:
            out.append(f"{key} is missing ({_short(held[key])} in the chain, not given now)")
        elif held[key] != now[key]:
            out.append(f"{key} differs ({_short(held[key])} in the chain, {_short(now[key])} now)")
    return out


def check_resume(path, *, walkers: int, ndim: int, seed, fingerprint: dict | None = None) -> int:
    """Raise :class:`ModelInputError` unless the checkpoint ``path`` can be continued by a run of ``walkers``
    walkers in ``ndim`` dimensions from ``seed`` under ``fingerprint`` (when given: the chain must hold the
    same); one line naming the first difference.  Returns the steps it holds (0: no file)."""
    path = Path(path)
    if not path.exists():
        return 0
    reader = emcee.backends.HDFBackend(str(path), read_only=True)
    try:
        initialized = reader.initialized
        with reader.open() as f:
            attrs = dict(f[reader.name].attrs) if initialized else {}
    except OSError as exc:
        raise ModelInputError(f"cannot resume {path}: not an HDF5 file of emcee ({exc})") from None
    _require(initialized, f"cannot resume {path}: it holds no emcee chain")
    if fingerprint is not None:
        _require("topomod_fingerprint" in attrs, f"cannot resume {path}: it holds no fingerprint of its posterior "
                                                 f"(written before topomod recorded one); start a new chain")
        diff = fingerprint_differences(json.loads(attrs["topomod_fingerprint"]), fingerprint)
        more = f"; {len(diff) - 1} more difference(s): " + ", ".join(d.split(" (")[0] for d in diff[1:]) \
            if len(diff) > 1 else ""
        _require(not diff, f"cannot resume {path}: {diff[0] if diff else ''}{more}")
    held = tuple(map(int, reader.shape))
    _require(held == (walkers, ndim), f"cannot resume {path}: it holds {held}, not (walkers, P) = {(walkers, ndim)}")
    key = _seed_key(seed)
    stored = attrs.get("topomod_seed", key)
    _require(stored == key, f"cannot resume {path}: it was run with seed {stored}, not {key}")
    return int(attrs.get("iteration", 0))


def _open(path, resume: bool, walkers: int, ndim: int, seed, fingerprint) -> emcee.backends.Backend:
    """In-memory backend, empty or loaded from the checkpoint ``path``."""
    mem = emcee.backends.Backend()
    mem.reset(walkers, ndim)
    if path is None or not path.exists():
        return mem
    if not resume:
        raise FileExistsError(f"{path} already holds a chain; pass resume=True to continue it, or a new path")
    if check_resume(path, walkers=walkers, ndim=ndim, seed=seed, fingerprint=fingerprint) > 0:
        # random_state: the 5 elements of RandomState.get_state(), as emcee reads them
        reader = emcee.backends.HDFBackend(str(path), read_only=True)
        mem.chain, mem.log_prob, mem.random_state = reader.get_chain(), reader.get_log_prob(), reader.random_state
        mem.accepted, mem.iteration = reader.accepted.astype(float), int(reader.iteration)
    return mem


def _initial_state(fn, start, scale, walkers, seq) -> emcee.State:
    """Walkers in a ball around ``start`` (any at -inf redrawn), a RandomState: children of ``seq``."""
    ball_seq, mcmc_seq = streams.child(seq, 0), streams.child(seq, 1)
    rng = np.random.default_rng(ball_seq)
    _require(np.isfinite(fn(start[None, :])[0]), f"log_post(start) is not finite at start = {start.tolist()}")
    coords = start + scale * rng.standard_normal((walkers, start.size))
    lp = fn(coords)
    for _ in range(1000):
        if not (bad := ~np.isfinite(lp)).any():
            break
        coords[bad] = start + scale * rng.standard_normal((bad.sum(), start.size))
        lp[bad] = fn(coords[bad])
    _require(np.all(np.isfinite(lp)), f"cannot place {walkers} walkers with finite log_post around {start.tolist()}")
    state = np.random.RandomState(np.random.MT19937(mcmc_seq)).get_state()
    return emcee.State(coords, log_prob=lp, random_state=state)


def _checked(mem, it: int, check_every: int, taus: dict, stage) -> str:
    """The status of the convergence check at ``it`` steps, reported to ``stage`` (tau_max, smallest ESS, status)."""
    status, tau = _assess(mem.chain[:it], mem.accepted.mean() / it, check_every, taus)
    if np.all(np.isfinite(tau)):
        ess = (it - FitResult.burn_in(tau, it)) * mem.nwalkers / tau  # as FitResult.from_chain
        stage.note(f"check: tau_max {tau.max():.1f}, ESS min {ess.min():.0f}, {status}")
    else:
        stage.note(f"check: tau not yet defined, {status}")
    return status


def run_emcee(log_post, start, *, walkers: int, steps: int, seed, backend=None, resume: bool = False,
              check_every: int = 100, progress=None, ball: float = 1e-3, bounds=None,
              moves=None, fingerprint: dict | None = None) -> FitResult:
    """Sample ``log_post`` with emcee's ensemble sampler until converged or ``steps`` steps.

    Parameters
    ----------
    log_post : callable
        Vectorised ``(W, P) -> (W,)`` log posterior.
    start : array_like, shape (P,)
        Centre of the initial ball (e.g. the MAP point); ``log_post(start)`` must be finite.
    walkers, steps, seed : int
        Ensemble size (>= 2 P), step cap, and the seed (or a SeedSequence) of ball and sampler.
    backend, resume : str or Path, bool
        HDF5 checkpoint, rewritten at every check.  An existing file is an error unless
        ``resume``; ``resume`` without a file starts a new run.
    check_every : int
        Steps between convergence checks (at its multiples).
    progress : topomod.progress.Reporter, optional
        Reports the stage "fit: emcee" (steps) and, at each check, tau_max, the smallest ESS and the status.
    ball : float
        Initial spread relative to the width of ``bounds`` (P, 2), else to ``|start|`` (1 at 0).
    moves : optional
        emcee moves (default stretch, a = 2); the same ones when resuming.
    fingerprint : dict, optional
        What defines ``log_post``, ``{what: value}`` (JSON-ready), stored in the checkpoint; resuming a chain
        that holds another (or none) is refused naming the first difference (:func:`check_resume`).
    """
    start = np.asarray(start, dtype=float).reshape(-1)
    _require(np.all(np.isfinite(start)) and ball > 0, f"start must be finite, ball > 0: {start.tolist()}, {ball!r}")
    walkers = _integer("walkers (>= 2 P)", walkers, 2 * start.size)
    steps, check_every = _integer("steps", steps), _integer("check_every", check_every)
    seq = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(_integer("seed", seed, 0))
    seed_key = _seed_key(seq)
    width = np.diff(_box(bounds), axis=1)[:, 0] if bounds is not None else np.where(start, abs(start), 1.0)
    fn, path = _vectorised(log_post), None if backend is None else Path(backend)
    mem = _open(path, resume, walkers, start.size, seq, fingerprint)
    it, taus = mem.iteration, {}
    _require(it <= steps, f"{path} already holds {it} steps, more than steps = {steps}")
    state = mem.get_last_sample() if it else _initial_state(fn, start, ball * width, walkers, seq)
    sampler = emcee.EnsembleSampler(walkers, start.size, fn, moves=moves, vectorize=True, backend=mem)
    with reporter(progress).stage("fit: emcee", steps, unit="steps", done=it, cap=True) as stage:
        while not it or (_checked(mem, it, check_every, taus, stage) != "converged" and it < steps):
            n = min(check_every - it % check_every, steps - it)
            for state in sampler.sample(state, iterations=n, skip_initial_state_check=it > 0):
                stage.update(1)
            it = mem.iteration
            if path is not None:
                _write_checkpoint(path, mem, seed_key, fingerprint)
    return FitResult.from_chain(mem.chain[:it], mem.log_prob[:it], mem.accepted, check_every=check_every,
                                tau_cache=taus)
