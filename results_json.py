"""results.json, the one home of its shape: what every field holds, the record a run's results are built into
and read back as (:class:`Results`, the references in :class:`Limits`), and the structure check a file read
back must pass (:func:`check`).

reproduce.build_results computes the numbers and builds a :class:`Results`; reproduce.write_results writes
its :meth:`Results.to_json` (with a key and a checksum) and reproduce.read_results reads a file back into one
(:meth:`Results.from_json`, after :func:`check` and the pipeline's own checks). figures.py, reports.py and
reproduce.py read a run's numbers only through it: a reader asks :class:`Results` for a record (an agent's
row of the summary, a budget point, the references, a claim) and reads that record's fields; it never walks
the file's nesting itself. The file's bytes are the fields below in their order (the same command gives the
same bytes; strict JSON, an undefined number such as a never-stopped chiller's off time is ``null``).

The records inside (each made once, by the function named):

* a **summary row** (claims.summarise), ``summary[part][agent]``: ``{metric: stats, "per_seed": [{metric:
  mean over the evaluation episodes}, one a training seed]}``, the metrics those of baselines.episode_metrics
  (energy_kwh kWh an episode, task_return, chiller_starts an episode, ...); ``stats`` is ``{"mean", "iqm",
  "ci_low", "ci_high"}``: the mean, interquartile mean and 95% stratified bootstrap interval over training
  seeds and evaluation episodes, in the metric's unit. HBP and the optimal controller have one "seed".
* a **budget point** (reproduce.budget_curves), ``budget[agent][env steps trained, as text]``:
  ``{"env_steps": steps asked for, "task_return": stats, "over_best_found": {"mean", "ci_low",
  "ci_high"} of the task return / Limits.best_found_return, "per_seed": [each seed's mean task return],
  "core_seconds": {"per_seed": [each seed's training, s on one core], "mean"}}``, ascending in steps.
* the **claims at a budget** (reproduce.budget_claims), ``budget_claims[env steps asked for, as text]``:
  ``{"claims": [claim], "return_improvements": [P(X > Y) row]}``.
* a **claim** (claims.Claim.as_dict): ``{"id", "claim", "rule", "verdict", "interval", "conditions",
  "note"}``; a P(X < Y) row (claims.improvement_table): ``{"x", "y", "metric", "p", "ci_low", "ci_high"}``;
  a P(X > Y) row (claims.return_improvements): ``{"x", "y", "metric", "p_x_higher", "ci_low", "ci_high"}``.
* a **diverged training's record** (reproduce.save_diverged, reproduce.DIVERGED_FIELDS).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

import checks
import claims
import registry
import sim

PARTS = registry.PARTS              # summary's parts: "main", and "limited" (the 28-day agents of paper §5.5)
# Limits.best_found_kind: how the return reference was found, in words and as a short label (Fig. 11,
# TASKS.md)
REFERENCE_WORDS = {"search": "the best of a search over chiller schedules and setpoints on the simulator "
                             "(`optimum.best_schedule_return`)",
                   "periodic": "the best periodic schedule (the search needs two chillers and n_d = 1)"}
REFERENCE_LABELS = {"search": "best found", "periodic": "best periodic"}


@dataclass(frozen=True)
class Limits:
    """results.json's "limits": the references every agent is measured against, from both sides
    (reproduce.physical_limits; reports.py says how each is read). Energies in kWh an episode, returns in
    task-return units an episode (sums of R(t), paper §3.2), means over the evaluation episodes."""

    optimal_energy_kwh: float         # the energy-optimal controller's (baselines.EnergyOptimalController)
    lower_bound_kwh: float            # the relaxation's lower bound on it, mean over the episodes
    bound_per_seed_kwh: list          # ... each evaluation episode's (baselines.energy_lower_bound_kwh)
    optimal_violation_steps: float    # the optimal controller's violation steps (0 when its plan is feasible)
    optimal_wrong_count_steps: float  # ... and its steps with n_e != n_d
    optimal_over_bound: float         # optimal_energy_kwh / lower_bound_kwh; NaN for a bound of 0 kWh
    best_scripted_return: float       # the best periodic swap schedule's return (reward_studies["swap"])
    best_scripted_swap_min: float     # ... its swap interval, minutes (a whole episode's or more: never)
    best_found_return: float          # the return reference: "return / best found" divides by it
    best_found_starts: float          # ... its chiller starts an episode
    best_found_kind: str              # how it was found: a key of REFERENCE_WORDS ("search" or "periodic")
    never_swap_return: float          # the best return of never swapping the running chiller
    return_upper_bound: float | None  # a return no controller can pass (optimum.return_upper_bound); None:
                                      # the task has none (two chillers only)
    best_over_bound: float | None     # best_found_return / return_upper_bound; None as return_upper_bound
    swap_value: float                 # 1 - never_swap_return / best_found_return: the share swapping earns


@dataclass(frozen=True)
class Results:
    """Everything results.json holds, a field a top-level key in the file's order: results only, so the same
    command gives the same bytes. Built by reproduce.build_results (each field's source named below); read
    back by :meth:`from_json`, when the dicts and lists hold what JSON gives back (lists for tuples, dicts for
    the configs, NaN for null but under reproduce.NULL_MEANS_NONE)."""

    command: str                  # the command that made the run: "python reproduce.py" and its arguments
    profile_name: str             # the name of its profile in registry.PROFILES (--profile, --quick)
    profile: registry.Profile     # the budget it ran on (the profile with --steps, --train-seeds, ...)
    task: dict                    # dataclasses.asdict(reproduce.Task): plant_name, chillers, n_desired and
                                  # reward_changes ([[RewardConfig field, value], ...]; [] the paper's)
    agents: list                  # the learned agents it trained (--agents), by name
    eval_seeds: list              # the scenario seeds of its evaluation episodes (reproduce._eval_seeds)
    validation: bool              # True: those are validation scenarios (reproduce.VALIDATION_SEED_BASE..),
                                  # not for reporting
    code: dict                    # the hashes of the code that trained, evaluated and ran the studies
                                  # (reproduce.LOADED_CODE: "training", "evaluation", "studies")
    sim: dict                     # the task's configs (reproduce.Task.configs: "plant", "scenario", "reward")
    configs: dict                 # {training key: its hvac_hrl.AgentConfig}, each training that finished
    reward: sim.RewardConfig      # the task's reward (reproduce.Task.reward)
    reward_changes: dict          # {RewardConfig field: value} --reward changed ({}: the paper's reward)
    best_scripted_swap_min: float  # = limits.best_scripted_swap_min, minutes
    summary: dict                 # {part: {agent: summary row}} (module docstring), PARTS in order
    limits: Limits                # the references (reproduce.physical_limits)
    budget: dict                  # {agent: {env steps trained, as text: budget point}}: Figs. 14-15; one
                                  # point an agent for a run whose profile saves no snapshots (code
                                  # before 1008532: {}; reproduce.budget_curves)
    budget_claims: dict           # {env steps asked for, as text: the claims at that budget}, ascending;
                                  # {} without snapshots (reproduce.budget_claims)
    diverged: list                # a record of each training whose learner diverged (reproduce.save_diverged)
    improvements: list            # P(X < Y) rows (claims.improvement_table)
    return_improvements: list     # P(X > Y) in task return rows (claims.return_improvements)
    reward_studies: dict          # reproduce.reward_studies: "swap" rows, "best_schedule", "upper_bound"
                                  # (None: not for this task), "sensitivity" (Fig. 10)
    claims: list                  # the paper's claims, each judged (claims.judge_claims)
    controllers: dict             # {name: "MODULE:FACTORY"} of each --controller
    controller_sources: dict      # {name: the hash of its source ("": none)}: names its saved evaluation

    def to_json(self) -> dict:
        """The content results.json holds (before files.strict_json): the fields in their order, the
        dataclasses of ``profile``, ``reward`` and ``limits`` as dicts."""
        content = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        return dict(content, profile=dataclasses.asdict(self.profile), reward=dataclasses.asdict(self.reward),
                    limits=dataclasses.asdict(self.limits))

    @classmethod
    def from_json(cls, content: dict) -> Results:
        """The Results a results.json's content (files.read_keyed_json's) holds; any other key (such as the
        file's key and checksum) is left out. KeyError, TypeError or ValueError if a field is missing or a
        record is not what it should be (check says more)."""
        fields = {f.name: content[f.name] for f in dataclasses.fields(cls)}
        return cls(**dict(fields, profile=registry.Profile(**fields["profile"]),
                          reward=sim.RewardConfig(**fields["reward"]), limits=Limits(**fields["limits"])))

    # ----- the summary: an agent's row in a part -----
    def agents_in(self, part: str = "main") -> list:
        """The agents with a row in ``part``'s summary, in the file's order."""
        return list(self.summary[part])

    def has(self, agent: str, part: str = "main") -> bool:
        return agent in self.summary[part]

    def row(self, agent: str, part: str = "main") -> dict:
        """``agent``'s summary row in ``part`` (module docstring: {metric: stats, "per_seed": [...]})."""
        return self.summary[part][agent]

    def stats(self, agent: str, metric: str, part: str = "main") -> dict:
        """{"mean", "iqm", "ci_low", "ci_high"} of ``agent``'s ``metric`` in ``part``."""
        return self.summary[part][agent][metric]

    def mean(self, agent: str, metric: str, part: str = "main") -> float:
        return self.stats(agent, metric, part)["mean"]

    def interval(self, agent: str, metric: str, part: str = "main") -> tuple:
        """(mean, ci_low, ci_high) of ``agent``'s ``metric`` in ``part``."""
        stats = self.stats(agent, metric, part)
        return stats["mean"], stats["ci_low"], stats["ci_high"]

    def per_seed(self, agent: str, part: str = "main") -> list:
        """[{metric: mean over the evaluation episodes}, one a training seed] of ``agent`` in ``part``."""
        return self.summary[part][agent]["per_seed"]

    # ----- the probabilities of improvement -----
    def return_improvement(self, x: str, y: str) -> dict | None:
        """The P(X > Y) in task return row of (x, y), None if the run has none."""
        return next((row for row in self.return_improvements if (row["x"], row["y"]) == (x, y)), None)

    # ----- the budget curves and the claims at each budget -----
    def budget_points(self, agent: str) -> dict:
        """{env steps trained: budget point} of ``agent``'s curve, ascending; {} if it has none."""
        return {int(steps): point for steps, point in self.budget.get(agent, {}).items()}

    def budget_steps(self) -> list:
        """Every env-step count a budget curve has a point at, ascending."""
        return sorted({int(steps) for points in self.budget.values() for steps in points})

    def judged_budgets(self) -> list:
        """The env-step budgets the claims were judged at (budget_claims), ascending; the last the full
        training's (profile.steps), unless no main training finished (each diverged): then its snapshots'."""
        return sorted(int(steps) for steps in self.budget_claims)

    def claims_at(self, steps: int) -> list:
        """The claims judged at ``steps`` env steps (budget_claims)."""
        return self.budget_claims[str(steps)]["claims"]

    def return_improvements_at(self, steps: int) -> list:
        """The P(X > Y) in task return rows at ``steps`` env steps (budget_claims)."""
        return self.budget_claims[str(steps)]["return_improvements"]


# ---------------------------------------------------------------------------
# The structure a file read back must have
# ---------------------------------------------------------------------------
def check(content: dict):
    """ValueError (or KeyError, TypeError) unless ``content`` (a results.json's, as read back) makes a
    :class:`Results` whose fields hold what the readers read: the profile, agents, evaluation seeds and
    controllers of the run, its references, a summary of numbers per part, agent and metric, its claims and
    probabilities of improvement, its budget curves (each point's core-seconds too) and the claims at each
    budget. What the pipeline owns (its Task, the seeds of a validation run, a diverged training's record) is
    checked by reproduce.check_results, which calls this first."""
    for name in ("task", "profile", "reward", "limits"):
        checks.check(isinstance(content[name], dict), f"{name} must be an object, got {content[name]!r:.40}")
    Results.from_json(content)         # every field there; the profile, the reward and the limits whole
    checks.check(isinstance(content["agents"], list) and all(isinstance(a, str) for a in content["agents"]),
                 "agents must be a list of names")
    seeds = content["eval_seeds"]
    checks.check(isinstance(seeds, list) and len(seeds) >= 1
                 and all(isinstance(x, int) and not isinstance(x, bool) for x in seeds),
                 "eval_seeds must be a list of integers")
    controllers, sources = content["controllers"], content["controller_sources"]
    checks.check(isinstance(controllers, dict)
                 and all(isinstance(k, str) and isinstance(v, str) for k, v in controllers.items()),
                 "controllers must map names to MODULE:FACTORY")
    checks.check(isinstance(sources, dict) and set(sources) == set(controllers)
                 and all(isinstance(v, str) for v in sources.values()),
                 "controller_sources must name each controller's source hash")
    checks.check(isinstance(content["code"], dict), "code must be an object")
    _check_numbers("limits", content["limits"], ("best_found_return", "best_found_starts", "swap_value",
                                                 "optimal_energy_kwh", "never_swap_return"))
    checks.check(content["limits"]["best_found_kind"] in REFERENCE_LABELS,
                 "limits.best_found_kind is not one of the references")
    _check_summary(content["summary"])
    for name in ("claims", "return_improvements", "improvements"):
        checks.check(isinstance(content[name], list) and all(isinstance(x, dict) for x in content[name]),
                     f"{name} must be a list of objects")
    _check_return_improvements("return_improvements", content["return_improvements"])
    checks.check(isinstance(content["command"], str), "command must be text")
    checks.check(isinstance(content["validation"], bool), "validation must be true or false")
    _check_budget(content["budget"])
    _check_budget_claims(content["budget_claims"])
    diverged = content["diverged"]
    checks.check(isinstance(diverged, list) and all(isinstance(r, dict) for r in diverged),
                 "diverged must be a list of records")


def _check_numbers(where: str, values: dict, names):
    """ValueError unless ``values`` is a dict whose fields ``names`` are numbers (NaN allowed: null)."""
    checks.check(isinstance(values, dict), f"{where} must be an object, got {type(values).__name__}")
    for name in names:
        value = values[name]
        checks.check(isinstance(value, (int, float)) and not isinstance(value, bool),
                     f"{where}.{name} must be a number, got {value!r}")


def _check_summary(summary: dict):
    """ValueError unless ``summary`` holds, for each part, a row per agent: stats per metric and per_seed."""
    checks.check(isinstance(summary, dict), "summary must be an object")
    for part in PARTS:
        checks.check(isinstance(summary[part], dict), f"summary.{part} must be an object")
        for agent, metrics in summary[part].items():
            checks.check(isinstance(metrics, dict), f"summary.{part}.{agent} must be an object")
            for metric, stats in metrics.items():
                if metric == "per_seed":       # a row of metric means per training seed
                    checks.check(isinstance(stats, list), f"summary.{part}.{agent}.per_seed must be a list")
                    for row in stats:
                        _check_numbers(f"summary.{part}.{agent}.per_seed", row, row.keys()
                                       if isinstance(row, dict) else ())
                else:
                    _check_numbers(f"summary.{part}.{agent}.{metric}", stats, ("mean", "ci_low", "ci_high"))


def _check_return_improvements(where: str, rows):
    """ValueError unless ``rows`` are P(X > Y) rows: two agents' names, the probability and its interval."""
    checks.check(isinstance(rows, list) and all(isinstance(x, dict) for x in rows),
                 f"{where} must be a list of objects")
    for row in rows:
        checks.check(isinstance(row["x"], str) and isinstance(row["y"], str), f"{where}: x, y")
        _check_numbers(where, row, ("p_x_higher", "ci_low", "ci_high"))


def _check_budget(budget: dict):
    """ValueError unless ``budget`` maps each agent to its points by env steps, each with its task return,
    its ratio to the best found and its core-seconds."""
    checks.check(isinstance(budget, dict), "budget must be an object")
    for agent, points in budget.items():
        checks.check(isinstance(points, dict) and all(k.isdigit() for k in points),
                     f"budget.{agent} must map env steps to points")
        for steps, point in points.items():
            for name in ("task_return", "over_best_found"):
                _check_numbers(f"budget.{agent}.{steps}.{name}", point[name], ("mean", "ci_low", "ci_high"))
            _check_core_seconds(f"budget.{agent}.{steps}", point)


def _check_core_seconds(where: str, point: dict):
    """ValueError unless a budget point's core_seconds holds one training's core-seconds (>= 0) per training
    seed of its per_seed, and their mean."""
    seconds = point["core_seconds"]
    _check_numbers(f"{where}.core_seconds", seconds, ("mean",))
    per_seed = seconds["per_seed"]
    checks.check(isinstance(per_seed, list) and isinstance(point["per_seed"], list)
                 and len(per_seed) == len(point["per_seed"]) >= 1
                 and all(checks.is_real(x) and x >= 0 for x in per_seed)
                 and math.isclose(seconds["mean"], float(np.mean(per_seed)), rel_tol=1e-9),
                 f"{where}.core_seconds must hold each training seed's core-seconds (>= 0) and their mean")


def _check_budget_claims(budget_claims: dict):
    """ValueError unless ``budget_claims`` maps env steps to the claims (an id and a verdict each) and the
    probabilities P(X > Y) judged at that budget."""
    checks.check(isinstance(budget_claims, dict) and all(k.isdigit() for k in budget_claims),
                 "budget_claims must map env steps to the claims judged there")
    verdicts = (claims.HOLDS, claims.FAILS, claims.UNSURE, claims.NOT_JUDGED)
    for steps, judged in budget_claims.items():
        checks.check(isinstance(judged["claims"], list) and all(
            isinstance(c, dict) and isinstance(c["id"], str) and c["verdict"] in verdicts
            for c in judged["claims"]), f"budget_claims.{steps}.claims must be claims with a verdict")
        _check_return_improvements(f"budget_claims.{steps}.return_improvements",
                                   judged["return_improvements"])
