"""Tests of inference/priors.py and inference/sampler.py.

Oracles and tolerances:
- priors: scipy.stats for logpdf, ppf, mean and sd (1e-12: the same closed forms in double
  precision); a binomial bound (5 sigma) on the fraction of draws below ppf(q) for sample/ppf.
- MAP: the analytic mode of a Gaussian, free and on a bound (1e-6 sd: nlopt's xtol is 1e-10 of
  the box, the rest is the flatness of the objective at its maximum).
- emcee: brute-force grid posteriors (midpoint rule on a fine grid, never the analytic answer);
  means within 0.1 sd and sds within 10 % (with ESS >= 2000 the Monte Carlo error of a mean is
  about 0.02 sd and of an sd about 2 %, so these are > 4 sigma bounds).
- status rules: AR(1) chains of known tau = (1 + phi) / (1 - phi).
- resume: an uninterrupted run with the same seed and length, bit for bit.
"""

from __future__ import annotations

import io
import json
import math
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import emcee
import h5py
import nlopt
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as hst
from scipy import stats

import topomod.inference.sampler as sampler
from topomod.inference.priors import PRIORS, PriorSet, prior_from_spec
from topomod.inference.sampler import FitResult, convergence_status, map_estimate, run_emcee
from topomod.model.errors import ModelInputError
from topomod.progress import Reporter

ROOT = Path(__file__).resolve().parents[2]

# --------------------------------------------------------------------------------------------
# Priors
# --------------------------------------------------------------------------------------------

CASES = {
    "uniform": ({"uniform": [0.5, 2.0]}, stats.uniform(0.5, 1.5)),
    "normal": ({"normal": [1.0, 2.0]}, stats.norm(1.0, 2.0)),
    "halfnormal": ({"halfnormal": 1.5}, stats.halfnorm(scale=1.5)),
    "lognormal": ({"lognormal": [0.2, 0.5]}, stats.lognorm(0.5, scale=math.exp(0.2))),
    "truncnormal": ({"truncnormal": [0.3, 0.7, 0.5, 4.0]}, stats.truncnorm(0.2 / 0.7, 3.7 / 0.7, 0.3, 0.7)),
    "truncnormal-one-sided": ({"truncnormal": [0.0, 1.0, -math.inf, 0.5]}, stats.truncnorm(-np.inf, 0.5)),
    "truncnormal-tail": ({"truncnormal": [0.0, 1.0, 3.0, 6.0]}, stats.truncnorm(3.0, 6.0)),
}
X = np.concatenate([np.linspace(-3.0, 8.0, 1101), [0.0, 0.5, 2.0, 3.0, 4.0, 6.0]])


@pytest.mark.parametrize("case", CASES)
def test_logpdf_matches_scipy_and_is_minus_inf_outside(case):
    spec, ref = CASES[case]
    prior = prior_from_spec("p", spec)
    got, want = prior.logpdf(X), ref.logpdf(X)
    inside = np.isfinite(want)
    np.testing.assert_array_equal(np.isfinite(got), inside)
    assert np.all(got[~inside] == -np.inf)
    np.testing.assert_allclose(got[inside], want[inside], rtol=1e-12, atol=1e-12)
    assert prior.logpdf(np.nan) == -np.inf and np.ndim(prior.logpdf(1.0)) == 0
    assert prior.logpdf(np.inf) == prior.logpdf(-np.inf) == -np.inf


@pytest.mark.parametrize("case", CASES)
def test_ppf_mean_sd_bounds_match_scipy(case):
    spec, ref = CASES[case]
    prior = prior_from_spec("p", spec)
    u = np.linspace(0.001, 0.999, 999)
    np.testing.assert_allclose(prior.ppf(u), ref.ppf(u), rtol=1e-12, atol=1e-12)
    assert np.all(np.isnan(prior.ppf([-0.1, 1.1])))
    assert prior.mean == pytest.approx(ref.mean(), rel=1e-12, abs=1e-12)
    assert prior.sd == pytest.approx(ref.std(), rel=1e-12, abs=1e-12)
    lo, hi = prior.bounds
    slo, shi = ref.support()
    assert lo == (slo if np.isfinite(slo) else pytest.approx(ref.mean() - 10 * ref.std()))
    assert hi == (shi if np.isfinite(shi) else pytest.approx(ref.mean() + 10 * ref.std()))
    assert prior.describe().startswith(next(iter(spec)) + " = ")


@pytest.mark.parametrize("case", CASES)
def test_sample_is_consistent_with_ppf(case):
    """P(X <= ppf(q)) = q with scipy's ppf: the fraction of 20 000 draws within 5 binomial sigma."""
    spec, ref = CASES[case]
    prior = prior_from_spec("p", spec)
    n = 20_000
    draws = prior.sample(np.random.default_rng(7), n)
    assert draws.shape == (n,) and np.all(np.isfinite(prior.logpdf(draws)))
    for q in (0.05, 0.25, 0.5, 0.75, 0.95):
        assert abs(np.mean(draws <= ref.ppf(q)) - q) < 5 * math.sqrt(q * (1 - q) / n)


def test_fixed_prior():
    prior = prior_from_spec("p", {"fixed": 2.5})
    assert prior.fixed and prior.bounds == (2.5, 2.5) and prior.sd == 0.0
    np.testing.assert_array_equal(prior.logpdf([2.5, 2.4]), [0.0, -np.inf])
    np.testing.assert_array_equal(prior.sample(np.random.default_rng(0), 3), [2.5] * 3)


@given(x=hst.floats(allow_nan=True, allow_infinity=True), case=hst.sampled_from(sorted(CASES)))
@settings(max_examples=200, deadline=None)
def test_logpdf_never_raises(x, case):
    value = prior_from_spec("p", CASES[case][0]).logpdf(x)
    assert value == -np.inf or np.isfinite(value)


BAD_SPECS = [
    {"uniform": [1.0, 0.0]}, {"uniform": [0.0]}, {"uniform": [0.0, math.nan]}, {"normal": [0.0, -1.0]},
    {"normal": [True, 1.0]}, {"halfnormal": [1.0]}, {"halfnormal": 0.0}, {"lognormal": [0.0, 0.0]},
    {"truncnormal": [0.0, 1.0, 2.0, 1.0]}, {"fixed": "a"}, {"fixed": math.inf}, {"gauss": [0.0, 1.0]},
    {"uniform": [0.0, 1.0], "normal": [0.0, 1.0]}, [0.0, 1.0], 3.0, {},
]


@pytest.mark.parametrize("spec", BAD_SPECS, ids=repr)
def test_bad_spec_names_parameter_spec_and_forms(spec):
    with pytest.raises(ModelInputError) as info:
        prior_from_spec("tip_relief", spec)
    message = str(info.value)
    assert "'tip_relief'" in message and repr(spec) in message
    assert all(f"{{ {kind} = " in message for kind in PRIORS)


def test_prior_set():
    specs = {"a": {"normal": [0.0, 1.0]}, "k": {"fixed": 3.0}, "b": {"uniform": [0.0, 2.0]}}
    ps = PriorSet.from_spec(specs)
    assert ps.names == ["a", "k", "b"] and ps.free_names == ["a", "b"] and ps.fixed == {"k": 3.0}
    assert ps.to_dict() == specs and PriorSet.from_spec(ps.to_dict()).to_dict() == specs
    theta = np.array([[0.3, 1.0], [0.0, 2.5], [np.nan, 1.0]])
    want = stats.norm.logpdf(theta[:, 0]) + stats.uniform(0, 2).logpdf(theta[:, 1])
    np.testing.assert_allclose(ps.logpdf(theta), np.where(np.isnan(want), -np.inf, want), rtol=1e-12)
    assert ps.logpdf(theta[0]).shape == ()
    np.testing.assert_array_equal(ps.full(theta[:2]), [[0.3, 3.0, 1.0], [0.0, 3.0, 2.5]])
    np.testing.assert_allclose(ps.bounds, [[-10.0, 10.0], [0.0, 2.0]])
    draws = ps.sample(np.random.default_rng(1), 50)
    assert draws.shape == (50, 2) and np.all(np.isfinite(ps.logpdf(draws)))
    assert "k" in ps.describe() and "fixed = 3" in ps.describe()
    with pytest.raises(ModelInputError, match="last axis 2"):
        ps.logpdf(np.zeros((4, 3)))


# --------------------------------------------------------------------------------------------
# MAP
# --------------------------------------------------------------------------------------------

def gaussian(mu, sd, rho):
    """Vectorised log density (W, 2) -> (W,) of a correlated Gaussian, max 0 at mu; elementwise
    arithmetic only, so results are bit-identical across processes."""
    cov = np.array([[sd[0] ** 2, rho * sd[0] * sd[1]], [rho * sd[0] * sd[1], sd[1] ** 2]])
    q = np.linalg.inv(cov)

    def log_density(theta):
        d0, d1 = theta[:, 0] - mu[0], theta[:, 1] - mu[1]
        return -0.5 * (q[0, 0] * d0 * d0 + 2.0 * q[0, 1] * d0 * d1 + q[1, 1] * d1 * d1)
    return log_density, q


def test_map_gaussian_interior():
    mu, sd = np.array([0.5, -1.0]), np.array([1.0, 2.0])
    log_post, _ = gaussian(mu, sd, 0.8)
    theta, value, details = map_estimate(log_post, [[-5.0, 5.0], [-8.0, 8.0]], rng=np.random.default_rng(0))
    np.testing.assert_allclose(theta, mu, atol=1e-6 * sd.min())
    assert value == pytest.approx(0.0, abs=1e-10)
    assert details["algorithm"] == "BOBYQA" and details["n_agree"] == 8 and len(details["starts"]) == 8


def test_map_on_the_bound():
    """Mode outside the box in x: the constrained maximum is x = 1, y = mu_y - q01/q11 (1 - mu_x)."""
    mu = np.array([1.5, 0.2])
    log_post, q = gaussian(mu, np.array([1.0, 1.0]), 0.6)
    prior = PriorSet.from_spec({"x": {"uniform": [0.0, 1.0]}, "y": {"uniform": [-1.0, 1.0]}})
    theta, _, _ = map_estimate(log_post, prior.bounds, rng=np.random.default_rng(1), sample=prior.sample)
    want = [1.0, mu[1] - q[0, 1] / q[1, 1] * (1.0 - mu[0])]
    np.testing.assert_allclose(theta, want, atol=1e-6)


def test_map_minus_inf_region_and_fallback(monkeypatch):
    """-inf (an unbounded cut) is a finite penalty for nlopt; a failing BOBYQA falls back."""
    log_gauss, _ = gaussian(np.array([0.0, 0.0]), np.array([1.0, 1.0]), 0.0)

    def log_post(theta):
        return np.where(theta[:, 0] + theta[:, 1] < -1.0, -np.inf, log_gauss(theta))

    theta, _, _ = map_estimate(log_post, [[-3.0, 3.0], [-3.0, 3.0]], rng=np.random.default_rng(2))
    np.testing.assert_allclose(theta, [0.0, 0.0], atol=1e-6)
    monkeypatch.setattr(sampler, "ALGORITHMS", (nlopt.AUGLAG, nlopt.LN_NELDERMEAD))  # AUGLAG: no local opt
    theta, _, details = map_estimate(log_post, [[-3.0, 3.0], [-3.0, 3.0]], rng=np.random.default_rng(2))
    assert {r["algorithm"] for r in details["starts"]} == {"Nelder-Mead"}
    np.testing.assert_allclose(theta, [0.0, 0.0], atol=1e-5)


def test_map_errors_of_log_post_propagate():
    def log_post(theta):
        if len(theta) == 1:
            raise ZeroDivisionError("inside the model")
        return np.zeros(len(theta))

    with pytest.raises(ZeroDivisionError, match="inside the model"):
        map_estimate(log_post, [[0.0, 1.0]], rng=np.random.default_rng(0))
    with pytest.raises(ModelInputError, match="bounds"):
        map_estimate(log_post, [[1.0, 0.0]], rng=np.random.default_rng(0))


# --------------------------------------------------------------------------------------------
# emcee against grid posteriors
# --------------------------------------------------------------------------------------------

def grid_moments(log_post, box, n=(800, 800)):
    """Posterior mean and sd per parameter by the midpoint rule on an n[0] x n[1] grid over box."""
    axes = [lo + (np.arange(k) + 0.5) * (hi - lo) / k for (lo, hi), k in zip(box, n)]
    gx, gy = np.meshgrid(*axes, indexing="ij")
    lp = log_post(np.column_stack([gx.ravel(), gy.ravel()]))
    w = np.exp(lp - lp.max())
    w /= w.sum()
    pts = np.column_stack([gx.ravel(), gy.ravel()])
    mean = w @ pts
    return mean, np.sqrt(w @ (pts - mean) ** 2)


def check_against_grid(result, mean, sd):
    assert result.status == "converged", result.diagnostics()
    assert result.ess.min() >= 2000, result.diagnostics()
    got_mean, got_sd = result.samples.mean(axis=0), result.samples.std(axis=0, ddof=1)
    assert np.all(np.abs(got_mean - mean) < 0.1 * sd), (got_mean, mean, sd)
    assert np.all(np.abs(got_sd / sd - 1.0) < 0.1), (got_sd, sd)


# The stretch move with a = 2 accepts about 72 % of proposals in two dimensions whatever the target
# (it is affine invariant), above the 0.7 limit of `converged`; a = 3 mixes faster in 2-D (tau 18
# instead of 30) and accepts about 57 %.
WIDE_STRETCH = emcee.moves.StretchMove(a=3.0)


def test_emcee_correlated_gaussian_against_grid():
    mu, sd = np.array([0.5, -1.0]), np.array([1.0, 2.0])
    log_post, _ = gaussian(mu, sd, 0.8)
    box = [[mu[0] - 8 * sd[0], mu[0] + 8 * sd[0]], [mu[1] - 8 * sd[1], mu[1] + 8 * sd[1]]]
    result = run_emcee(log_post, mu, walkers=64, steps=10_000, seed=3, bounds=box, moves=WIDE_STRETCH)
    check_against_grid(result, *grid_moments(log_post, box))


def test_emcee_gaussian_cut_by_uniform_prior_against_grid():
    """Gaussian likelihood times a uniform box whose edge x = 0 passes near the mode."""
    prior = PriorSet.from_spec({"x": {"uniform": [0.0, 3.0]}, "y": {"uniform": [-2.0, 2.0]}})
    log_like, _ = gaussian(np.array([0.3, 0.2]), np.array([1.0, 0.8]), 0.5)

    def log_post(theta):
        return prior.logpdf(theta) + log_like(theta)

    start, _, _ = map_estimate(log_post, prior.bounds, rng=np.random.default_rng(4), sample=prior.sample)
    result = run_emcee(log_post, start, walkers=64, steps=10_000, seed=5, bounds=prior.bounds, moves=WIDE_STRETCH)
    check_against_grid(result, *grid_moments(log_post, prior.bounds))
    assert np.all(np.isfinite(prior.logpdf(result.samples)))


def test_emcee_banana_against_grid():
    """x ~ N(0, 1), y | x ~ N(x^2 - 1, 1): curved, y skewed; emcee's default stretch move.

    (Over 12 seeds the worst errors were 0.04 sd in a mean and 4.4 % in an sd.)"""
    def log_post(theta):
        x, y = theta[:, 0], theta[:, 1]
        return -0.5 * x * x - 0.5 * (y - x * x + 1.0) ** 2

    result = run_emcee(log_post, [0.0, -1.0], walkers=64, steps=20_000, seed=5)
    check_against_grid(result, *grid_moments(log_post, [[-7.0, 7.0], [-6.0, 50.0]], n=(700, 2800)))


def test_fit_result_reports():
    log_post, _ = gaussian(np.array([0.0, 0.0]), np.array([1.0, 1.0]), 0.0)
    stream = io.StringIO()
    result = run_emcee(log_post, [0.0, 0.0], walkers=8, steps=300, seed=0, progress=Reporter(stream))
    # the progress lines (stderr not a terminal): the stage, then each convergence check (steps 100, 200, 300)
    lines = stream.getvalue().splitlines()
    assert lines[0] == "topomod: fit: emcee: started (at most 300 steps)" and lines[-1].startswith(
        f"topomod: fit: emcee: done, {result.n_steps} steps in ")
    checks = [line for line in lines if ": check: " in line]
    assert [c.split(": ")[3] for c in checks] == ["100/300 steps", "200/300 steps", "300/300 steps"][:len(checks)]
    assert len(checks) == result.n_steps // 100
    assert f"tau_max {result.tau.max():.1f}, ESS min {result.ess.min():.0f}, {result.status}" in checks[-1]
    tau = result.tau
    assert result.burn == min(int(2 * tau.max()), 150) and result.thin == max(1, int(tau.min() / 2))
    np.testing.assert_allclose(result.ess, (result.n_steps - result.burn) * result.n_walkers / tau)
    assert result.chain.shape == (300, 8, 2) and result.log_prob.shape == (300, 8)
    summary = result.summary(["a", "b"])
    assert set(summary["a"]) == {"mean", "sd", "q05", "q50", "q95"}
    assert summary["a"]["q05"] < summary["a"]["q50"] < summary["a"]["q95"]
    diagnostics = json.loads(json.dumps(result.diagnostics()))
    assert {"tau", "n_steps", "n_walkers", "ess", "acceptance", "status"} <= set(diagnostics)
    with pytest.raises(ModelInputError, match="2 names"):
        result.summary(["a"])


def test_seeding_and_input_errors():
    log_post, _ = gaussian(np.array([0.0, 0.0]), np.array([1.0, 1.0]), 0.0)
    runs = [run_emcee(log_post, [0.0, 0.0], walkers=8, steps=50, seed=s).chain for s in (0, 0, 1)]
    assert np.array_equal(runs[0], runs[1]) and not np.array_equal(runs[0], runs[2])
    seq = np.random.SeedSequence(0)
    assert np.array_equal(run_emcee(log_post, [0.0, 0.0], walkers=8, steps=50, seed=seq).chain, runs[0])
    for bad in ({"walkers": 3}, {"seed": None}, {"seed": True}, {"steps": 0}, {"ball": 0.0}):
        with pytest.raises(ModelInputError):
            run_emcee(log_post, [0.0, 0.0], **{"walkers": 8, "steps": 10, "seed": 0, **bad})
    with pytest.raises(ModelInputError, match="not finite"):
        run_emcee(lambda t: np.full(len(t), -np.inf), [0.0, 0.0], walkers=8, steps=10, seed=0)


def test_walkers_stay_in_the_support_from_a_bound():
    """Started on the bound x = 0, walkers with -inf are redrawn; no sample leaves the support."""
    prior = PriorSet.from_spec({"x": {"halfnormal": 1.0}, "y": {"normal": [0.0, 1.0]}})
    result = run_emcee(prior.logpdf, [0.0, 0.0], walkers=8, steps=20, seed=0, bounds=prior.bounds)
    assert np.all(result.chain[..., 0] >= 0.0) and np.all(np.isfinite(result.log_prob))


# --------------------------------------------------------------------------------------------
# Status rules on AR(1) chains of known autocorrelation time
# --------------------------------------------------------------------------------------------

def autocorr_time(chain):
    """emcee's estimator, as the sampler uses it."""
    return emcee.autocorr.integrated_time(chain, tol=0)


def ar1(phi, n, walkers=32, ndim=2, seed=0):
    """Stationary AR(1) chains (n, walkers, ndim); integrated autocorrelation time (1+phi)/(1-phi)."""
    e = np.random.default_rng(seed).standard_normal((n, walkers, ndim))
    x = np.empty_like(e)
    x[0] = e[0] / math.sqrt(1.0 - phi * phi)
    for t in range(1, n):
        x[t] = phi * x[t - 1] + e[t]
    return x


def status_of(chain, acceptance):
    n, walkers, _ = chain.shape
    return FitResult.from_chain(chain, np.zeros(chain.shape[:2]), np.full(walkers, acceptance * n)).status


def test_status_rules_on_ar1_chains():
    fast = ar1(0.5, 4000, walkers=64)  # tau 3: 4000 steps = 1300 tau
    assert autocorr_time(fast) == pytest.approx([3.0, 3.0], rel=0.1)
    assert status_of(fast, 0.3) == "converged"
    assert status_of(fast, 0.8) == "tentative" and status_of(fast, 0.1) == "tentative"
    medium = ar1(0.9, 600)  # tau 19: about 30 tau
    assert 20 <= 600 / autocorr_time(medium).max() < 50 and status_of(medium, 0.3) == "tentative"
    slow = ar1(0.98, 600)  # tau 99: about 6 tau
    assert 600 / autocorr_time(slow).max() < 20 and status_of(slow, 0.3) == "unreliable"


def test_convergence_status_thresholds():
    tau = np.array([10.0, 8.0])
    assert convergence_status(500, tau, tau, 0.3) == "converged"
    assert convergence_status(499, tau, tau, 0.3) == "tentative"
    assert convergence_status(500, tau, tau * 1.02, 0.3) == "tentative"  # tau changed by 2 %
    assert convergence_status(500, tau, None, 0.3) == "tentative"  # no previous check
    assert convergence_status(200, tau, tau, 0.3) == "tentative"
    assert convergence_status(199, tau, tau, 0.3) == "unreliable"
    assert convergence_status(10_000, [np.nan, 1.0], None, 0.3) == "unreliable"


# --------------------------------------------------------------------------------------------
# Checkpoints and resume
# --------------------------------------------------------------------------------------------

RUN = dict(walkers=16, steps=600, seed=11, check_every=20)
SOURCE = textwrap.dedent("""
    import numpy as np
    def log_post(theta):
        d0, d1 = theta[:, 0] - 0.5, theta[:, 1] + 1.0
        return -0.5 * (2.0 * d0 * d0 - 1.2 * d0 * d1 + d1 * d1)
""")


def load_log_post():
    namespace = {}
    exec(SOURCE, namespace)
    return namespace["log_post"]


def iteration(path):
    try:
        with h5py.File(path, "r") as f:
            return int(f["mcmc"].attrs["iteration"])
    except (OSError, KeyError):
        return 0


def test_resume_after_sigkill_is_exact(tmp_path):
    path = tmp_path / "chain.h5"
    script = SOURCE + textwrap.dedent(f"""
        import time
        from topomod.inference.sampler import run_emcee
        def slow(theta):
            time.sleep(0.004)
            return log_post(theta)
        run_emcee(slow, [0.5, -1.0], backend={str(path)!r}, **{RUN!r})
    """)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    with subprocess.Popen([sys.executable, "-c", script], cwd=tmp_path, env=env, stderr=subprocess.PIPE) as proc:
        try:
            deadline = time.monotonic() + 60
            while iteration(path) < 3 * RUN["check_every"]:
                assert proc.poll() is None, proc.stderr.read().decode()
                assert time.monotonic() < deadline, "no checkpoints written"
                time.sleep(0.05)
        finally:
            proc.send_signal(signal.SIGKILL)  # the run is killed, not stopped: no clean-up code runs
    assert proc.returncode == -signal.SIGKILL
    done = iteration(path)
    assert 3 * RUN["check_every"] <= done < RUN["steps"] and done % RUN["check_every"] == 0
    resumed = run_emcee(load_log_post(), [0.5, -1.0], backend=path, resume=True, **RUN)
    reference = run_emcee(load_log_post(), [0.5, -1.0], **RUN)
    assert resumed.n_steps == reference.n_steps == RUN["steps"]
    assert np.array_equal(resumed.chain, reference.chain)
    assert np.array_equal(resumed.log_prob, reference.log_prob)
    assert resumed.acceptance == reference.acceptance and resumed.status == reference.status
    reader = emcee.backends.HDFBackend(str(path), read_only=True)  # emcee reads the checkpoint
    assert np.array_equal(reader.get_chain(), reference.chain)
    assert np.array_equal(reader.get_chain(discard=reference.burn, thin=reference.thin, flat=True),
                          reference.samples)


def test_existing_file_needs_resume(tmp_path):
    path = tmp_path / "chain.h5"
    log_post = load_log_post()
    fresh = run_emcee(log_post, [0.5, -1.0], backend=path, resume=True, **{**RUN, "steps": 40})  # no file yet
    assert np.array_equal(fresh.chain, run_emcee(log_post, [0.5, -1.0], **{**RUN, "steps": 40}).chain)
    before = path.read_bytes()
    with pytest.raises(FileExistsError, match="resume=True"):
        run_emcee(log_post, [0.5, -1.0], backend=path, **{**RUN, "steps": 40})
    assert path.read_bytes() == before  # the previous chain is untouched
    with pytest.raises(ModelInputError, match="seed"):
        run_emcee(log_post, [0.5, -1.0], backend=path, resume=True, **{**RUN, "steps": 40, "seed": 12})
    with pytest.raises(ModelInputError, match="walkers"):
        run_emcee(log_post, [0.5, -1.0], backend=path, resume=True, **{**RUN, "steps": 40, "walkers": 8})
    longer = run_emcee(log_post, [0.5, -1.0], backend=path, resume=True, **{**RUN, "steps": 100})
    assert np.array_equal(longer.chain, run_emcee(log_post, [0.5, -1.0], **{**RUN, "steps": 100}).chain)


# --------------------------------------------------------------------------------------------
# The fingerprint of the posterior in the checkpoint, and the temporary file of a checkpoint
# --------------------------------------------------------------------------------------------

FINGERPRINT = {"data file a.csv": "sha256 " + "a" * 64, "noise model": "gaussian", "parameters": "x, y"}


def test_the_checkpoint_holds_the_fingerprint_and_a_resume_compares_it_key_by_key(tmp_path):
    path = tmp_path / "chain.h5"
    log_post = load_log_post()
    run_emcee(log_post, [0.5, -1.0], backend=path, fingerprint=FINGERPRINT, **{**RUN, "steps": 40})
    with h5py.File(path, "r") as f:
        assert json.loads(f["mcmc"].attrs["topomod_fingerprint"]) == FINGERPRINT
    before = path.read_bytes()
    cases = [
        ({**FINGERPRINT, "data file a.csv": "sha256 " + "b" * 64},
         "data file a.csv differs (sha256 aaaaaaaaaaaa.. in the chain, sha256 bbbbbbbbbbbb.. now)"),
        ({**FINGERPRINT, "noise model": "student-t (dof 4.0)", "parameters": "x, z"},
         "noise model differs (gaussian in the chain, student-t (dof 4.0) now); 1 more difference(s): parameters "
         "differs"),
        ({**FINGERPRINT, "data file b.csv": "sha256 " + "c" * 64},
         "data file b.csv is new (sha256 cccccccccccc.. now, not in the chain)"),
        ({k: v for k, v in FINGERPRINT.items() if k != "noise model"},
         "noise model is missing (gaussian in the chain, not given now)"),
    ]
    for fingerprint, difference in cases:
        with pytest.raises(ModelInputError) as info:
            run_emcee(log_post, [0.5, -1.0], backend=path, resume=True, fingerprint=fingerprint,
                      **{**RUN, "steps": 60})
        assert str(info.value) == f"cannot resume {path}: {difference}"
        assert path.read_bytes() == before  # a refused resume leaves the chain as it was
    longer = run_emcee(log_post, [0.5, -1.0], backend=path, resume=True, fingerprint=dict(FINGERPRINT),
                       **{**RUN, "steps": 60})
    assert longer.n_steps == 60


def test_a_chain_without_a_fingerprint_is_not_resumed_under_one(tmp_path):
    path = tmp_path / "chain.h5"
    run_emcee(load_log_post(), [0.5, -1.0], backend=path, **{**RUN, "steps": 20})  # as before fingerprints
    with pytest.raises(ModelInputError, match="holds no fingerprint of its posterior"):
        sampler.check_resume(path, walkers=RUN["walkers"], ndim=2, seed=RUN["seed"], fingerprint=FINGERPRINT)
    assert sampler.check_resume(path, walkers=RUN["walkers"], ndim=2, seed=RUN["seed"]) == 20
    assert sampler.check_resume(tmp_path / "none.h5", walkers=RUN["walkers"], ndim=2, seed=RUN["seed"]) == 0
    (tmp_path / "junk.h5").write_text("not hdf5")
    with pytest.raises(ModelInputError, match="not an HDF5 file of emcee"):
        sampler.check_resume(tmp_path / "junk.h5", walkers=RUN["walkers"], ndim=2, seed=RUN["seed"])


def test_checkpoints_go_through_unique_temporary_names_and_a_failed_one_leaves_the_last(tmp_path, monkeypatch):
    """No fixed chain.h5.tmp that two writers would share: each checkpoint has a name of its own beside the
    chain; a failing rename (full disk) leaves the previous checkpoint and no temporary file."""
    path = tmp_path / "chain.h5"
    moved, real = [], os.replace

    def spy(src, dst):
        moved.append(Path(src))
        real(src, dst)

    monkeypatch.setattr(os, "replace", spy)
    run_emcee(load_log_post(), [0.5, -1.0], backend=path, **{**RUN, "steps": 60})
    assert len(moved) == 3 and len({p.name for p in moved}) == 3
    assert all(p.parent == tmp_path and p.name.startswith(".chain.h5.") and p.name != "chain.h5.tmp" for p in moved)
    before = path.read_bytes()

    def full(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", full)
    with pytest.raises(OSError, match="No space left"):
        run_emcee(load_log_post(), [0.5, -1.0], backend=path, resume=True, **{**RUN, "steps": 80})
    assert path.read_bytes() == before and [p.name for p in tmp_path.iterdir()] == ["chain.h5"]
