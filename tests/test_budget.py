"""The budget curves in the pipeline (issues 36 and 34): a profile's snapshot steps, saved by its main
trainings as they train, each evaluated as the training of its steps, with the core-seconds its log says it
took, into results.json's "budget", Fig. 15 (against env steps) and Fig. 14 (against core-seconds); the
claims and P(X > Y) judged at each budget ("budget_claims"); and Fig. 3's y range, set by the later part of
training (issue 36, item 6)."""
import copy
import dataclasses
import json
import shlex

import matplotlib.pyplot as plt
import numpy as np
import pytest

import claims
import figures
import files
import hvac_hrl
import registry
import reports
import reproduce

# DMPO alone, one training seed, two evaluation episodes: the smallest run of the quick profile
SMALL = ["--quick", "--agents", "dmpo", "--train-seeds", "1", "--eval-seeds", "2", "--jobs", "1"]
SNAPSHOT = registry.PROFILES["quick"].snapshots[0]          # 1,152 env steps: the first of its two rounds


def _runs(argv: list) -> list:
    args = reproduce.parse_args(argv)
    return reproduce.plan_runs(reproduce.profile_of(args), args.task, args.agents)


def _main_run(argv: list):
    return next(r for r in _runs(argv) if r.part == "main")


# ---------------------------------------------------------------------------
# The profiles and the plan
# ---------------------------------------------------------------------------
def test_the_profiles_name_their_snapshot_steps():
    assert registry.PROFILES["paper"].snapshots == (100_000, 200_000, 400_000, 700_000)
    assert registry.PROFILES["default"].snapshots == ()                        # the default run is unchanged
    quick = registry.PROFILES["quick"]
    assert quick.snapshots and all(s < quick.steps for s in quick.snapshots)
    as_read = json.loads(json.dumps(dataclasses.asdict(registry.PROFILES["paper"])))   # a list, read back
    assert registry.Profile(**as_read) == registry.PROFILES["paper"]


@pytest.mark.parametrize("snapshots", [(0,), (200, 100), (100, 100), (1.5,), "100", (True,),
                                       (registry.MAX_STEPS + 1,)])
def test_bad_snapshot_steps_raise_a_value_error_naming_the_field(snapshots):
    with pytest.raises(ValueError, match="Profile.snapshots must be increasing distinct env steps"):
        dataclasses.replace(registry.PROFILES["default"], snapshots=snapshots)


def test_a_paper_training_names_its_snapshots_as_the_trainings_of_their_steps():
    paper, default = _runs(["--profile", "paper"]), _runs([])
    for run in paper:
        if run.part == "limited":
            assert run.snapshots == ()                      # §5.5's 28 days: no budget curve
            continue
        assert [s for s, _ in run.snapshots] == [100_000, 200_000, 400_000, 700_000]
        same = next(r for r in default if (r.agent, r.part, r.seed) == (run.agent, run.part, run.seed))
        assert dict(run.snapshots)[200_000] == same.key     # the default run's checkpoint, reused
    assert all(run.snapshots == () for run in default)
    # a budget cut below a snapshot keeps the snapshots it still passes
    assert [s for s, _ in _main_run(["--profile", "paper", "--steps", "300000"]).snapshots] == [100_000,
                                                                                              200_000]
    snapshot = reproduce.snapshot_runs([_main_run(SMALL)])
    assert [(r.steps, r.snapshots) for r in snapshot] == [(SNAPSHOT, ())]
    assert snapshot[0].key == _main_run(SMALL + ["--steps", str(SNAPSHOT)]).key


# ---------------------------------------------------------------------------
# Training: saved on the way, reused when saved, trained alone when only it is missing
# ---------------------------------------------------------------------------
def test_a_job_line_saves_the_snapshots_and_a_missing_one_is_trained_alone_bit_for_bit(tmp_path, capsys):
    reproduce.main(SMALL + ["--out", str(tmp_path), "--print-jobs"])
    line = next(x for x in capsys.readouterr().out.splitlines() if "_main_" in x)
    run = _main_run(SMALL)
    assert shlex.split(line)[-1] == run.key
    reproduce.main(shlex.split(line)[3:])                   # the job line, run here
    folder = str(tmp_path / "checkpoints")
    [(steps, key)] = run.snapshots
    assert "snapshot at 1,152 env steps: saved" in capsys.readouterr().out
    assert registry.is_trained(folder, run.key) and registry.is_trained(folder, key)
    saved = hvac_hrl.checkpoint_arrays(hvac_hrl.load_controller(registry.training_files(folder, key)[0], key))
    saved = {k: np.array(v) for k, v in saved.items()}
    for path in registry.training_files(folder, key):
        (tmp_path / "checkpoints" / path.split("/")[-1]).unlink()
    reproduce.main(shlex.split(line)[3:])                   # trained already: only its snapshot, alone
    out = capsys.readouterr().out
    assert f"trained {key}" in out and f"trained {run.key}" not in out
    again = hvac_hrl.checkpoint_arrays(hvac_hrl.load_controller(registry.training_files(folder, key)[0], key))
    assert sorted(again) == sorted(saved)
    for name in saved:
        np.testing.assert_array_equal(np.array(again[name]), saved[name], err_msg=name)
    reproduce.main(shlex.split(line)[3:])
    assert "is already trained" in capsys.readouterr().out


@pytest.fixture(scope="module")
def budget_run(tmp_path_factory):
    """A run of the snapshot's steps (--steps 1152), then the quick profile's run in the same --out: the
    second finds the snapshot's training saved by the first."""
    out = tmp_path_factory.mktemp("budget") / "results"
    every = dict(figures.FIGURES)
    only = lambda names: {name: every[name] for name in names}
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(figures, "FIGURES", only(("fig3",)))
        reproduce.main(SMALL + ["--steps", str(SNAPSHOT), "--out", str(out)])
        short = reproduce.read_results(str(out / "results.json"))
        key = _main_run(SMALL + ["--steps", str(SNAPSHOT)]).key
        saved = (out / "checkpoints" / f"{key}.npz").stat().st_mtime_ns
        patch.setattr(figures, "FIGURES", only(("fig3", "fig14", "fig15")))
        reproduce.main(SMALL + ["--out", str(out)])
    return {"out": out, "short": short, "key": key, "saved": saved,
            "results": reproduce.read_results(str(out / "results.json"))}


def test_a_saved_snapshot_is_not_trained_again_and_the_curve_has_each_point(budget_run):
    out, results = budget_run["out"], budget_run["results"]
    assert (out / "checkpoints" / f"{budget_run['key']}.npz").stat().st_mtime_ns == budget_run["saved"]
    timings = json.loads((out / "timings.json").read_text())
    assert budget_run["key"] not in timings["trained_this_run"]
    short = budget_run["short"]                            # a run of one budget: one point an agent
    assert list(short.budget) == ["dmpo"] and list(short.budget["dmpo"]) == [str(SNAPSHOT)]
    assert short.budget["dmpo"][str(SNAPSHOT)]["task_return"] == short.stats("dmpo", "task_return")
    curve = results.budget["dmpo"]
    full = registry.trained_steps(registry.PROFILES["quick"].steps, registry.PROFILES["quick"].num_envs)
    assert list(curve) == [str(SNAPSHOT), str(full)]
    # the snapshot's point is the evaluation of the S-step training; the last is the run's own summary
    assert curve[str(SNAPSHOT)]["task_return"] == budget_run["short"].stats("dmpo", "task_return")
    assert curve[str(full)]["task_return"] == results.stats("dmpo", "task_return")
    assert results.budget_points("dmpo") == {int(steps): point for steps, point in curve.items()}
    best = results.limits.best_found_return
    for point in curve.values():
        assert point["over_best_found"]["mean"] == pytest.approx(point["task_return"]["mean"] / best)
        assert len(point["per_seed"]) == 1


def test_each_point_carries_the_core_seconds_its_trainings_log_says(budget_run):
    folder, curve = str(budget_run["out"] / "checkpoints"), budget_run["results"].budget["dmpo"]
    full = registry.trained_steps(registry.PROFILES["quick"].steps, registry.PROFILES["quick"].num_envs)
    for steps, key in ((SNAPSHOT, budget_run["key"]), (full, _main_run(SMALL).key)):
        wall = hvac_hrl.load_training(folder, key)[1]["wall_time_s"]
        assert curve[str(steps)]["core_seconds"] == {"per_seed": [wall], "mean": wall}
    assert curve[str(SNAPSHOT)]["core_seconds"] != curve[str(full)]["core_seconds"]   # two trainings' own


# ---------------------------------------------------------------------------
# The claims at each budget
# ---------------------------------------------------------------------------
def test_the_claims_at_the_full_budget_are_the_main_claims_and_results_md_tables_them(budget_run):
    results = budget_run["results"]
    full = registry.PROFILES["quick"].steps
    assert list(results.budget_claims) == [str(SNAPSHOT), str(full)]
    assert results.judged_budgets() == [SNAPSHOT, full]
    text = lambda value: json.dumps(value, sort_keys=True)      # NaN == NaN as text
    assert text(results.claims_at(full)) == text(results.claims)
    assert text(results.return_improvements_at(full)) == text(results.return_improvements)
    assert [c["id"] for c in results.claims_at(SNAPSHOT)] == [c.id for c in claims.CLAIMS]
    assert budget_run["short"].budget_claims == {}             # a run of one budget: none
    report = (budget_run["out"] / "RESULTS.md").read_text(encoding="utf-8")
    section = report.split("## The claims at each budget")[1].split("\n## ")[0]
    assert f"| claim | quantity, rule | {SNAPSHOT:,} | 2,304 |" in section
    c7 = next(c for c in results.claims if c["id"] == "C7")         # HBP's: judged at every budget
    assert section.count(f"**{c7['verdict']}** {c7['conditions'][0]['estimate']:.3g}") == 2


def _evaluations(runs: list, rng: np.random.Generator, episodes: int = 4) -> dict:
    """Made-up evaluations of ``runs``, their snapshots and the fixed agents: each metric a claim reads."""
    metrics = sorted({c.metric for spec in claims.CLAIMS for c in spec.checks if c.metric} | {"task_return"})
    names = [r.key for r in runs + reproduce.snapshot_runs(runs)] + list(registry.fixed_agents())
    return {name: {"episodes": {m: rng.uniform(0.0, 10.0, episodes) for m in metrics}} for name in names}


def test_a_budget_judges_the_snapshots_there_and_leaves_an_agent_without_one_not_judged():
    runs = _runs(["--quick", "--agents", "dmpo,hrl", "--train-seeds", "2"])
    runs = [dataclasses.replace(r, snapshots=()) if r.agent == "dmpo" else r for r in runs]   # HRL's only
    evals = _evaluations(runs, np.random.default_rng(3))
    logs = {a: [{"env_steps": [1152, 2304], "episode_return": [float(s), 2.0 * s]} for s in range(1, 3)]
            for a in ("dmpo", "hrl")}
    limited = reproduce.score_matrices(evals, runs, "limited")
    judged = reproduce.budget_claims(evals, runs, limited, logs)
    full = reproduce.score_matrices(evals, runs, "main")
    assert [c["verdict"] for c in judged["2304"]["claims"]] == [
        c.verdict for c in claims.judge_claims(full, limited, logs)]
    # at 1,152 steps: HRL's snapshots in place of its trainings, DMPO without one
    at_snapshot = reproduce.score_matrices(evals, reproduce.snapshot_runs(runs), "main")
    assert "dmpo" not in at_snapshot and "hrl" in at_snapshot
    want = [c.as_dict() for c in claims.judge_claims(at_snapshot, limited, logs)]
    assert json.dumps(judged["1152"]["claims"]) == json.dumps(want)
    verdicts = {c["id"]: c["verdict"] for c in judged["1152"]["claims"]}
    assert verdicts["C2"] == verdicts["C4"] == claims.NOT_JUDGED        # both compare HRL with DMPO
    assert verdicts["C3"] != claims.NOT_JUDGED                          # HRL's alone
    assert judged["1152"]["return_improvements"] == [] != judged["2304"]["return_improvements"]
    assert reproduce.budget_claims(evals, [dataclasses.replace(r, snapshots=()) for r in runs], limited,
                                   logs) == {}


# ---------------------------------------------------------------------------
# Figs. 14 and 15
# ---------------------------------------------------------------------------
def _drawn(monkeypatch, draw, results) -> dict:
    """A budget figure (``draw``: figures.figure14 or figure15) of ``results``: its texts, its lines' x data
    and its axes' labels."""
    seen = {}

    def recording_save(fig, path, layout=True):
        seen["texts"] = " ".join(t.get_text() for t in fig.findobj(plt.Text))
        seen["x"] = [list(line.get_xdata()) for ax in fig.axes for line in ax.get_lines()]
        seen["labels"] = [(ax.get_xlabel(), ax.get_ylabel(), ax.get_xscale()) for ax in fig.axes]
    monkeypatch.setattr(figures, "_save", recording_save)
    draw("unused.png", results)
    return seen


def test_fig15_draws_each_agent_at_its_trained_steps(budget_run, monkeypatch):
    seen = _drawn(monkeypatch, figures.figure15, budget_run["results"])
    assert "DMPO (1 seed)" in seen["texts"] and "default profile, 202,752 steps" in seen["texts"]
    assert [int(SNAPSHOT), 2 * int(SNAPSHOT)] in [[int(x) for x in line] for line in seen["x"]]
    [(xlabel, ylabel, scale)] = seen["labels"]
    assert "env steps trained" in xlabel and "task return / best found" in ylabel and scale == "log"


def test_fig14_draws_each_agent_at_its_trainings_core_seconds(budget_run, monkeypatch):
    curve = budget_run["results"].budget["dmpo"]
    seen = _drawn(monkeypatch, figures.figure14, budget_run["results"])
    assert "DMPO (1 seed)" in seen["texts"] and "Fig. 14" in seen["texts"] and "best found" in seen["texts"]
    assert [p["core_seconds"]["mean"] for p in curve.values()] in seen["x"]
    [(xlabel, ylabel, scale)] = seen["labels"]
    assert "training core-seconds (s on one core" in xlabel and "task return / best found" in ylabel
    assert scale == "log"


def test_the_run_draws_figs_14_and_15_into_its_folder(budget_run):
    for name in ("fig14_core_seconds.png", "fig15_budget.png"):
        image = plt.imread(budget_run["out"] / name)
        assert image.shape[0] > 100 and image.std() > 0            # drawn, not blank


@pytest.mark.parametrize("draw", [figures.figure14, figures.figure15])
def test_a_budget_figure_of_a_run_of_one_budget_draws_its_point_and_of_none_says_so(budget_run, monkeypatch,
                                                                                    draw):
    short = budget_run["short"]
    point = short.budget["dmpo"][str(SNAPSHOT)]
    seen = _drawn(monkeypatch, draw, short)
    assert [point["core_seconds"]["mean"] if draw is figures.figure14 else SNAPSHOT] in seen["x"]
    seen = _drawn(monkeypatch, draw, dataclasses.replace(short, budget={}))
    assert "no budget point in this run's results" in seen["texts"] and seen["x"] == []


def test_results_without_a_budget_object_are_refused(budget_run, tmp_path):
    results = dataclasses.replace(budget_run["results"], budget={"dmpo": {"many": {}}})
    path = tmp_path / "results.json"
    reproduce.write_results(str(path), results)
    with pytest.raises(files.StaleFile, match="budget.dmpo must map env steps to points"):
        reproduce.read_results(str(path))


@pytest.mark.parametrize("tamper, message", [
    (lambda seconds: seconds["per_seed"].__setitem__(0, -1.0), "core_seconds must hold each training seed's"),
    (lambda seconds: seconds.__setitem__("mean", seconds["mean"] + 1.0), "core_seconds must hold"),
    (lambda seconds: seconds["per_seed"].append(1.0), "core_seconds must hold"),
    (lambda seconds: seconds.pop("mean"), "mean"),
], ids=["negative", "mean-edited", "a-seed-more", "no-mean"])
def test_results_with_a_tampered_core_seconds_are_refused(budget_run, tmp_path, tamper, message):
    results = copy.deepcopy(budget_run["results"])
    tamper(results.budget["dmpo"][str(SNAPSHOT)]["core_seconds"])
    path = tmp_path / "results.json"
    reproduce.write_results(str(path), results)                        # its checksum too: only the check
    with pytest.raises(files.StaleFile, match=message):
        reproduce.read_results(str(path))


def test_results_with_a_budget_claim_of_no_verdict_are_refused(budget_run, tmp_path):
    results = copy.deepcopy(budget_run["results"])
    results.budget_claims[str(SNAPSHOT)]["claims"][0]["verdict"] = "maybe"
    path = tmp_path / "results.json"
    reproduce.write_results(str(path), results)
    with pytest.raises(files.StaleFile, match="budget_claims.1152.claims must be claims with a verdict"):
        reproduce.read_results(str(path))


# ---------------------------------------------------------------------------
# Fig. 3: the final returns told apart
# ---------------------------------------------------------------------------
def _log(start: float, end: float, seed: int) -> dict:
    """A training log whose return climbs from ``start`` to ``end`` over 50 rounds of 4,608 steps."""
    steps = np.arange(1, 51) * 4608
    returns = end + (start - end) * np.exp(-steps / 20_000.0) + seed
    return {"env_steps": steps.tolist(), "episode_return": returns.tolist()}


def test_fig3_sets_its_y_range_by_the_last_80_percent_of_training(monkeypatch):
    seen = {}

    def recording_save(fig, path, layout=True):
        seen["ylim"], seen["ylabel"] = fig.axes[0].get_ylim(), fig.axes[0].get_ylabel()
    monkeypatch.setattr(figures, "_save", recording_save)
    logs = {"dmpo": [_log(-30_000.0, 3_400.0, s) for s in range(2)],
            "hrl": [_log(-10_000.0, 3_900.0, s) for s in range(2)]}
    figures.figure3("unused.png", logs)
    low, high = seen["ylim"]
    later = [r for curves in logs.values() for c in curves
             for x, r in zip(c["env_steps"], c["episode_return"]) if x >= 0.2 * c["env_steps"][-1]]
    assert low <= min(later) and high >= max(later)                # every later point is on the axes
    assert high - low < 1.2 * (max(later) - min(later))            # and they fill them
    assert low > -10_000.0                                          # the first episodes leave them
    assert "the last 80% of training; earlier episodes may lie below" in seen["ylabel"]


def test_the_front_keeps_the_points_no_cheaper_one_matches():
    x, y = figures._front([(3.0, 0.6), (1.0, 0.5), (2.0, 0.4), (3.0, 0.7), (4.0, 0.7)])
    assert x.tolist() == [1.0, 3.0] and y.tolist() == [0.5, 0.7]
    assert [a.size for a in figures._front([])] == [0, 0]


def test_fig14_marks_the_grid_points_and_draws_each_familys_front(budget_run, monkeypatch):
    curve = budget_run["results"].budget["dmpo"]
    dearer = copy.deepcopy(curve)
    for point in dearer.values():                       # a grid point: 10x the seconds, 0.1 more return
        point["core_seconds"] = {k: (np.array(v) * 10).tolist() if k == "per_seed" else v * 10
                                 for k, v in point["core_seconds"].items()}
        point["over_best_found"] = {k: v + 0.1 for k, v in point["over_best_found"].items()}
    results = dataclasses.replace(budget_run["results"], budget={"dmpo": curve, "dmpo_x1_w256": dearer})
    seen = _drawn(monkeypatch, figures.figure14, results)
    assert "DMPO, 1x updates, width 256 (1 seed)" in seen["texts"] and "flat front" in seen["texts"]
    assert "two-level front" not in seen["texts"]                       # no two-level agent in this run
    points = sorted((p["core_seconds"]["mean"], p["over_best_found"]["mean"])
                    for c in (curve, dearer) for p in c.values())
    assert figures._front(points)[0].tolist() in seen["x"]


def test_the_grid_table_marks_each_base_agents_best_setting(budget_run):
    results = budget_run["results"]
    assert reports.grid_choice(results) == {} and reports._grid_markdown(results) == []
    curve = results.budget["dmpo"]
    better = copy.deepcopy(curve)
    for point in better.values():
        point["over_best_found"] = {k: v + 0.1 for k, v in point["over_best_found"].items()}
    grid = dataclasses.replace(results, budget={"dmpo": curve, "dmpo_x1_w256": better,
                                                "dmpo_x4_w64": copy.deepcopy(curve)}, validation=True)
    (points, best), = reports.grid_choice(grid).values()
    assert [a for a, _ in points] == ["dmpo", "dmpo_x4_w64", "dmpo_x1_w256"]
    assert best == "dmpo_x1_w256"
    table = "\n".join(reports._grid_markdown(grid))
    last = list(better.values())[-1]
    assert "validation scenarios, not for reporting" in table
    assert f"| DMPO | x1 | 1/8 | 256 | **{reports._interval(last['over_best_found'], '{:.2f}')}** |" in table
    assert "| DMPO | x1 | 1/8 | 64 | " in table and "| DMPO | x4 | 1/2 | 64 | " in table    # quick's 8 envs
    evaluated = "\n".join(reports._grid_markdown(dataclasses.replace(grid, validation=False)))
    assert "evaluation scenarios (not for choosing)" in evaluated


def test_a_grid_points_estimate_scales_its_bases_update_half():
    profile = registry.PROFILES["default"]
    run = lambda agent: next(r for r in reproduce.plan_runs(profile, reproduce.Task(), (agent,))
                             if r.part == "main")
    base, measured = reproduce.estimated_core_s(run("dmpo"), profile)
    assert measured and base == registry.spec("dmpo").measured[("default", "main")]
    point, measured = reproduce.estimated_core_s(run("dmpo_x1_w256"), profile)
    assert not measured and point == pytest.approx(base * (0.5 + 0.5 * 1 * reproduce.GRID_WIDTH_COST[256]))
    assert reproduce.estimated_core_s(run("dmpo_x4_w64"), profile)[0] == pytest.approx(base * 2.5)


def test_a_budget_figure_of_many_agents_puts_its_legend_beside_the_axes(budget_run, monkeypatch):
    curve = budget_run["results"].budget["dmpo"]
    many = {agent: copy.deepcopy(curve) for agent in registry.learned_agents("grid")[:12]}
    results = dataclasses.replace(budget_run["results"], budget={"dmpo": curve, **many})
    seen = {}
    monkeypatch.setattr(figures, "_save", lambda fig, path, layout=True: seen.update(
        size=tuple(fig.get_size_inches()), legends=len(fig.legends), axes_legend=fig.axes[0].get_legend()))
    for draw in (figures.figure14, figures.figure15):
        draw("unused.png", results)
        assert seen["size"] == (14.0, 6.5) and seen["legends"] == 1 and seen["axes_legend"] is None
