"""claims.py's statistics against rliable's (Agarwal et al., 2021, "Deep RL at the Edge of the Statistical
Precipice"), on the same score matrices. Optional: skipped as a whole without rliable
(``pip install -r requirements-rliable.txt``; CI's latest job installs it, .ci/run).

A score matrix here is (S training seeds, E evaluation episodes); rliable's is (runs, tasks): a training
seed is a run and an evaluation episode a task. What is compared, and where the definitions differ:

- IQM (``claims.iqm``, rliable's ``metrics.aggregate_iqm``, scipy's trim_mean of 25% a side): the same
  values averaged. Equal exactly on integer-valued scores (every sum is exact); otherwise to 1e-15 of the
  largest score (the middle values are summed in another order). claims.iqm also leaves out non-finite
  values, which rliable does not: compared on finite matrices only.
- Probability of improvement (``claims.probability_of_improvement``, rliable's
  ``metrics.probability_of_improvement``): the same statistic, a Mann-Whitney U per task divided by
  S_x S_y (ties count 1/2), averaged over tasks, with "improvement" reversed: claims' P(X < Y) (lower is
  better: energy, starts, violations) is rliable's P(Y > X). Equal to 1e-15 (the same sums in another
  order). rliable gives a task 0.5 when the two columns are identical, which the U formula gives too; a
  NaN score makes rliable's NaN, while claims counts it neither below nor tied: compared on finite scores.
- Bootstrap intervals (``claims.Bootstrap``, rliable's ``library.get_interval_estimates``, both the
  percentile method at 2.5 and 97.5 %): the resampling schemes differ. rliable's stratified bootstrap draws
  the runs of each task independently (and, with task_bootstrap, the tasks); claims draws whole seeds
  (rows, so that a seed's scores stay together: one trained agent plays every scenario) and whole episodes
  (columns, the same draw for every agent, so comparisons stay paired). The two coincide where a matrix
  has one episode (both draw seeds) or one seed (both draw episodes), and there the intervals are compared,
  within Monte Carlo tolerances stated in each test. Where seeds differ across all episodes, claims'
  interval is wider than rliable's, as it should be: a test checks that too.

rliable draws its resamples from NumPy's global generator (np.random.choice); the tests hand it a seeded
Generator's ``choice`` instead (monkeypatch), so they are repeatable and leave the global state alone.
rliable.library imports arch, which fails to import on pandas 3 (requirements-rliable.txt holds pandas
below 3): if it does not import here, the bootstrap tests skip and say why, and the rest still run.
"""
import numpy as np
import pytest

metrics = pytest.importorskip("rliable.metrics",
                              reason="the cross-check needs rliable: pip install -r requirements-rliable.txt")
try:
    from rliable import library
    LIBRARY_ERROR = None
except Exception as error:         # arch on pandas 3 raises TypeError at import, not ImportError
    library, LIBRARY_ERROR = None, f"{type(error).__name__}: {error}"

import claims  # noqa: E402

needs_library = pytest.mark.skipif(
    library is None, reason=f"rliable.library does not import here ({LIBRARY_ERROR}); "
                            f"pip install -r requirements-rliable.txt pins what it needs")
MEAN_RESAMPLES = 10_000  # both bootstraps' resamples for a mean's interval (claims' default is 2,000)
P_RESAMPLES = 2_000      # and for a probability of improvement's (rliable's costs ~1 ms a resample)


def score_matrices(rng):
    """Matrices shaped and valued like the project's (reproduce.score_matrices): energy in kWh with a
    seed effect, chiller starts and violation steps as small integers (many ties), a one-row controller,
    and shapes from one seed or one episode up."""
    out = []
    for S, E in ((1, 1), (1, 12), (3, 1), (3, 12), (5, 12), (4, 7), (10, 3)):
        seed_effect = rng.normal(0.0, 150.0, (S, 1))
        out.append(4000.0 + seed_effect + rng.normal(0.0, 80.0, (S, E)))          # energy_kwh
        out.append(rng.poisson(3.0, (S, E)).astype(float))                         # chiller_starts
        out.append(np.where(rng.random((S, E)) < 0.6, 0.0, rng.poisson(4.0, (S, E))).astype(float))
    return out


@pytest.fixture
def seeded_rliable(monkeypatch):
    """rliable's resampling through a seeded Generator (it calls np.random.choice(n, shape, replace=True))."""
    monkeypatch.setattr(np.random, "choice", np.random.default_rng(12).choice)


def test_iqm_is_rliables():
    for m in score_matrices(np.random.default_rng(0)):
        ours, theirs = claims.iqm(m), float(metrics.aggregate_iqm(m))
        if np.all(m == np.round(m)):
            assert ours == theirs, m.shape
        else:
            assert abs(ours - theirs) <= 1e-15 * np.max(np.abs(m)), m.shape


def test_iqm_is_rliables_on_every_size_and_its_trimming():
    """Every count of scores from 1 to 40 (the trim is floor(n / 4) a side for both), with ties."""
    rng = np.random.default_rng(1)
    for n in range(1, 41):
        m = rng.integers(0, 6, (1, n)).astype(float)
        assert claims.iqm(m) == float(metrics.aggregate_iqm(m)), n


def test_probability_of_improvement_is_rliables_reversed():
    """claims' P(X < Y) is rliable's P(Y > X), for X and Y with other numbers of seeds, ties and
    identical columns included; and claims' batched form (the bootstrap's) is the same per matrix."""
    matrices = score_matrices(np.random.default_rng(2))
    pairs = [(x, y) for i, x in enumerate(matrices) for j, y in enumerate(matrices)
             if x.shape[1] == y.shape[1] and i % 3 == j % 3]           # one metric, as claims compares
    assert any(np.array_equal(x, y) for x, y in pairs) and any(x.shape[0] != y.shape[0] for x, y in pairs)
    for x, y in pairs:
        ours = float(claims.probability_of_improvement(x, y))
        assert ours == pytest.approx(float(metrics.probability_of_improvement(y, x)), abs=1e-15)
    x, y = matrices[9], matrices[12]                      # (3, 12) and (5, 12), energy
    rng = np.random.default_rng(3)
    stacked_x, stacked_y = x + rng.normal(0, 50, (4,) + x.shape), y + rng.normal(0, 50, (4,) + y.shape)
    batched = claims.probability_of_improvement(stacked_x, stacked_y)
    for i in range(4):
        assert batched[i] == pytest.approx(metrics.probability_of_improvement(stacked_y[i], stacked_x[i]),
                                           abs=1e-15)


def rliable_interval(resamples, statistic, scores, task_bootstrap=False):
    """(estimate, low, high) of rliable's 95% percentile interval; scores one matrix or a list of them."""
    estimates, intervals = library.get_interval_estimates(
        {"x": scores}, lambda *m: np.array([statistic(*m)]), task_bootstrap=task_bootstrap, reps=resamples)
    return float(np.ravel(estimates["x"])[0]), float(intervals["x"][0, 0]), float(intervals["x"][1, 0])


def claims_interval(resamples, statistic, *matrices):
    """(estimate, low, high) of claims' 95% percentile interval."""
    boot = claims.Bootstrap(matrices[0].shape[1], np.random.default_rng(5), resamples)
    return boot.interval(statistic, *matrices)


def assert_ends_within(ours, theirs, fraction):
    """The same estimate, and each end within ``fraction`` of rliable's interval's width."""
    assert ours[0] == pytest.approx(theirs[0], rel=1e-15)
    width = theirs[2] - theirs[1]
    assert width > 0 and max(abs(ours[1] - theirs[1]), abs(ours[2] - theirs[2])) < fraction * width, \
        (ours, theirs)


@needs_library
def test_bootstrap_of_the_mean_over_seeds_is_rliables(seeded_rliable):
    """One episode, ten seeds: both draw the seeds with replacement. The ends agree within 5% of the
    interval's width: for a near-normal bootstrap distribution the 2.5th percentile of 10,000 resamples has
    a standard error of sqrt(0.025 x 0.975 / 10,000) / phi(1.96) = 0.027 of its sd, 0.7% of the width (3.92
    sd), so 5% is 5 standard errors of the difference of two such estimates."""
    m = 4000.0 + np.random.default_rng(6).normal(0.0, 150.0, (10, 1))
    assert_ends_within(claims_interval(MEAN_RESAMPLES, claims._mean, m),
                       rliable_interval(MEAN_RESAMPLES, metrics.aggregate_mean, m), 0.05)


@needs_library
def test_bootstrap_of_the_mean_over_episodes_is_rliables_task_bootstrap(seeded_rliable):
    """One seed (HBP, the optimum), thirty episodes: claims draws the episodes, rliable with task_bootstrap
    draws the tasks (its runs are one). Within 5% of the width, as above."""
    m = 4000.0 + np.random.default_rng(7).normal(0.0, 80.0, (1, 30))
    assert_ends_within(claims_interval(MEAN_RESAMPLES, claims._mean, m),
                       rliable_interval(MEAN_RESAMPLES, metrics.aggregate_mean, m, task_bootstrap=True), 0.05)


@needs_library
def test_bootstrap_of_the_probability_of_improvement_is_rliables(seeded_rliable):
    """One episode, eight seeds of each agent: both draw each agent's seeds independently (rliable's
    StratifiedIndependentBootstrap). P takes the values k/64, so the ends may differ by a step of 1/64 and
    Monte Carlo error (for 2,000 resamples ~0.06 sd, ~0.006 here): within 2/64."""
    rng = np.random.default_rng(9)
    x, y = rng.normal(0.0, 1.0, (8, 1)), rng.normal(0.3, 1.0, (8, 1))          # P(X < Y) = 39/64
    ours = claims_interval(P_RESAMPLES, claims.probability_of_improvement, x, y)
    theirs = rliable_interval(P_RESAMPLES, metrics.probability_of_improvement, [y, x])
    assert ours[0] == pytest.approx(theirs[0], abs=1e-15)
    assert 0.0 < theirs[1] and theirs[2] < 1.0 and theirs[2] - theirs[1] > 0.2, theirs   # ends not clamped
    assert max(abs(ours[1] - theirs[1]), abs(ours[2] - theirs[2])) <= 2 / 64, (ours, theirs)


@needs_library
def test_where_the_schemes_differ_claims_keeps_a_seeds_scores_together(seeded_rliable):
    """Three seeds that differ on every one of 30 episodes (a trained agent's seed effect): claims draws
    whole seeds, so its interval spans the seeds' spread; rliable draws a run per task independently, which
    averages the seed effect over the tasks, so its interval is several times narrower."""
    rng = np.random.default_rng(9)
    m = 4000.0 + np.array([[-200.0], [0.0], [200.0]]) + rng.normal(0.0, 20.0, (3, 30))
    ours = claims_interval(P_RESAMPLES, claims._mean, m)
    theirs = rliable_interval(P_RESAMPLES, metrics.aggregate_mean, m, task_bootstrap=True)
    assert (ours[2] - ours[1]) > 3 * (theirs[2] - theirs[1]), (ours, theirs)
