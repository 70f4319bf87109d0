"""The reports a run writes: RESULTS.md (every table of one task) and TASKS.md (the tasks side by side).

Built from a run's results (results_json.Results: results.json's content) and timings.json alone
(reproduce.build_results makes them), so a report can be written again from saved results. Also the few
formatting helpers figures.py shares (``swap_label``, ``ratio``, ``compared_agents``).

One name, one denominator: "return / best found" is an agent's task return over the best chiller schedule
and setpoints found for the task (``Limits.best_found_return``, optimum.best_schedule_return), and
beside it, where the task allows one, "best found / bound": how close that reference is to the upper bound
no controller can pass (optimum.return_upper_bound). The optimum lies between the two.
"""
from __future__ import annotations

import fractions

import numpy as np

import claims
import hvac_hrl
import registry
import results_json
import sim

EVAL_SEED_BASE = hvac_hrl.EVAL_SEED_BASE
VALIDATION_WORDS = "validation scenarios, not for reporting"   # what a --validation run's files say of it
EPISODE_STEPS = registry.EPISODE_STEPS                       # 144 five-minute steps (paper §5.2: 12 hours)
_label = registry.label                                      # how tables and figures name an agent
STEP_MIN = sim.PlantConfig().step_s / 60.0                   # 5 minutes a step (paper §3.2)
SENSITIVITY_SEEDS = 5        # scenario seeds per cell of the start-up sensitivity study (Fig. 10)
FEW_HOURS_MIN = (120.0, 360.0)   # "switches between chillers every few hours" (paper §5.3): 2-6 h, ours
COLLAPSED = 0.5              # a training seed whose return is below half the best found's has collapsed

TABLE = (("energy_kwh", "energy kWh", "{:.0f}"), ("mean_power_kw", "mean power kW", "{:.0f}"),
         ("violation_steps", "violations", "{:.1f}"), ("violation_degree_hours", "viol. °F·h", "{:.2f}"),
         ("chiller_starts", "starts", "{:.1f}"), ("handovers", "hand-overs", "{:.1f}"),
         ("short_cycles", "short cycles", "{:.1f}"), ("avg_chiller_off_time_h", "off time h", "{:.2f}"),
         ("zero_chiller_steps", "0-chiller steps", "{:.1f}"),
         ("wrong_count_steps", "n_e≠n_d steps", "{:.1f}"), ("task_return", "task return", "{:.0f}"))
INTERVALS = (("energy_kwh", "energy kWh", "{:.0f}"), ("chiller_starts", "starts", "{:.1f}"),
             ("handovers", "hand-overs", "{:.1f}"), ("violation_steps", "violations", "{:.1f}"),
             ("task_return", "task return", "{:.0f}"))
CROSS_TASK_METRICS = (("chiller_starts", "starts", "{:.1f}"), ("handovers", "hand-overs", "{:.1f}"),
                      ("short_cycles", "short cycles", "{:.1f}"), ("violation_steps", "violations", "{:.1f}"))
METRIC_WORDS = {"energy_kwh": "energy", "chiller_starts": "starts", "violation_steps": "violations"}


def _fmt(fmt: str, value) -> str:
    return fmt.format(value) if value is not None and np.isfinite(value) else "n/a"


def swap_label(minutes: float) -> str:
    return "never" if minutes >= EPISODE_STEPS * STEP_MIN else f"{minutes:g} min"


def over(value: float, reference: float) -> float:
    """``value / reference``, NaN for a reference of 0 (--n-desired 0: a task held with no chiller on has an
    optimal energy of 0 kWh, and its tables say "nan" there)."""
    return value / reference if reference != 0 else float("nan")


def ratio(stats: dict, reference: float) -> tuple:
    """(mean, ci_low, ci_high) of a metric's interval divided by a reference (a constant of the task)."""
    values = [over(stats[k], reference) for k in ("mean", "ci_low", "ci_high")]
    return values[0], min(values[1:]), max(values[1:])


def compared_agents(results: results_json.Results, ablations: bool = True) -> list:
    """The agents a task's tables and Fig. 11 compare: its learned agents, in display order (``ablations``
    False: not the group ablation), then any --controller of its run (the references HBP and the
    optimum have rows of their own)."""
    learned = [a for a in registry.display_order() if results.has(a) and registry.spec(a).learned
               and (ablations or registry.spec(a).group != "ablation")]
    controllers = [a for a in results.controllers if results.has(a)]
    # a sibling run's own
    learned += [a for a in results.agents_in("main") if a not in registry.REGISTRY and a not in controllers]
    return learned + controllers


def _cell(fmt: str, stats) -> str:
    mean, low, high = stats
    return f"{_fmt(fmt, mean)} [{_fmt(fmt, low)}, {_fmt(fmt, high)}]"


def _bracket(limits: results_json.Limits) -> str:
    """'best found / bound 0.973' where the task has an upper bound, else ''."""
    if limits.best_over_bound is None:
        return ""
    return f"best found / bound {limits.best_over_bound:.3f}"


# ---------------------------------------------------------------------------
# RESULTS.md
# ---------------------------------------------------------------------------
def _row(results: results_json.Results, agent: str) -> str:
    cells = [_fmt(fmt, results.mean(agent, k)) for k, _, fmt in TABLE]
    cells.append(f"{over(results.mean(agent, 'energy_kwh'), results.limits.optimal_energy_kwh):.3f}")
    cells.append(f"{over(results.mean(agent, 'task_return'), results.limits.best_found_return):.3f}")
    return f"| {_label(agent)} | " + " | ".join(cells) + " |"


def _header(results: results_json.Results, timings: dict) -> list:
    """Which command made the report, on what, how long it took, and whether it was a rerun."""
    profile, task = results.profile, results.task
    trained, total = len(timings["trained_this_run"]), len(timings["training_wall_time_s"])
    rerun = "" if trained == total else (
        f" **A rerun:** it trained {trained} of the {total} trainings and read the others from checkpoints/ "
        "(trained earlier by the same code), so its wall time is not what a fresh run takes; the Timings "
        "section gives each training's own time.")
    seeds = results.eval_seeds
    scenarios = (f"**validation** scenario seeds ({seeds[0]}..{seeds[-1]}: {VALIDATION_WORDS})"
                 if results.validation else f"held-out scenario seeds ({seeds[0]}..)")
    title = ["# Results on validation scenarios, not for reporting", "",
             f"**These are {VALIDATION_WORDS}**: settings are chosen on them (`reproduce.py --validation`); "
             "no reported table may use them. The evaluation run (without --validation) reports.", ""]
    return (title if results.validation else ["# Results", ""]) + [
            f"Made by `{results.command}` on {timings['machine']}, {timings['date']}; wall time "
            f"{timings['wall_time_s']['total']:.0f} s.{rerun} Plant `{task['plant_name']}`, "
            f"{task['chillers']} chillers, n_d = {task['n_desired']}, {_reward_words(results)}. Each learned "
            f"agent trained on {profile.steps:,} env steps with {profile.train_seeds} training "
            f"seed(s); evaluated on {profile.eval_seeds} {scenarios}. "
            "Means over episodes and training seeds. Energy / optimal: the energy as a multiple of the "
            "energy-optimal controller's (perfect knowledge, one hand-over). Return / best found: the task "
            "return as a fraction of the best found's "
            f"({results_json.REFERENCE_WORDS[results.limits.best_found_kind]}); "
            f"{_bracket(results.limits) or 'no upper bound for this plant'}.", ""]


def _diverged_markdown(diverged: list) -> list:
    """The trainings whose learner diverged (Results.diverged, reproduce.save_diverged): each agent's
    rows above are over its other seeds; none if every training finished."""
    if not diverged:
        return []
    lines = ["", "## Trainings that diverged", "",
             "A learner's loss, statistic or weight became infinite or NaN (agents.NonFiniteError), so its "
             "training stopped there; it is recorded, not retried (in one environment the same seed diverges "
             "again, bit for bit). Every table and claim at its full budget is over the seeds that finished; "
             "the snapshots it saved before it diverged are points of the budget curves.", "",
             "| agent | part | seed | budget, env steps | env steps done (whole rounds) | core-seconds "
             "| what became non-finite |", "|---|---|---|---|---|---|---|"]
    lines += [f"| {registry.label(r['agent'])} | {r['part']} | {r['seed']} | {r['steps']:,} | "
              f"{r['env_steps_done']:,} | {r['wall_time_s']:,.0f} | {r['error']} |" for r in diverged]
    return lines


def _references_markdown(limits: results_json.Limits) -> list:
    """The references every agent is measured against, from both sides."""
    bound = limits.return_upper_bound
    bracket = (f" No controller can pass {bound:.0f} (`optimum.return_upper_bound`, a relaxation), so the "
               f"optimum lies in [{limits.best_found_return:.0f}, {bound:.0f}]: best found / bound = "
               f"{limits.best_over_bound:.3f}.") if bound is not None else ""
    return ["", "## The references", "",
            f"Energy: the energy-optimal controller uses {limits.optimal_energy_kwh:.0f} kWh an episode; "
            "no controller with zero violations and n_e = n_d can use less than the relaxation's bound, "
            f"{limits.lower_bound_kwh:.0f} kWh (optimal / bound = {limits.optimal_over_bound:.3f}). "
            f"Its episodes have {limits.optimal_violation_steps:g} violation steps and "
            f"{limits.optimal_wrong_count_steps:g} steps with n_e != n_d on average (both 0 when its plan "
            "is feasible).", "",
            f"Return: the best found reaches {limits.best_found_return:.0f} with "
            f"{limits.best_found_starts:.1f} starts an episode "
            f"({results_json.REFERENCE_WORDS[limits.best_found_kind]}).{bracket} Never swapping the running "
            f"chiller earns {limits.never_swap_return:.0f}, so the value of swapping, the share of the best "
            f"found's return that swapping earns, is {limits.swap_value:.3f}. The best periodic schedule "
            f"(swap every {swap_label(limits.best_scripted_swap_min)}, the PI setpoint law) reaches "
            f"{limits.best_scripted_return:.0f}."]


def _intervals_markdown(results: results_json.Results) -> list:
    """The interval table, per-seed rows and the probabilities of improvement."""
    lines = ["", "## Intervals", "",
             "Mean [95% bootstrap interval over training seeds and evaluation episodes] and interquartile "
             "mean (IQM) of the seed x episode scores (Agarwal et al., 2021; `claims.Bootstrap` says how "
             "seeds and episodes are resampled):", "",
             "| agent | " + " | ".join(t[1] for t in INTERVALS) + " |", "|---" * (len(INTERVALS) + 1) + "|"]
    for agent in (a for a in registry.display_order() if results.has(a)):
        stats = [(results.stats(agent, k), fmt) for k, _, fmt in INTERVALS]
        cells = [f"{_interval(s, fmt)} · IQM {fmt.format(s['iqm'])}" for s, fmt in stats]
        lines.append(f"| {_label(agent)} | " + " | ".join(cells) + " |")
    lines += ["", "Per training seed (means over the evaluation episodes):", "",
              "| agent | seed | energy kWh | starts | hand-overs | violations | task return |",
              "|---|---|---|---|---|---|---|"]
    for agent in (a for a in registry.learned_agents() if results.has(a)):
        for seed, row in enumerate(results.per_seed(agent)):
            lines.append(f"| {_label(agent)} | {seed} | {row['energy_kwh']:.0f} | "
                         f"{row['chiller_starts']:.1f} | {row['handovers']:.1f} | "
                         f"{row['violation_steps']:.1f} | {row['task_return']:.0f} |")
    lines += ["", "## Probability of improvement", "",
              "P(X < Y): the chance that a training seed of X scores lower than one of Y on the same "
              "scenario (rliable's probability of improvement; lower is better for each metric here), and "
              "P(X > Y) in task return (higher is better):", "", "| comparison | P | 95% interval |",
              "|---|---|---|"]
    for row in results.improvements:
        lines.append(f"| P({_label(row['x'])} < {_label(row['y'])} in {METRIC_WORDS[row['metric']]}) | "
                     f"{row['p']:.2f} | [{row['ci_low']:.2f}, {row['ci_high']:.2f}] |")
    for row in results.return_improvements:
        lines.append(f"| P({_label(row['x'])} > {_label(row['y'])} in task return) | {row['p_x_higher']:.2f} "
                     f"| [{row['ci_low']:.2f}, {row['ci_high']:.2f}] |")
    return lines


def _p_higher(results: results_json.Results, x: str, y: str) -> str:
    row = results.return_improvement(x, y)
    return "" if row is None else f"{row['p_x_higher']:.2f} [{row['ci_low']:.2f}, {row['ci_high']:.2f}]"


def ablation_markdown(results: results_json.Results) -> list:
    """The HRL variants (group ablation) that the run trained: return / best found, behaviour, the per-seed
    spread, collapsed seeds, and P(variant > MARL), P(variant > HRL) in task return."""
    shown = [a for a in ("marl", "hrl") + registry.learned_agents("ablation") if results.has(a)]
    if not any(registry.spec(a).group == "ablation" for a in shown if a in registry.REGISTRY):
        return []
    best = results.limits.best_found_return
    lines = ["", "## Ablations of HRL (registry.py)", "",
             "Return / best found with its interval; per seed, the task return of each training seed (a seed "
             f"below {COLLAPSED:g} of the best found's, {COLLAPSED * best:.0f}, has collapsed); P(X > MARL) "
             "and P(X > HRL) in task return.", "",
             "| agent | what changes | return / best found | starts | short cycles | violations | per seed | "
             "collapsed | P(X > MARL) | P(X > HRL) |", "|---" * 10 + "|"]
    for agent in shown:
        seeds = [row["task_return"] for row in results.per_seed(agent)]
        cells = [_cell("{:.3f}", ratio(results.stats(agent, "task_return"), best))]
        cells += [_cell(fmt, results.interval(agent, k)) for k, _, fmt in CROSS_TASK_METRICS
                  if k != "handovers"]
        cells += [" ".join(f"{r:.0f}" for r in seeds), str(sum(r < COLLAPSED * best for r in seeds)),
                  _p_higher(results, agent, "marl") or "-", _p_higher(results, agent, "hrl") or "-"]
        what = registry.spec(agent).description if agent in registry.REGISTRY else ""
        lines.append(f"| {_label(agent)} | {what} | " + " | ".join(cells) + " |")
    return lines


# Profiles whose budget can support a verdict; on any other (quick), or with --steps below the default
# profile's, the verdicts are a smoke test. Fewer seeds only widen or thin the intervals (the claims table
# says how to read those), so --train-seeds and --eval-seeds leave the mark alone.
RESULT_PROFILES = ("default", "paper")
SMOKE_TEST_MARK = "(smoke-test budget: this verdict means nothing)"


def smoke_test_reason(profile_name: str, profile: registry.Profile | None = None) -> str:
    """Why a run's verdicts are a smoke test, or "" if they are not: its profile is outside RESULT_PROFILES,
    or ``profile`` (the budget it ran on) trains on fewer env steps than the default profile."""
    if profile_name not in RESULT_PROFILES:
        return f"the `{profile_name}` profile is a smoke test"
    floor = registry.PROFILES["default"].steps
    if profile is not None and profile.steps < floor:
        return (f"this run trains on {profile.steps:,} env steps per main training, fewer than the default "
                f"profile's {floor:,}")
    return ""


def smoke_test_mark(profile_name: str, profile: registry.Profile | None = None) -> str:
    """SMOKE_TEST_MARK, set next to every verdict of a run that smoke_test_reason gives a reason for,
    else ""."""
    return SMOKE_TEST_MARK if smoke_test_reason(profile_name, profile) else ""


def _claims_markdown(judged: list, profile_name: str = "default",
                     profile: registry.Profile | None = None) -> list:
    """The claims table: verdict, rule, and each condition's estimate with its interval.

    On a smoke-test budget (smoke_test_reason) every verdict carries SMOKE_TEST_MARK and the table a line
    that says why.
    """
    mark, reason = smoke_test_mark(profile_name, profile), smoke_test_reason(profile_name, profile)
    lines = ["", "## The paper's claims", ""]
    if mark:
        lines += [f"**{reason[0].upper() + reason[1:]}, a budget too small for any claim: every verdict "
                  "below only shows that the pipeline runs and means nothing about the paper.**", ""]
    lines += ["Each rule is judged on 95% intervals: **holds** if every interval clears its threshold, "
              "**does not hold** if one lies wholly on the wrong side, **inconclusive** if one straddles it "
              "(`claims.judge_claims`). \"At times\" claims (C6, C7) are judged on the range over training "
              "seeds: they hold if the event happens for every seed. With few training seeds a resample of "
              "the seeds takes few distinct values, so an interval is close to the range of the seed means: "
              "read a verdict that rests on the seed spread with that in mind.", "",
              "| claim | verdict | rule | measured: estimate [95% interval] |", "|---|---|---|---|"]
    for claim in judged:
        shown = claim["conditions"]
        spec = _spec(claim)
        if spec.others:      # C8: the conditions of the agent it is about; the note says where the others lie
            own = {check.of(spec.agents[0]).quantity() for check in spec.checks}
            shown = [c for c in shown if c["quantity"] in own]
        measured = "; ".join(f"{c['quantity']} {c['estimate']:.3g} [{c['interval'][0]:.3g}, "
                             f"{c['interval'][1]:.3g}]" for c in shown)
        measured = "; ".join(x for x in (measured, claim["note"]) if x)
        verdict = f"**{claim['verdict']}** {mark}".rstrip()
        lines.append(f"| {claim['id']}: {claim['claim']} | {verdict} | {claim['rule']} | {measured} |")
    return lines


def _reward_words(results: results_json.Results) -> str:
    """The task's reward in words: the paper's, or the fields --reward changed."""
    changes = dict(tuple(pair) for pair in results.task["reward_changes"])
    if not changes:
        return "the paper's reward (§5.3)"
    return "reward: the paper's (§5.3) but " + ", ".join(f"{k} = {v:g}" for k, v in changes.items())


def _limited_markdown(results: results_json.Results) -> list:
    lines = ["", "## Limited data (28 days of training, paper §5.5, Fig. 9)", "",
             "| agent | violations | off time h | mean power kW | energy / optimal |",
             "|---|---|---|---|---|"]
    for agent in (a for a in registry.display_order() if results.has(a, "limited")):
        violations, off, power, energy = (results.mean(agent, metric, "limited") for metric in
                                          ("violation_steps", "avg_chiller_off_time_h", "mean_power_kw",
                                           "energy_kwh"))
        lines.append(f"| {_label(agent)} | {violations:.1f} | {_fmt('{:.2f}', off)} | {power:.0f} | "
                     f"{over(energy, results.limits.optimal_energy_kwh):.3f} |")
    return lines


def _timings_markdown(timings: dict) -> list:
    lines = ["", "## Timings", "",
             "Stages (s): " + ", ".join(f"{k} {v:.0f}" for k, v in timings["wall_time_s"].items()), "",
             "Mean wall time of one training, by agent and part (s, one core each, when it was trained):", ""]
    per = {}
    for key, seconds in timings["training_wall_time_s"].items():
        agent, part = key.rsplit("_seed", 1)[0].rsplit("_", 1)     # Run.key: <agent>_<part>_seed<S>_<hash>
        per.setdefault((agent, part), []).append(seconds)
    order = lambda item: (registry.PARTS.index(item[0][1]), registry.learned_agents().index(item[0][0]))
    return lines + [f"- {_label(a)} ({p}): {np.mean(v):.0f}" for (a, p), v in sorted(per.items(), key=order)]


def results_markdown(results: results_json.Results, timings: dict) -> str:
    """RESULTS.md: every table of a run, from results.json and timings.json."""
    lines = _header(results, timings)
    lines += ["| agent | " + " | ".join(t[1] for t in TABLE) + " | energy / optimal | return / best found |",
              "|---" * (len(TABLE) + 3) + "|"]
    lines += [_row(results, agent) for agent in registry.display_order() if results.has(agent)]
    lines += _diverged_markdown(results.diverged) + _references_markdown(results.limits)
    lines += _intervals_markdown(results) + ablation_markdown(results)
    lines += _budget_markdown(results) + _grid_markdown(results) + _limited_markdown(results)
    lines += _claims_markdown(results.claims, results.profile_name, results.profile)
    lines += _budget_claims_markdown(results)
    lines += _studies_markdown(results.reward_studies, results.reward)
    return "\n".join(lines + _timings_markdown(timings)) + "\n"


def _budget_markdown(results: results_json.Results) -> list:
    """The budget curves' table (Results.budget, Figs. 14 and 15): each agent's return / best found at
    each snapshot's env steps, mean [95% interval over training seeds and episodes], and the core-seconds its
    training took to get there (mean over training seeds); one column (the full trainings) for a run
    without snapshots."""
    if not results.budget:
        return []
    steps = results.budget_steps()
    lines = ["", "## Return against the training budget (Figs. 14 and 15)", "",
             "Task return / best found of each training and its snapshots (the training of that many env "
             "steps, evaluated greedily on the same scenarios), mean [95% interval over training seeds and "
             "episodes], and after it the core-seconds that training took to get there (its log's wall time, "
             "one process on one core; mean over training seeds); the columns are the env steps really "
             "trained (whole rounds of episodes).", "",
             "| agent | " + " | ".join(f"{s:,}" for s in steps) + " |", "|---" * (len(steps) + 1) + "|"]
    for agent in (a for a in registry.display_order() if results.budget_points(a)):
        points = results.budget_points(agent)
        cells = [points.get(s) for s in steps]
        most = max(len(c["per_seed"]) for c in cells if c is not None)    # fewer: a seed diverged
        shown = ["" if c is None else f"{_interval(c['over_best_found'], '{:.2f}')} · "
                 f"{c['core_seconds']['mean']:,.0f} s"
                 + (f" ({len(c['per_seed'])} of {most} seeds)" if len(c["per_seed"]) < most else "")
                 for c in cells]
        lines.append(f"| {registry.label(agent)} | " + " | ".join(shown) + " |")
    return lines


def grid_choice(results: results_json.Results) -> dict:
    """{base agent: (its points, itself first then its grid points in registration order, each (agent, its
    full training's budget point)), the agent of the highest mean return / best found among them} for each
    base agent of the best-shot grid (registry.register_grid) with a point in this run (the base itself
    only where the run has it: train it beside, --agents main,grid,...): what a --validation
    run chooses (issue 34: settings are chosen on validation scenarios, then reported on evaluation ones)."""
    bases = {}
    for agent in registry.learned_agents():
        grid = registry.grid_point(agent)
        if grid and results.budget_points(agent):
            bases.setdefault(grid[0], [grid[0]]).append(agent)
    out = {}
    for base, named in bases.items():
        points = [(a, list(results.budget_points(a).values())[-1]) for a in named if results.budget_points(a)]
        out[base] = (points, max(points, key=lambda p: p[1]["over_best_found"]["mean"])[0])
    return out


def _grid_markdown(results: results_json.Results) -> list:
    """The best-shot grid's table (grid_choice): each base agent's settings, return / best found and
    core-seconds, the highest marked; none for a run without a grid point."""
    choice = grid_choice(results)
    if not choice:
        return []
    scenarios = VALIDATION_WORDS if results.validation else "evaluation scenarios (not for choosing)"
    def per_env_step(agent):             # the flat learner's or the LLA's, in this run's main part
        config = hvac_hrl.training_config(agent, results.profile, "main")[0]
        return str(fractions.Fraction(config.updates_per_step / config.num_envs).limit_denominator(1000))

    lines = ["", "## The best-shot grid", "",
             f"Each grid point's full training on the {scenarios}: return / best found, mean [95% interval "
             "over training seeds and episodes], and the core-seconds of one training (mean over seeds); "
             "**bold**: the highest mean of its base agent's settings.", "",
             "| base agent | updates | per env step | width | return / best found | core-seconds | seeds |",
             "|---|---|---|---|---|---|---|"]
    for base, (points, best) in choice.items():
        for agent, point in points:
            _, factor, width = registry.grid_point(agent) or (base, 1, 64)
            shown = _interval(point["over_best_found"], "{:.2f}")
            lines.append(f"| {_label(base)} | x{factor} | {per_env_step(agent)} | {width} | "
                         f"{f'**{shown}**' if agent == best else shown} | "
                         f"{point['core_seconds']['mean']:,.0f} | {len(point['per_seed'])} |")
    return lines


def _spec(claim: dict) -> claims.ClaimSpec:
    return next(s for s in claims.CLAIMS if s.id == claim["id"])


def _key_check(spec: claims.ClaimSpec) -> claims.Check:
    """The condition a claim's row of the budget table names: its first, about the agent it is about (C8:
    HRL's, not the others')."""
    return spec.checks[0].of(spec.agents[0]) if spec.others else spec.checks[0]


def _number(x: float) -> str:
    """A claim's estimate in a budget cell: three significant digits, whole numbers from 1,000 up."""
    return f"{x:,.0f}" if abs(x) >= 1000 else f"{x:.3g}"


def _budget_claim_cell(claim: dict) -> str:
    """A claim at one budget: its verdict, the estimate [95% interval] of the condition its row names, and
    the condition the verdict rests on (the first whose own verdict is the claim's) where that is another;
    C8's note instead (where the agents lie)."""
    spec = _spec(claim)
    own = {check.of(spec.agents[0]).quantity() for check in spec.checks} if spec.others else None
    shown = [c for c in claim["conditions"] if own is None or c["quantity"] in own]
    if not shown:
        return claim["verdict"]
    number = lambda c: f"{_number(c['estimate'])} [{_number(c['interval'][0])}, {_number(c['interval'][1])}]"
    key = next(c for c in shown if c["quantity"] == _key_check(spec).quantity())
    rests_on = key if spec.others else next((c for c in shown if c["verdict"] == claim["verdict"]), key)
    cell = f"**{claim['verdict']}** {number(key)}"
    if rests_on is not key:
        cell += f" (on {rests_on['quantity']}: {number(rests_on)})"
    return cell + (f" ({claim['note']})" if spec.others else "")


def _budget_claims_markdown(results: results_json.Results) -> list:
    """The claims at each budget (Results.budget_claims, issue 36 item 4): a row per claim and per P(X > Y)
    in task return judged at any budget, a column per env-step budget asked for, the full training's last
    (the tables above) unless none finished (every main training diverged: the text says so); none for a
    run without snapshots."""
    if not results.budget_claims:
        return []
    steps, full = results.judged_budgets(), results.profile.steps
    last = ("the last the full training's (the tables above)" if steps[-1] == full else
            f"the last ({steps[-1]:,}) a snapshot's, not the full training's {full:,}: no main training "
            "finished (each diverged: \"Trainings that diverged\" above)")
    head = " | ".join(f"{s:,}" for s in steps)
    reason = smoke_test_reason(results.profile_name, results.profile)
    lines = ["", "## The claims at each budget", ""]
    if reason:
        lines += [f"**{reason[0].upper() + reason[1:]}: these verdicts only show that the pipeline runs.**",
                  ""]
    lines += ["The claims above and the P(X > Y) in task return, judged again on the evaluations of each "
              "snapshot (`reproduce.budget_claims`): the columns are the env steps each training was asked "
              f"for, {last}. C8's limited part and C1's training "
              f"returns at {claims.EARLY_STEPS:,} steps are the full run's at every budget; a claim about an "
              "agent without a snapshot at a budget is not judged there. A cell: the verdict, the estimate "
              "[95% interval] of the quantity the row names, and the condition the verdict rests on where "
              "that is another.",
              "", f"| claim | quantity, rule | {head} |", "|---" * (len(steps) + 2) + "|"]
    for claim in results.claims_at(steps[-1]):
        at = [next(c for c in results.claims_at(s) if c["id"] == claim["id"]) for s in steps]
        lines.append(f"| {claim['id']} | {_key_check(_spec(claim)).rule()} | "
                     + " | ".join(_budget_claim_cell(c) for c in at) + " |")
    lines += ["", f"| P(X > Y) in task return | {head} |", "|---" * (len(steps) + 1) + "|"]
    # each pair judged at some budget (the last's first): one whose agent diverged is judged before it did
    pairs = dict.fromkeys((row["x"], row["y"]) for s in reversed(steps)
                          for row in results.return_improvements_at(s))
    for pair in pairs:
        cells = [next((r for r in results.return_improvements_at(s) if (r["x"], r["y"]) == pair), None)
                 for s in steps]
        lines.append(f"| P({_label(pair[0])} > {_label(pair[1])}) | " + " | ".join(
            "not judged" if c is None else f"{c['p_x_higher']:.2f} [{c['ci_low']:.2f}, {c['ci_high']:.2f}]"
            for c in cells) + " |")
    return lines


def _interval(stats: dict, form: str) -> str:
    """``mean [low, high]`` of a summary's interval, each number in ``form``."""
    return f"{form.format(stats['mean'])} [{form.format(stats['ci_low'])}, {form.format(stats['ci_high'])}]"


def _studies_markdown(studies: dict, reward: sim.RewardConfig) -> list:
    """The reward studies' sections of RESULTS.md; ``reward`` is the task's (its alpha_h, its other
    weights)."""
    rows = studies["swap"]
    lines = ["", "## What the task reward prefers", "",
             "One chiller on, the same feedback setpoint controller, the running chiller swapped every k "
             "minutes (no learning; `baselines.scripted_swap_study`; overlap: steps both run at a swap, 0 an "
             "instant hand-over):", "",
             "| overlap | swap every | task return | balance | power | temperature | energy kWh | starts | "
             "short cycles |", "|---|---|---|---|---|---|---|---|---|"]
    for row in rows:
        lines.append(f"| {row.get('overlap_steps', '')} | {swap_label(row['swap_every_min'])} | "
                     f"{row['task_return']:.0f} | {row['return_balance']:.0f} | {row['return_power']:.0f} | "
                     f"{row['return_temperature']:.0f} | {row['energy_kwh']:.0f} | "
                     f"{row['chiller_starts']:.1f} | {row['short_cycles']:.1f} |")
    best = max(rows, key=lambda row: row["task_return"])
    fast, never = rows[0], rows[-1]
    per_start = ((never["return_power"] - fast["return_power"])
                 / max(fast["chiller_starts"] - never["chiller_starts"], 1))
    lines += ["", f"R(t) is highest when the chillers swap every {swap_label(best['swap_every_min'])}: its "
              f"balance term (up to alpha_h = {reward.alpha_h:g} a step) outweighs the power term lost to "
              f"start-ups ({per_start:.2f} a start here)."]
    return lines + _sensitivity_markdown(studies["sensitivity"])


def _sensitivity_markdown(s: dict) -> list:
    lines = ["", "## The reward's optimum against start-up physics and the balance weight (Fig. 10)", "",
             "The swap interval that maximises R(t) (no learning; `baselines.startup_sensitivity`, "
             f"{SENSITIVITY_SEEDS} scenario seeds):"]
    best_swap, best_return = (np.asarray(s["best_swap_min"], dtype=float),
                              np.asarray(s["best_return"], dtype=float))
    for k, lockout in enumerate(s["lockouts"]):
        best_grid, return_grid = best_swap[:, :, k], best_return[:, :, k]
        timers = (f" (start-to-start {s['lockout_s']['min_start_to_start_s'] / 60:g} min, stop-to-start "
                  f"{s['lockout_s']['min_stop_to_start_s'] / 60:g} min: shorter than a step, so it never "
                  "binds)" if lockout else "")
        lines += ["", f"Lockouts {'on' if lockout else 'off'}{timers}: best swap interval (return), rows "
                  "start-up energy, columns soft-load duration:", "",
                  "| start-up kWh | " + " | ".join(f"soft-load {x / 60:g} min" for x in s["soft_loads_s"])
                  + " |",
                  "|---" * (len(s["soft_loads_s"]) + 1) + "|"]
        for energy, bests, returns in zip(s["startup_energies_kwh"], best_grid, return_grid):
            lines.append(f"| {energy:g} | "
                         + " | ".join(f"{swap_label(b)} ({r:.0f})" if np.isfinite(b) else "n/a"
                                      for b, r in zip(bests, returns)) + " |")
    lines += ["", "Balance weight alpha_h (other weights the task's), base plant:", "",
              "| alpha_h | best swap interval | return |", "|---|---|---|"]
    lines += [f"| {a:g} | {swap_label(b)} | {r:.0f} |" for a, b, r in
              zip(s["alpha_h_values"], s["alpha_best_swap_min"], s["alpha_best_return"])]
    few = [a for a, b in zip(s["alpha_h_values"], s["alpha_best_swap_min"])
           if FEW_HOURS_MIN[0] <= b <= FEW_HOURS_MIN[1]]
    return lines + ["", "alpha_h values whose optimum is 'every few hours' (2-6 h): "
                    + (", ".join(f"{a:g}" for a in few) or "none") + "."]


# ---------------------------------------------------------------------------
# TASKS.md
# ---------------------------------------------------------------------------
def tasks_markdown(tasks: list) -> str:
    """TASKS.md: per task (ordered by the value of swapping) its references, and per agent return / best
    found, starts, hand-overs, short cycles, violations and energy / optimal with their intervals; then every
    probability of improvement in task return the tasks' runs hold."""
    lines = ["# Across tasks", "",
             "One row per task and agent, from the runs in sibling folders (Fig. 11, ours), the tasks "
             "ordered by the value of swapping (the share of the best found's return that swapping the "
             "running chiller earns: 1 - never swapping's return / the best found's). Means [95% bootstrap "
             "intervals over training seeds and evaluation episodes]. Return / best found: the task return "
             "over the best found's (`optimum.best_schedule_return`); beside the task, how close that "
             "reference is to the upper bound no controller can pass (best found / bound). Energy / optimal: "
             "the energy over the energy-optimal controller's.", "",
             "| task | value of swapping | agent | return / best found | "
             + " | ".join(t[1] for t in CROSS_TASK_METRICS) + " | energy / optimal |",
             "|---" * (len(CROSS_TASK_METRICS) + 5) + "|"]
    pairs = []
    for t in tasks:
        r = t["results"]
        limits = r.limits
        head = f"| {t['name']} | {limits.swap_value:.3f} |"
        reference = results_json.REFERENCE_LABELS[limits.best_found_kind]
        lines.append(f"{head} {reference}: {limits.best_found_return:.0f} "
                     f"({_bracket(limits) or 'no bound'}) | 1 | {limits.best_found_starts:.1f} | | | | |")
        for agent in compared_agents(r):
            cells = [_cell("{:.3f}", ratio(r.stats(agent, "task_return"), limits.best_found_return))]
            cells += [_cell(fmt, r.interval(agent, k)) for k, _, fmt in CROSS_TASK_METRICS]
            cells.append(_cell("{:.3f}", ratio(r.stats(agent, "energy_kwh"), limits.optimal_energy_kwh)))
            lines.append(f"{head} {_label(agent)} | " + " | ".join(cells) + " |")
        for row in r.return_improvements:
            pairs.append(f"| {t['name']} | P({_label(row['x'])} > {_label(row['y'])}) | "
                         f"{row['p_x_higher']:.2f} [{row['ci_low']:.2f}, {row['ci_high']:.2f}] |")
    lines += ["", "Probability of improvement in task return (rliable's, "
                  "`claims.probability_of_improvement`):", "",
              "| task | pair | P [95% interval] |", "|---|---|---|"] + pairs
    lines += ["", "Runs: " + "; ".join(f"{t['name']}: `{t['results'].command}`" for t in tasks)]
    return "\n".join(lines) + "\n"
