"""The statistics and the paper's claims: every verdict of a run, judged on 95% intervals.

Read in this order:

1. Statistics over training seeds and evaluation episodes (Agarwal et al., 2021, "Deep RL at the Edge of
   the Statistical Precipice", the rliable library): :func:`iqm`, :class:`Bootstrap` (whole seeds and
   whole episodes resampled, paired on episodes across agents), :func:`probability_of_improvement`,
   :func:`summarise`, :func:`improvement_table`, :func:`return_improvements`.
2. The claims as data: :class:`Check` (one inequality: a statistic of :class:`Judge`, its threshold
   written once), :class:`ClaimSpec` (a claim's words and checks, and the agents it compares), the table
   :data:`CLAIMS` (C1-C8 of the paper, arXiv:2209.08112), and :func:`judge_claims`, which gives each one
   "holds", "does not hold", "inconclusive" or "not judged" by three-valued logic over its conditions.

Agents are named by registry.REGISTRY; a score matrix is (training seeds, evaluation episodes) of one
metric, as reproduce.score_matrices builds them.
"""
from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass

import numpy as np

import registry

BOOTSTRAP_RESAMPLES = 2000
EPISODE_STEPS = registry.EPISODE_STEPS                       # 144 five-minute steps (paper §5.2: 12 hours)
_label = registry.label                                      # how tables and figures name an agent
# the gold box of Fig. 9 (ours; the paper gives none)
PREFERENCE = {"violations_max": 1.0, "off_time_min_h": 2.0}


# ---------------------------------------------------------------------------
# 1. Statistics over training seeds and evaluation episodes
# ---------------------------------------------------------------------------
# Stage 4: statistics over training seeds and evaluation episodes
# ---------------------------------------------------------------------------
# Agarwal et al. (2021), "Deep RL at the Edge of the Statistical Precipice" (the rliable library): report
# interquartile means and bootstrap intervals stratified so that every resample keeps each agent's number of
# runs. A score matrix here is (S training seeds, E evaluation episodes). rliable resamples the runs of each
# task independently, which assumes a separate training run per task; here one trained agent plays every
# scenario, so its scores are correlated across episodes. A resample therefore draws S training seeds with
# replacement as whole rows (within each agent: the stratum) and E episodes with replacement as whole columns
# (the same draw for every agent, so that comparisons stay paired on the scenario). HBP and the optimal
# controller do not learn: their matrices have one row, and only the episodes vary.
def iqm(values, nan_is_missing: bool = False) -> float:
    """Interquartile mean: the mean of the middle 50% of ``values`` (rliable's IQM, trim 25% a side); NaN if
    there are none.

    Args:
        values: real numbers (any shape). An infinity is refused (ValueError), and so is NaN unless
            ``nan_is_missing``: then a NaN marks a value that does not exist (an episode without an off
            period has no ``avg_chiller_off_time_h``) and is left out, as the means of :func:`summarise`
            leave it out.
    """
    v = np.asarray(values, dtype=float)
    nan = np.isnan(v)
    if np.isinf(v).any() or (nan.any() and not nan_is_missing):
        raise ValueError(f"iqm: values must be finite numbers{'' if nan_is_missing else ' (no NaN)'}, got "
                         f"{int(np.isinf(v).sum())} infinities and {int(nan.sum())} NaNs among {v.size}")
    v = np.sort(v[~nan])
    if v.size == 0:
        return float("nan")
    cut = int(np.floor(0.25 * v.size))
    return float(v[cut:v.size - cut].mean())


class Bootstrap:
    """Bootstrap resamples of (S, E) score matrices: whole seeds and whole episodes, paired on episodes.

    Statistics take batched matrices, (..., S, E) -> (...), so that all resamples are one array operation.
    """

    def __init__(self, episodes: int, rng: np.random.Generator, resamples: int = BOOTSTRAP_RESAMPLES):
        self.rng, self.resamples = rng, resamples
        self.episodes = rng.integers(0, episodes, (resamples, 1, episodes))

    def resample(self, matrix) -> np.ndarray:
        """(resamples, S, E): S training seeds (rows) and the drawn episodes (columns), with replacement."""
        matrix = np.atleast_2d(np.asarray(matrix, dtype=float))
        seeds = self.rng.integers(0, matrix.shape[0], (self.resamples, matrix.shape[0], 1))
        return matrix[seeds, self.episodes]

    def interval(self, statistic, *matrices) -> tuple:
        """(estimate, 2.5th, 97.5th percentile) of ``statistic(*matrices)``, each matrix (S_i, E)."""
        matrices = [np.atleast_2d(np.asarray(m, dtype=float)) for m in matrices]
        with np.errstate(all="ignore"):
            estimate = float(statistic(*[m[None] for m in matrices])[0])
            samples = statistic(*[self.resample(m) for m in matrices])
        finite = samples[np.isfinite(samples)]
        if not np.isfinite(estimate) or finite.size == 0:
            return estimate, float("nan"), float("nan")
        low, high = np.percentile(finite, [2.5, 97.5])
        return estimate, float(low), float(high)


def _mean(m) -> np.ndarray:
    """Mean over training seeds and episodes, (..., S, E) -> (...); NaNs (no off period) left out."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)     # "mean of empty slice": all NaN gives NaN
        return np.nanmean(m, axis=(-2, -1))


def probability_of_improvement(x, y) -> np.ndarray:
    """P(X < Y): per evaluation episode, the chance a training seed of X scores below one of Y (ties 1/2),
    averaged over episodes. x: (..., S_x, E), y: (..., S_y, E) -> (...).

    rliable's probability of improvement (a Mann-Whitney U statistic per task, averaged over tasks), with
    "improvement" meaning a lower score (energy, starts, violations).
    """
    less = (x[..., :, None, :] < y[..., None, :, :]).mean(axis=(-3, -2))
    ties = (x[..., :, None, :] == y[..., None, :, :]).mean(axis=(-3, -2))
    return (less + 0.5 * ties).mean(axis=-1)



def summarise(matrices: dict, seed: int = 0) -> dict:
    """{agent: {metric: {mean, iqm, ci_low, ci_high}, "per_seed": [{metric: mean over episodes}]}}."""
    out = {}
    for agent, metrics in matrices.items():
        boot = Bootstrap(next(iter(metrics.values())).shape[1], np.random.default_rng(seed))
        out[agent] = {}
        for metric, m in metrics.items():
            mean, low, high = boot.interval(_mean, m)
            out[agent][metric] = {"mean": mean, "iqm": iqm(m, nan_is_missing=True), "ci_low": low,
                                  "ci_high": high}
        out[agent]["per_seed"] = [{metric: float(_mean(m[s:s + 1])) for metric, m in metrics.items()}
                                  for s in range(next(iter(metrics.values())).shape[0])]
    return out


IMPROVEMENTS = (("hrl", "hbp", "energy_kwh"), ("hrl", "dmpo", "energy_kwh"), ("hrl", "marl", "energy_kwh"),
                ("hrl", "dmpo", "chiller_starts"), ("hrl", "hbp", "violation_steps"))


def improvement_table(matrices: dict, seed: int = 0, pairs=IMPROVEMENTS) -> list:
    """P(X < Y) in a metric, with its 95% stratified bootstrap interval, for ``pairs`` (x, y, metric) of
    agents both in ``matrices`` (default: IMPROVEMENTS)."""
    rows = []
    for x, y, metric in pairs:
        if x in matrices and y in matrices:
            boot = Bootstrap(matrices[x][metric].shape[1], np.random.default_rng(seed))
            p, low, high = boot.interval(probability_of_improvement, matrices[x][metric], matrices[y][metric])
            rows.append({"x": x, "y": y, "metric": metric, "p": p, "ci_low": low, "ci_high": high})
    return rows



# P(X > Y in task return), in TASKS.md: does the hierarchy beat the flat agent, does the learned step goal
# add to the fixed hourly one, does a second level at all beat the flat agent
RETURN_PAIRS = (("hrl", "dmpo"), ("hrl", "marl"), ("marl", "dmpo"))


def return_improvements(matrices: dict, seed: int = 0, pairs=RETURN_PAIRS) -> list:
    """P(X > Y in task return) with its 95% stratified bootstrap interval, for ``pairs`` (x, y) of agents both
    in ``matrices`` (default: RETURN_PAIRS).

    The probability of improvement of :func:`probability_of_improvement` with the roles swapped
    (higher is better for a return): P(X > Y) = P(Y < X).
    """
    rows = []
    for x, y in pairs:
        if x in matrices and y in matrices:
            boot = Bootstrap(matrices[x]["task_return"].shape[1], np.random.default_rng(seed))
            p, low, high = boot.interval(probability_of_improvement, matrices[y]["task_return"],
                                         matrices[x]["task_return"])
            rows.append({"x": x, "y": y, "metric": "task_return", "p_x_higher": p, "ci_low": low,
                         "ci_high": high})
    return rows



# ---------------------------------------------------------------------------
# 2. The paper's claims, each judged by a rule on an interval
# ---------------------------------------------------------------------------
HOLDS, FAILS, UNSURE, NOT_JUDGED = "holds", "does not hold", "inconclusive", "not judged"
EARLY_STEPS = 100_000        # paper Fig. 3: "within the first 100,000 steps"
OPS = {">": lambda x, t: x > t, ">=": lambda x, t: x >= t, "<": lambda x, t: x < t, "<=": lambda x, t: x <= t}


@dataclass(frozen=True)
class Condition:
    """One inequality of a claim's rule, judged on the 95% interval of its quantity.

    It holds if the whole interval satisfies it, does not hold if the whole interval violates it, and is
    inconclusive if the interval straddles the threshold.
    """

    quantity: str
    estimate: float
    low: float
    high: float
    op: str
    threshold: float

    @property
    def verdict(self) -> str:
        test = OPS[self.op]
        if not np.isfinite([self.estimate, self.low, self.high]).all():
            return UNSURE
        if test(self.low, self.threshold) and test(self.high, self.threshold):
            return HOLDS
        if not test(self.low, self.threshold) and not test(self.high, self.threshold):
            return FAILS
        return UNSURE

    def as_dict(self) -> dict:
        return {"quantity": self.quantity, "estimate": self.estimate, "interval": [self.low, self.high],
                "op": self.op, "threshold": self.threshold, "verdict": self.verdict}


def all_of(verdicts) -> str:
    """Kleene's three-valued AND: fails if any fails, holds if all hold, else inconclusive."""
    verdicts = list(verdicts)
    if FAILS in verdicts:
        return FAILS
    return HOLDS if all(v == HOLDS for v in verdicts) else UNSURE


def negate(verdict: str) -> str:
    return {HOLDS: FAILS, FAILS: HOLDS}.get(verdict, verdict)


@dataclass(frozen=True)
class Claim:
    id: str
    text: str
    rule: str
    verdict: str
    conditions: tuple = ()
    note: str = ""

    def as_dict(self) -> dict:
        judged = next((c for c in self.conditions if c.verdict != HOLDS), self.conditions[0]) \
            if self.conditions else None
        return {"id": self.id, "claim": self.text, "rule": self.rule, "verdict": self.verdict,
                "interval": [judged.low, judged.high] if judged else None,
                "conditions": [c.as_dict() for c in self.conditions], "note": self.note}


def _difference_over_seeds(a, b, seed: int = 0) -> tuple:
    """mean(a) - mean(b) and its 95% bootstrap interval, each list's training seeds resampled on their own."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    rng = np.random.default_rng(seed)
    draws = a[rng.integers(0, a.size, (BOOTSTRAP_RESAMPLES, a.size))].mean(axis=1) \
        - b[rng.integers(0, b.size, (BOOTSTRAP_RESAMPLES, b.size))].mean(axis=1)
    low, high = np.percentile(draws, [2.5, 97.5])
    return float(a.mean() - b.mean()), float(low), float(high)


def returns_at(logs: dict, agent: str, steps: int) -> list:
    """Per training seed, the episode return logged last at or before ``steps`` env steps."""
    out = []
    for log in logs.get(agent, []):
        at = [r for s, r in zip(log["env_steps"], log["episode_return"]) if s <= steps]
        out.append(at[-1] if at else float("nan"))
    return out


class Judge:
    """The statistics a claim's conditions are judged on: means, differences and savings with 95% intervals.

    ``matrices`` are a part's score matrices (see score_matrices), ``logs`` the training logs (for C1).
    """

    def __init__(self, matrices: dict, logs: dict | None = None, seed: int = 0):
        self.m, self.logs, self.seed = matrices, logs or {}, seed

    def _interval(self, statistic, *matrices) -> tuple:
        episodes = np.atleast_2d(matrices[0]).shape[1]
        return Bootstrap(episodes, np.random.default_rng(self.seed)).interval(statistic, *matrices)

    def mean(self, agent, metric) -> tuple:
        return self._interval(_mean, self.m[agent][metric])

    def difference(self, a, b, metric, times: float = 1.0) -> tuple:
        """mean(a) - times * mean(b) (a difference, not a ratio, so that mean(b) = 0 is no division by
        zero)."""
        return self._interval(lambda x, y: _mean(x) - times * _mean(y), self.m[a][metric], self.m[b][metric])

    def in_every_seed(self, agent, metric) -> tuple:
        """An "at times" claim: the event happens in every training seed's episodes.

        The interval is the range of the per-seed episode means (no resampling: an event seen once has
        happened), so it holds if every seed shows the event, does not hold if none does, and is
        inconclusive if it depends on the training seed.
        """
        per_seed = np.array([_mean(row[None]) for row in self.m[agent][metric]])
        return float(per_seed.mean()), float(per_seed.min()), float(per_seed.max())

    def saving(self, a, b, metric="energy_kwh") -> tuple:
        return self._interval(lambda x, y: 1.0 - _mean(x) / _mean(y), self.m[a][metric], self.m[b][metric])

    def training_return(self, a, b, metric=None) -> tuple:
        """Training return at EARLY_STEPS, a - b over training seeds (paper Fig. 3)."""
        return _difference_over_seeds(returns_at(self.logs, a, EARLY_STEPS),
                                      returns_at(self.logs, b, EARLY_STEPS))


@dataclass(frozen=True)
class Check:
    """One condition of a claim's rule, as data: what is measured, the inequality and its threshold.

    statistic: the method of :class:`Judge` it is judged by -- "mean" (of ``agent``'s ``metric``),
    "difference" (``agent`` - ``times`` x ``other``), "saving" (1 - energy of ``agent`` / energy of
    ``other``), "in_every_seed" (the range over training seeds of ``agent``'s ``metric``) or
    "training_return" (``agent`` - ``other`` at EARLY_STEPS). The threshold is written here once; the rule
    text of RESULTS.md is built from it.
    """

    statistic: str
    agent: str
    metric: str | None
    op: str
    threshold: float
    other: str | None = None
    times: float = 1.0

    def quantity(self) -> str:
        a, b = _label(self.agent), _label(self.other) if self.other else ""
        scaled = f"{self.times:g} x " if self.times != 1.0 else ""
        return {"mean": f"{a} {self.metric}",
                "difference": f"{self.metric} {a} - {scaled}{b}",
                "saving": f"energy saving of {a} vs {b}",
                "in_every_seed": f"{a} {self.metric} (range over training seeds)",
                "training_return": f"training return at {EARLY_STEPS:,} steps, {a} - {b}"}[self.statistic]

    def rule(self) -> str:
        return f"{self.quantity()} {self.op} {self.threshold:g}"

    def judge(self, judge: Judge) -> Condition:
        args = (self.agent, self.other, self.metric) if self.other else (self.agent, self.metric)
        if self.statistic == "difference":
            args = (self.agent, self.other, self.metric, self.times)
        return Condition(self.quantity(), *getattr(judge, self.statistic)(*args), self.op, self.threshold)

    def of(self, agent: str) -> "Check":
        return dataclasses.replace(self, agent=agent)


@dataclass(frozen=True)
class ClaimSpec:
    """One claim of the paper: its id, its words, the part whose runs judge it, the agents it is about, and
    its conditions. ``others``: the conditions describe a region that ``agents[0]`` must lie in and each of
    these agents outside (C8); without them every condition must hold. A claim names every agent it compares,
    so registering a new agent never changes a verdict or its text."""

    id: str
    text: str
    part: str
    agents: tuple
    checks: tuple
    others: tuple = ()
    words: str = ""          # a few words after the generated rule (where a threshold comes from)

    def rule(self, others: tuple | None = None) -> str:
        rule = " and ".join(c.rule() for c in self.checks)
        if self.others:
            shown = self.others if others is None else others
            rule = f"{_label(self.agents[0])} inside ({rule}), {', '.join(_label(a) for a in shown)} outside"
        return f"{rule} ({self.words})" if self.words else rule


BOX = (Check("mean", "hrl", "violation_steps", "<=", PREFERENCE["violations_max"]),
       Check("mean", "hrl", "avg_chiller_off_time_h", ">=", PREFERENCE["off_time_min_h"]),
       Check("difference", "hrl", "mean_power_kw", "<", 0.0, other="hbp"))
CLAIMS = (
    ClaimSpec("C1", f"HRL reaches a higher return than DMPO within the first {EARLY_STEPS // 1000}k steps "
                    "(Fig. 3)",
              "main", ("hrl", "dmpo"), (Check("training_return", "hrl", None, ">", 0.0, other="dmpo"),),
              words="mean over training seeds"),
    ClaimSpec("C2", "DMPO cycles chillers far more often than HRL", "main", ("hrl", "dmpo"),
              (Check("difference", "dmpo", "chiller_starts", ">=", 0.0, other="hrl", times=2.0),
               Check("difference", "dmpo", "short_cycles", ">", 0.0, other="hrl"))),
    ClaimSpec("C3", "HRL alternates its chillers every few hours with n_d chillers on and keeps the "
                    "temperature inside the constraints", "main", ("hrl",),
              (Check("mean", "hrl", "handovers", ">=", 1.0), Check("mean", "hrl", "short_cycles", "<", 0.5),
               Check("mean", "hrl", "wrong_count_steps", "<=", 0.02 * EPISODE_STEPS),
               Check("mean", "hrl", "violation_steps", "<=", 0.0)),
              words="n_e != n_d on at most 2% of the steps"),
    ClaimSpec("C4", "HRL uses about 10% less energy than DMPO and 17% less than HBP (§5.4)",
              "main", ("hrl", "dmpo"),
              (Check("saving", "hrl", "energy_kwh", ">=", 0.05, other="dmpo"),
               Check("saving", "hrl", "energy_kwh", ">=", 0.085, other="hbp")), words="half the paper's"),
    ClaimSpec("C5", "DDPG and D4PG do not alternate: one chiller, or both, all episode",
              "main", ("ddpg", "d4pg"),
              tuple(Check("mean", a, "handovers", "<", 0.5) for a in ("ddpg", "d4pg"))),
    ClaimSpec("C6", "MARL at times runs zero chillers and violates the constraints", "main", ("marl",),
              tuple(Check("in_every_seed", "marl", m, ">", 0.0)
                    for m in ("zero_chiller_steps", "violation_steps"))),
    ClaimSpec("C7", "HBP violates the constraints and cycles chillers when the temperature drops", "main", (),
              tuple(Check("in_every_seed", "hbp", m, ">", 0.0)
                    for m in ("violation_steps", "chiller_starts"))),
    ClaimSpec("C8", "In Fig. 9 (28 days of training), HRL alone lies in the preference box",
              "limited", ("hrl",),
              BOX, others=("dmpo", "ddpg", "d4pg", "marl")),
)


def _where(verdict: str) -> str:
    return "inside" if verdict == HOLDS else "outside" if verdict == FAILS else "on the edge"


def _missing_words(missing: list, diverged=()) -> str:
    """Why a claim is not judged: the agents of ``missing`` whose every training diverged (``diverged``),
    then those not trained in this run."""
    names = lambda agents: ", ".join(_label(a) for a in agents)
    gone, absent = [a for a in missing if a in diverged], [a for a in missing if a not in diverged]
    return "; ".join(([f"diverged in every training of this run: {names(gone)}"] if gone else [])
                     + ([f"not trained in this run: {names(absent)}"] if absent else []))


def judge_claim(spec: ClaimSpec, judge: Judge, diverged=()) -> Claim:
    """One claim on this run: "not judged" without its agents (``diverged``: those of them whose every
    training diverged, said so), else the three-valued verdict of its rule."""
    have = set(judge.m)
    missing = [a for a in spec.agents if a not in have]
    if not spec.others:
        if missing:
            return Claim(spec.id, spec.text, spec.rule(), NOT_JUDGED, note=_missing_words(missing, diverged))
        conditions = [c.judge(judge) for c in spec.checks]
        note = ""
        if any(c.statistic == "training_return" for c in spec.checks):
            note = ", ".join(f"{_label(a)} {np.mean(returns_at(judge.logs, a, EARLY_STEPS)):.0f}"
                             for a in spec.agents)
        return Claim(spec.id, spec.text, spec.rule(), all_of(c.verdict for c in conditions),
                     tuple(conditions), note)
    alone = spec.agents[0]                # C8: inside, and each of spec.others trained in this run outside
    others = tuple(a for a in spec.others if a in have)
    text = f"{spec.text} (compared with {', '.join(_label(a) for a in others) or 'no other learned agent'})"
    if missing or not others:
        gone = [a for a in spec.others if a in diverged]
        none_of = "none of " + ", ".join(_label(a) for a in spec.others)
        why = (_missing_words(missing, diverged) if missing
               else f"{none_of} finished a training in this run ({_missing_words(gone, diverged)})" if gone
               else f"{none_of} trained in this run")
        return Claim(spec.id, text, spec.rule(others), NOT_JUDGED, note=why)
    conditions, inside = [], {}
    for agent in others + (alone,):
        cs = [c.of(agent).judge(judge) for c in spec.checks]
        inside[agent] = all_of(c.verdict for c in cs)
        conditions += cs
    verdict = all_of([inside[alone]] + [negate(inside[a]) for a in others])
    note = "; ".join(f"{_label(a)}: {_where(v)}" for a, v in inside.items())
    return Claim(spec.id, text, spec.rule(others), verdict, tuple(conditions), note)


def judge_claims(main: dict, limited: dict, logs: dict, diverged: dict | None = None) -> list:
    """The paper's claims (CLAIMS) on this run; ``main``/``limited`` are score matrices (see
    score_matrices); ``diverged``: {part: the agents without a matrix there because every training of theirs
    diverged}, which a claim not judged names as diverged, not as not trained."""
    judges = {"main": Judge(main, logs), "limited": Judge(limited, logs)}
    return [judge_claim(spec, judges[spec.part], (diverged or {}).get(spec.part, ())) for spec in CLAIMS]

