"""reproduce.py end to end on its quick profile, and its statistics, claim rules, files and command line."""
import contextlib
import dataclasses
import json
import os
import pickle
import re
import shlex
import shutil
import signal
import subprocess
import sys
import time

import matplotlib.pyplot as plt
import numpy as np
import pytest

import claims
import figures
import files
import registry
import reports
import reproduce
import results_json
import sim
from helpers import sigint_as_in_a_terminal

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
VERDICTS = {"holds", "does not hold", "inconclusive", "not judged"}


@pytest.fixture(scope="module")
def quick_run(pipelines):
    """The folder of ``python reproduce.py --quick`` (conftest's pipelines), with what it printed in
    console.txt for the tests that read it."""
    run = pipelines.finished("quick")
    if not (run["out"] / "console.txt").exists():
        (run["out"] / "console.txt").write_text(run["log"].read_text())
    return run["out"]


@contextlib.contextmanager
def drawing_only(*names):
    """A pipeline run under test that checks no figure draws only these (quick_run draws and checks them
    all)."""
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(figures, "FIGURES", {name: figures.FIGURES[name] for name in names})
        yield


def test_quick_run_draws_every_figure_as_a_valid_png(quick_run):
    for fig in figures.FIGURES:
        paths = list(quick_run.glob(f"{fig}_*.png"))
        assert len(paths) == 1, fig
        assert paths[0].read_bytes()[:8] == PNG_MAGIC
        image = plt.imread(paths[0])
        assert image.shape[0] > 300 and image.shape[1] > 400
        assert image[..., :3].std() > 0.01            # not a blank canvas


def test_results_json_has_every_agent_metric_interval_and_verdict(quick_run):
    results = reproduce.read_json(str(quick_run / "results.json"))      # null read back as NaN
    expected = {"energy_kwh", "mean_power_kw", "violation_steps", "violation_degree_hours", "chiller_starts",
                "handovers", "avg_chiller_off_time_h", "short_cycles", "zero_chiller_steps",
                "wrong_count_steps", "task_return", "return_balance", "return_onoff", "return_power",
                "return_temperature"}
    for part in reproduce.PARTS:
        main = [name for name in registry.display_order()          # the ablation variants of
                if registry.REGISTRY[name].group == "main"]        # registry.py train when named
        assert set(results["summary"][part]) == set(main)
        for agent, values in results["summary"][part].items():
            assert set(values) == expected | {"per_seed"}, agent
            for metric in expected:
                stats = values[metric]
                assert set(stats) == {"mean", "iqm", "ci_low", "ci_high"}
                if np.isfinite(stats["mean"]):
                    assert stats["ci_low"] - 1e-9 <= stats["mean"] <= stats["ci_high"] + 1e-9, (agent, metric)
            assert len(values["per_seed"]) == (1 if agent in registry.fixed_agents()
                                               else results["profile"]["train_seeds"])
    assert [c["id"] for c in results["claims"]] == [f"C{i}" for i in range(1, 9)]
    for claim in results["claims"]:
        assert claim["verdict"] in VERDICTS - {"not judged"}
        low, high = claim["interval"]
        assert low <= high
        for condition in claim["conditions"]:
            assert condition["verdict"] in VERDICTS and condition["op"] in claims.OPS
    limits = results["limits"]
    assert limits["lower_bound_kwh"] <= limits["optimal_energy_kwh"]
    assert limits["best_scripted_return"] == max(r["task_return"] for r in results["reward_studies"]["swap"])
    assert limits["best_found_kind"] == "search"     # the return reference is the search's best, not a period
    assert limits["best_found_return"] == results["reward_studies"]["best_schedule"]["task_return"]
    assert limits["best_found_return"] >= limits["best_scripted_return"]
    bound = results["reward_studies"]["upper_bound"]["task_return"]           # from both sides
    assert limits["return_upper_bound"] == bound >= limits["best_found_return"]
    assert limits["best_over_bound"] == pytest.approx(limits["best_found_return"] / bound)
    assert limits["swap_value"] == pytest.approx(
        1 - limits["never_swap_return"] / limits["best_found_return"])
    assert {row["metric"] for row in results["improvements"]} >= {"energy_kwh"}
    for row in results["improvements"]:
        assert 0.0 <= row["ci_low"] <= row["p"] <= row["ci_high"] <= 1.0
    timings = json.loads((quick_run / "timings.json").read_text())
    assert {"python", "numpy", "matplotlib", "tqdm"} <= set(timings["versions"])
    assert {"train", "evaluate", "figures", "total"} <= set(timings["wall_time_s"])
    assert "wall_time_s" not in results and "trained_this_run" not in results and "date" not in results


def test_results_md_has_every_table_and_a_three_way_verdict_for_each_claim(quick_run):
    text = (quick_run / "RESULTS.md").read_text()
    for i in range(1, 9):
        line = next(row for row in text.splitlines() if row.startswith(f"| C{i}:"))
        assert any(f"**{v}**" in line for v in VERDICTS - {"not judged"}), line
        assert line.count("|") >= 5 and "[" in line      # judged on an interval
    for label in (s.label for s in registry.REGISTRY.values() if s.group == "main"):
        assert f"| {label} |" in text
    for heading in ("## Intervals", "## Probability of improvement", "## What the task reward prefers",
                    "## The reward's optimum against start-up physics", "## Timings"):
        assert heading in text
    assert "energy / optimal" in text and "return / best found" in text and "best found / bound" in text
    assert "return / best schedule" not in text and "return / best scripted" not in text
    assert "| 5 min |" in text and "| never |" in text


def test_files_keep_the_users_umask(quick_run):
    for path in [quick_run / "results.json", quick_run / "RESULTS.md", next(quick_run.glob("fig1_*.png")),
                 next((quick_run / "checkpoints").glob("*.npz")), next((quick_run / "eval").glob("*.npz"))]:
        assert path.stat().st_mode & 0o777 == 0o644, path


def test_a_second_run_retrains_nothing_and_writes_the_same_bytes(quick_run, capsys, monkeypatch):
    before = {p: p.stat().st_mtime_ns for p in (quick_run / "checkpoints").glob("*.npz")}
    results = (quick_run / "results.json").read_bytes()
    debris = quick_run / "eval" / ".hbp_x.npz.abc12345.hvac-hrl.tmp"       # an own atomic write, interrupted
    debris.write_text("left by a crash")
    precious = quick_run / "thesis_draft.tmp"                          # not ours: never touched
    precious.write_text("precious")
    for path in (debris, precious):
        os.utime(path, (time.time() - 2 * 86400, time.time() - 2 * 86400))
    for stage in ("energy_bounds", "reward_studies"):      # saved in eval/ by the first run: read, not rerun
        monkeypatch.setattr(reproduce, stage, lambda *args, **kwargs: pytest.fail("recomputed a saved study"))
    monkeypatch.setattr(reproduce.baselines, "evaluate", lambda *args, **kwargs: pytest.fail("re-evaluated"))
    with drawing_only("fig1"):
        reproduce.main(["--quick", "--out", str(quick_run), "--jobs", "1"])
    out = capsys.readouterr().out
    assert "10 of 10 agents already" in out and "removed 1 temporary file" in out
    assert precious.read_text() == "precious" and not debris.exists()
    precious.unlink()
    assert {p: p.stat().st_mtime_ns for p in (quick_run / "checkpoints").glob("*.npz")} == before
    assert (quick_run / "results.json").read_bytes() == results
    assert json.loads((quick_run / "timings.json").read_text())["trained_this_run"] == {}
    assert not list(quick_run.rglob("*.tmp"))


def test_after_a_code_change_every_training_is_new_and_the_old_ones_are_counted(quick_run, monkeypatch):
    runs = reproduce.plan_runs(reproduce.profile_of(reproduce.parse_args(["--quick"])))
    folder = str(quick_run / "checkpoints")
    assert all(reproduce.is_trained(r, folder) for r in runs) and reproduce._stale(runs, folder) == 0
    monkeypatch.setitem(reproduce.LOADED_CODE, "training", "changed")
    changed = reproduce.plan_runs(reproduce.profile_of(reproduce.parse_args(["--quick"])))
    assert not any(reproduce.is_trained(r, folder) for r in changed)
    assert reproduce._stale(changed, folder) == len(changed) + len(reproduce.snapshot_runs(changed))


def test_a_corrupt_evaluation_or_checkpoint_is_reported_and_recomputed(quick_run, capsys):
    results = (quick_run / "results.json").read_bytes()
    evaluation = sorted((quick_run / "eval").glob("hrl_*.npz"))[0]
    evaluation.write_bytes(evaluation.read_bytes()[:100])
    checkpoint = quick_run / "checkpoints" / f"{_main().key}.npz"    # not its snapshot's
    checkpoint.write_bytes(checkpoint.read_bytes()[:100])
    bounds = next((quick_run / "eval").glob("bounds_*.json"))      # a saved study (bounds, reward studies)
    bounds.write_text(bounds.read_text()[:5])
    with drawing_only("fig1"):
        reproduce.main(["--quick", "--out", str(quick_run), "--jobs", "1"])
    out = capsys.readouterr().out
    assert (f"training {checkpoint} (or its log {checkpoint.stem}_log.json) cannot be used" in out
            and f"evaluation {evaluation} cannot be used" in out)
    assert f"saved study {bounds} cannot be used" in out
    assert "9 of 10 agents already" in out
    # retrained bit for bit: the same results, but for the core-seconds the retraining took (a wall time)
    assert _without_core_seconds((quick_run / "results.json").read_bytes()) == _without_core_seconds(results)


def _without_core_seconds(text: bytes) -> str:
    """results.json's content without its checksum and its budget points' core_seconds, as text."""
    results = json.loads(text)
    for points in results["budget"].values():
        for point in points.values():
            del point["core_seconds"]
    del results["checksum"]
    return json.dumps(results, sort_keys=True)


def test_only_redraws_the_named_figures_and_refuses_budget_flags(quick_run, capsys):
    fig5, fig7 = next(quick_run.glob("fig5_*.png")), next(quick_run.glob("fig7_*.png"))
    before5, before7 = fig5.stat().st_mtime_ns, fig7.stat().st_mtime_ns
    reproduce.main(["--out", str(quick_run), "--only", "fig5,fig10"])
    assert fig5.stat().st_mtime_ns > before5 and fig7.stat().st_mtime_ns == before7
    with pytest.raises(SystemExit):
        reproduce.parse_args(["--out", str(quick_run), "--only", "fig5", "--steps", "10"])
    assert "takes no --steps" in capsys.readouterr().err


def test_only_without_results_says_what_to_do(tmp_path):
    with pytest.raises(SystemExit, match="run without --only first"):
        reproduce.main(["--out", str(tmp_path), "--only", "fig3"])


def test_print_jobs_lines_train_exactly_what_the_pipeline_finds(tmp_path, capsys):
    reproduce.main(["--quick", "--out", str(tmp_path), "--print-jobs"])
    lines = capsys.readouterr().out.strip().splitlines()
    runs = reproduce.plan_runs(reproduce.profile_of(reproduce.parse_args(["--quick"])))
    assert len(lines) == len(runs) == 10
    assert [shlex.split(line)[-1] for line in lines] == [r.key for r in runs]
    assert shlex.split(lines[0])[1] == os.path.abspath(sys.executable)     # the interpreter, not "python"
    # exactly as a batch node runs it: no virtual environment activated, nothing inherited
    done = subprocess.run(["env", "-i", "PATH=/usr/bin:/bin", "bash", "-c", lines[0]], cwd=str(tmp_path),
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "checkpoints" / f"{runs[0].key}.npz").exists()
    reproduce.train_all(runs[:2], str(tmp_path / "checkpoints"), 1,
                        reproduce.profile_of(reproduce.parse_args(["--quick"])))
    out = capsys.readouterr().out
    assert "1 of 2 agents already" in out and "estimate: " in out and "core-seconds" in out


def test_print_jobs_into_a_closed_pipe_exits_quietly(tmp_path):
    # the reader is gone before the first line is written (as `| head -1` is, by the last ones)
    process = subprocess.Popen([sys.executable, "reproduce.py", "--quick", "--out", str(tmp_path),
                                "--print-jobs"],
                               cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    process.stdout.close()
    err = process.stderr.read().decode()
    assert process.wait(timeout=60) == files.SIGPIPE_STATUS, err     # 141, as a program stopped by SIGPIPE
    assert "Traceback" not in err and "BrokenPipeError" not in err and "Exception ignored" not in err, err


def test_the_time_estimate_comes_from_the_measured_trainings():
    default = registry.PROFILES["default"]
    runs = reproduce.plan_runs(default)
    measured = sum(registry.spec(r.agent).measured[("default", r.part)]      # the registry's entries
                   for r in runs)
    assert sum(reproduce.estimated_core_s(r, default)[0] for r in runs) == pytest.approx(measured)
    assert all(reproduce.estimated_core_s(r, default)[1] for r in runs)
    line = reproduce.training_estimate(runs, 2, default)
    assert f"{measured:,.0f} core-seconds" in line and "no measured time" not in line
    assert f"about {measured / 2 / 60:,.1f} min" in line and "--jobs 2" in line
    longer = reproduce.plan_runs(reproduce.dataclasses.replace(default, steps=4 * default.steps))   # --steps
    main = [r for r in longer if r.part == "main" and r.agent == "ddpg"][0]
    trained = lambda r: reproduce._trained_steps(r.steps, r.config)
    first = [r for r in runs if r.part == "main" and r.agent == "ddpg"][0]
    assert reproduce.estimated_core_s(main, default)[0] == pytest.approx(
        registry.spec("ddpg").measured[("default", "main")] * trained(main) / trained(first))
    odd = reproduce.dataclasses.replace(runs[0],
                                        config=reproduce.dataclasses.replace(runs[0].config, num_envs=3))
    seconds, measured_odd = reproduce.estimated_core_s(odd, default)
    assert not measured_odd and seconds == pytest.approx(trained(odd) * default.estimate_s_per_step)
    assert "1 of them with no measured time: estimated from the profile's" in \
        reproduce.training_estimate([odd] + runs[1:], 2, default)


def _strict_loads(text):
    def refuse(token):
        raise ValueError(f"not strict JSON: {token}")
    return json.loads(text, parse_constant=refuse)


def test_results_json_is_the_results_record_field_for_field(quick_run):
    """results_json.Results is the file's one shape: read back and written again it gives the same content,
    key for key in the file's order; its accessors read what the file holds."""
    path = quick_run / "results.json"
    content = {k: v for k, v in json.loads(path.read_text()).items() if k not in (files.KEY_FIELD,
                                                                                   files.CHECKSUM_FIELD)}
    results = reproduce.read_results(str(path))
    assert files.json_text(results.to_json()) == files.json_text(content)
    assert list(content) == [f.name for f in dataclasses.fields(results_json.Results)]
    assert list(content["limits"]) == [f.name for f in dataclasses.fields(results_json.Limits)]
    hrl, stats = content["summary"]["main"]["hrl"], ("mean", "ci_low", "ci_high")
    assert results.interval("hrl", "task_return") == tuple(hrl["task_return"][k] for k in stats)
    returns = lambda rows: [row["task_return"] for row in rows]
    assert returns(results.per_seed("hrl")) == returns(hrl["per_seed"])
    assert results.agents_in() == list(content["summary"]["main"])
    assert results.has("hbp", "limited") and not results.has("nosuch")
    row = content["return_improvements"][0]
    assert results.return_improvement(row["x"], row["y"]) == row
    assert results.return_improvement("hbp", "nosuch") is None
    assert results.profile == reproduce.profile_of(reproduce.parse_args(["--quick"]))
    assert results.reward == sim.RewardConfig() and results.limits.best_found_kind == "search"


def test_results_timings_and_logs_are_strict_json(quick_run):
    paths = [quick_run / "results.json", quick_run / "timings.json"]
    paths += sorted((quick_run / "checkpoints").glob("*.json"))
    for path in paths:
        _strict_loads(path.read_text())
    results = reproduce.read_json(str(quick_run / "results.json"))
    raw = _strict_loads((quick_run / "results.json").read_text())
    assert (raw["profile"]["limited_steps"] is None
            and results["profile"]["limited_steps"] is None)   # None: none
    for part in reproduce.PARTS:       # an undefined statistic is null in the file and NaN when read back
        for agent, values in raw["summary"][part].items():
            for metric, stats in values.items():
                if metric != "per_seed":
                    for key, value in stats.items():
                        read = results["summary"][part][agent][metric][key]
                        assert np.isnan(read) if value is None else read == value


def test_write_json_round_trips_nan_and_infinity_through_null(tmp_path):
    data = {"a": float("nan"), "b": [1.0, float("inf"), -float("inf")], "arr": np.array([np.nan, 2.0]),
            "c": {"interval": [float("nan"), 3.0], "x": np.float32("nan")}, "interval": None,
            "limited_steps": None, "n": np.int64(4), "s": "text"}
    path = str(tmp_path / "x.json")
    files.write_json(path, data)
    raw = _strict_loads(open(path).read())
    assert raw["a"] is None and raw["b"] == [1.0, None, None] and raw["arr"] == [None, 2.0]
    back = reproduce.read_json(path)
    assert np.isnan(back["a"]) and back["b"][0] == 1.0 and np.isnan(back["b"][1]) and np.isnan(back["b"][2])
    assert np.isnan(back["arr"][0]) and np.isnan(back["c"]["interval"][0]) and np.isnan(back["c"]["x"])
    assert (back["interval"] is None and back["limited_steps"] is None and back["n"] == 4
            and back["s"] == "text")


@pytest.mark.parametrize("stop, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_ctrl_c_or_sigterm_prints_one_line_and_leaves_no_process(tmp_path, stop, status):
    """Ctrl-C goes to the main process (its workers ignore it); SIGTERM (kill) did too, and killed it alone:
    its pool's workers trained on, orphaned. Either now stops every process of the run."""
    process = subprocess.Popen([sys.executable, "reproduce.py", "--quick", "--agents", "ddpg,dmpo",
                                "--out", str(tmp_path), "--jobs", "1"],
                               cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               env=dict(os.environ, OPENBLAS_NUM_THREADS="1"), start_new_session=True,
                               preexec_fn=sigint_as_in_a_terminal)
    deadline = time.time() + 60
    while not list((tmp_path / "checkpoints").glob("*.npz")) and time.time() < deadline:
        time.sleep(0.1)       # the first training is saved: the signal comes in the middle of the second
    assert list((tmp_path / "checkpoints").glob("*.npz")), "no training was saved in 60 s"
    process.send_signal(stop)
    _, err = process.communicate(timeout=60)
    assert process.returncode == status
    lines = [row for row in err.splitlines() if row.strip() and "it/s]" not in row and "step/s]" not in row]
    assert lines[-1] == "interrupted; rerun the same command to resume"
    assert "Traceback" not in err and "leaked" not in err
    deadline = time.time() + 10
    while _running_in_group(process.pid) and time.time() < deadline:   # the run's own session and group
        time.sleep(0.1)
    assert not _running_in_group(process.pid), "a process of the stopped run is still alive"


def _running_in_group(group: int) -> list:
    """The processes of process group ``group`` that have not exited: a zombie (exited, waiting to be reaped
    by the process that inherited it, which here takes about 2 s) is not running."""
    listed = subprocess.run(["ps", "-A", "-o", "pgid=,stat="], capture_output=True, text=True, check=True)
    rows = [row.split() for row in listed.stdout.splitlines() if row.strip()]
    return [row for row in rows if int(row[0]) == group and not row[1].startswith("Z")]


def test_an_unusable_out_fails_before_any_work(tmp_path):
    target = tmp_path / "a_file"
    target.write_text("")
    with pytest.raises(SystemExit, match="is a file, not a folder"):
        reproduce.main(["--quick", "--out", str(target)])


def test_help_explains_every_flag(capsys):
    with pytest.raises(SystemExit):
        reproduce.main(["--help"])
    text = capsys.readouterr().out
    for flag in ("--profile", "--quick", "--plant", "--chillers", "--n-desired", "--reward", "--out",
                 "--agents", "--eval-seeds", "--steps", "--train-seeds", "--jobs", "--only", "--print-jobs",
                 "--train-run"):
        assert flag in text


@pytest.mark.parametrize("argv,match", [(["--only", "fig99"], "--only takes figure names"),
                                        (["--jobs", "0"], "--jobs must be in 1..256"),
                                        (["--steps", "0"], "--steps must be in 1..100,000,000"),
                                        (["--chillers", "0"], "--chillers must be in 1..6"),
                                        (["--n-desired", "3"], "--n-desired must be in 0..2"),
                                        (["--agents", "hrl,nosuch"], "--agents takes names"),
                                        (["--agents", "hrl,,dmpo"], "--agents takes names"),
                                        (["--agents", ","], "--agents takes names"),
                                        (["--steps", "100000001"], "--steps must be in 1..100,000,000"),
                                        (["--steps", "99999999999999"], "--steps must be in 1..100,000,000"),
                                        (["--print-jobs", "--train-run", "x"],
                                         "--print-jobs lists the trainings"),
                                        (["--quick", "--profile", "paper"], "--quick is --profile quick"),
                                        (["--plant", "nosuch"], "invalid choice")])
def test_bad_flags_are_refused(argv, match, capsys):
    with pytest.raises(SystemExit) as stop:
        reproduce.parse_args(argv)
    assert stop.value.code == 2
    assert match in capsys.readouterr().err


def test_train_run_of_an_unknown_name_says_where_names_come_from(tmp_path):
    with pytest.raises(SystemExit, match="--print-jobs with the same flags lists them"):
        reproduce.main(["--quick", "--out", str(tmp_path), "--train-run", "hrl_main_seed0_nosuch"])


# ---------------------------------------------------------------------------
# Statistics and claim rules
# ---------------------------------------------------------------------------
def bootstrap_ci(values, rng):
    """Mean and 95% bootstrap interval of one (training seeds, evaluation episodes) matrix
    (claims.Bootstrap)."""
    values = np.atleast_2d(np.asarray(values, dtype=float))
    return claims.Bootstrap(values.shape[1], rng).interval(claims._mean, values)


def test_bootstrap_interval_contains_the_mean_and_shrinks_with_data():
    rng = np.random.default_rng(0)
    small = bootstrap_ci(rng.normal(size=(1, 10)), np.random.default_rng(1))
    large = bootstrap_ci(rng.normal(size=(3, 400)), np.random.default_rng(1))
    assert small[1] <= small[0] <= small[2] and large[1] <= large[0] <= large[2]
    assert large[2] - large[1] < small[2] - small[1]
    assert bootstrap_ci(np.full((1, 5), 3.0), np.random.default_rng(0)) == (3.0, 3.0, 3.0)


def test_stratified_bootstrap_sees_the_spread_between_training_seeds():
    # two seeds that disagree by 10 on every episode: the interval must span most of that gap
    scores = np.stack([np.zeros(20), np.full(20, 10.0)])
    mean, low, high = bootstrap_ci(scores, np.random.default_rng(0))
    assert mean == 5.0 and low < 3.0 and high > 7.0


def test_iqm_trims_a_quarter_each_side():
    assert claims.iqm([0, 1, 2, 3, 4, 5, 6, 100]) == 3.5
    assert claims.iqm([1.0, np.nan, 3.0], nan_is_missing=True) == 2.0   # NaN: no value (no off period)


def test_probability_of_improvement():
    low, high = np.zeros((3, 5)), np.ones((2, 5))
    assert claims.probability_of_improvement(low, high) == 1.0
    assert claims.probability_of_improvement(high, low) == 0.0
    assert claims.probability_of_improvement(low, low) == 0.5
    mixed = np.array([[0.0, 2.0, 0.0, 2.0, 0.0]])
    assert claims.probability_of_improvement(mixed, np.ones((1, 5))) == 0.6


@pytest.mark.parametrize("low,high,op,threshold,verdict", [
    (0.06, 0.09, ">=", 0.05, "holds"), (0.01, 0.04, ">=", 0.05, "does not hold"),
    (0.03, 0.07, ">=", 0.05, "inconclusive"), (0.0, 0.0, "<=", 0.0, "holds"),
    (0.0, 0.4, "<=", 0.0, "inconclusive"), (0.2, 0.4, "<=", 0.0, "does not hold"),
    (0.5, 0.5, "<", 0.5, "does not hold"), (0.1, 0.4, "<", 0.5, "holds")])
def test_a_condition_is_judged_on_its_whole_interval(low, high, op, threshold, verdict):
    assert claims.Condition("x", (low + high) / 2, low, high, op, threshold).verdict == verdict


def test_three_valued_logic_of_claims():
    H, F, U = claims.HOLDS, claims.FAILS, claims.UNSURE
    assert claims.all_of([H, H]) == H and claims.all_of([H, U]) == U and claims.all_of([U, F]) == F
    assert claims.negate(H) == F and claims.negate(U) == U


def test_claims_about_agents_not_trained_are_not_judged():
    scores = {metric: np.ones((1, 3)) for metric in ("energy_kwh", "violation_steps", "chiller_starts")}
    judged = claims.judge_claims({"hbp": scores, "optimal": scores}, {"hbp": scores, "optimal": scores}, {})
    assert [c.verdict for c in judged if c.id != "C7"] == ["not judged"] * 7
    assert judged[6].verdict == "holds"


def test_claims_about_agents_whose_every_training_diverged_say_so():
    scores = {metric: np.ones((1, 3)) for metric in ("energy_kwh", "violation_steps", "chiller_starts")}
    main, limited = {"hbp": scores, "optimal": scores}, {"hbp": scores, "optimal": scores, "hrl": scores}
    gone = {"main": {"dmpo"}, "limited": {"dmpo", "ddpg", "d4pg", "marl"}}
    judged = {c.id: c for c in claims.judge_claims(main, limited, {}, gone)}
    assert judged["C2"].note == "diverged in every training of this run: DMPO; not trained in this run: HRL"
    assert judged["C5"].note == "not trained in this run: DDPG, D4PG"
    assert judged["C8"].verdict == "not judged" and judged["C8"].note == (
        "none of DMPO, DDPG, D4PG, MARL finished a training in this run (diverged in every training of this "
        "run: DMPO, DDPG, D4PG, MARL)")
    plain = {c.id: c for c in claims.judge_claims(main, limited, {})}
    assert plain["C2"].note == "not trained in this run: HRL, DMPO"
    assert plain["C8"].note == "none of DMPO, DDPG, D4PG, MARL trained in this run"


def test_an_agent_registered_at_run_time_is_trained_evaluated_tabled_and_plotted(quick_run, tmp_path,
                                                                                   monkeypatch, capsys):
    """One register(...) call is the whole edit: a flat agent on the DMPO preset under a new name, run in a
    folder that holds another run's evaluations and studies (of HBP, the optimal controller, the rewards)."""
    shutil.copytree(quick_run / "eval", tmp_path / "eval")
    hvac_hrl = reproduce.hvac_hrl
    monkeypatch.setattr(registry, "REGISTRY", dict(registry.REGISTRY))     # undone after the test
    registry.register("dmpo_twin", "flat", "DMPO twin", "#17becf",
                      preset="dmpo")                                    # no display order, no timing
    texts = {}
    save = figures._save

    def recording_save(fig, path, layout=True):
        texts[os.path.basename(path).split("_")[0]] = " ".join(t.get_text() for t in fig.findobj(plt.Text))
        save(fig, path, layout)
    monkeypatch.setattr(figures, "_save", recording_save)
    plotted = ("fig3", "fig4", "fig5", "fig7", "fig8", "fig9")      # the figures that name the agents
    with drawing_only(*plotted):
        reproduce.main(["--quick", "--agents", "dmpo_twin", "--out", str(tmp_path), "--jobs", "1"])
    assert "2 of them with no measured time: estimated from the profile's" in capsys.readouterr().out
    flat = [a for a in registry.display_order() if registry.spec(a).family == "flat"]
    assert flat[-1] == "dmpo_twin"                          # its family's last (no display order of its own)
    names = [p.name for p in (tmp_path / "checkpoints").glob("dmpo_twin_*.npz")]
    assert sorted(n.split("_seed")[0] for n in names) == ["dmpo_twin_limited", "dmpo_twin_main",  # trained,
                                                          "dmpo_twin_main"]                      # + snapshot
    assert list((tmp_path / "eval").glob("dmpo_twin_main_seed0_*.npz"))                            # evaluated
    controller = hvac_hrl.load_controller(str((tmp_path / "checkpoints") / sorted(names)[0]))
    assert isinstance(controller, hvac_hrl.FlatController) and controller.learner.config.preset == "dmpo"
    results = json.loads((tmp_path / "results.json").read_text())
    assert results["agents"] == ["dmpo_twin"]
    for part in reproduce.PARTS:
        assert set(results["summary"][part]) == {"hbp", "optimal", "dmpo_twin"}
    assert "| DMPO twin |" in (tmp_path / "RESULTS.md").read_text()
    for figure in plotted:
        assert "DMPO twin" in texts[figure], figure


def test_no_claims_verdict_or_text_changes_when_an_agent_is_added(quick_run, monkeypatch):
    """Every claim names the agents it compares (C8 too), so a new agent in the run leaves each verdict
    alone."""
    args = reproduce.parse_args(["--quick"])
    runs = reproduce.plan_runs(reproduce.profile_of(args))
    evals = reproduce.evaluate_all(runs, args.task, str(quick_run / "checkpoints"), str(quick_run / "eval"),
                                   reproduce._eval_seeds(reproduce.profile_of(args)), load_only=True)
    matrices = {part: reproduce.score_matrices(evals, runs, part) for part in reproduce.PARTS}
    logs = reproduce._logs(runs, str(quick_run / "checkpoints"))
    before = [c.as_dict() for c in claims.judge_claims(matrices["main"], matrices["limited"], logs)]
    monkeypatch.setattr(registry, "REGISTRY", dict(registry.REGISTRY))
    registry.register("dmpo_twin", "flat", "DMPO twin", "#17becf", preset="dmpo")
    for part in reproduce.PARTS:
        matrices[part]["dmpo_twin"] = matrices[part]["dmpo"]          # a new agent, trained: in the run
    after = [c.as_dict() for c in claims.judge_claims(matrices["main"], matrices["limited"], logs)]
    assert json.dumps(after, default=str) == json.dumps(before, default=str)


# ---------------------------------------------------------------------------
# Names keyed by config, task and code
# ---------------------------------------------------------------------------
def test_run_names_change_with_the_config_the_task_and_the_code(tmp_path, monkeypatch):
    profile = reproduce.profile_of(reproduce.parse_args(["--quick"]))
    a = reproduce.plan_runs(profile)
    b = reproduce.plan_runs(reproduce.dataclasses.replace(profile, steps=profile.steps + 1))
    c = reproduce.plan_runs(profile, reproduce.Task("realistic"))
    assert len(a) == 10 and len({r.key for r in a}) == 10 and os.path.sep not in a[0].key
    assert {r.key for r in a}.isdisjoint({r.key for r in b if r.part == "main"})
    assert {r.key for r in a}.isdisjoint({r.key for r in c})
    for name in registry.TRAINING_CODE:
        (tmp_path / name).write_bytes(open(os.path.join(ROOT, name), "rb").read())
    before = files.code_hash(registry.TRAINING_CODE, str(tmp_path))
    assert before == files.code_hash(registry.TRAINING_CODE)
    with open(tmp_path / "agents.py", "a") as f:
        f.write("\n# a comment changes no name\n")
    assert files.code_hash(registry.TRAINING_CODE, str(tmp_path)) == before
    with open(tmp_path / "agents.py", "a") as f:
        f.write("\nA_CHANGE = 1\n")
    assert files.code_hash(registry.TRAINING_CODE, str(tmp_path)) != before
    monkeypatch.setitem(reproduce.LOADED_CODE, "training", "changed")
    assert {r.key for r in reproduce.plan_runs(profile)}.isdisjoint({r.key for r in a})


def test_the_task_selects_its_own_output_folder():
    assert reproduce.parse_args([]).out == "results"
    assert reproduce.parse_args(["--plant", "realistic"]).out == "results_realistic"
    assert reproduce.parse_args(["--chillers", "3", "--n-desired", "2"]).out == "results_3ch_nd2"


@pytest.mark.parametrize("delay_s", [0.0, 0.3])
def test_ctrl_c_while_the_pool_starts_prints_one_line_and_no_traceback(tmp_path, delay_s):
    # A terminal's Ctrl-C reaches the whole process group: the main process and the manager and workers it is
    # spawning. Send it as soon as training starts (the manager and the pool are being started then).
    process = subprocess.Popen([sys.executable, "reproduce.py", "--quick", "--out", str(tmp_path),
                                "--jobs", "2"],
                               cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               start_new_session=True, preexec_fn=sigint_as_in_a_terminal,
                               env=dict(os.environ, OPENBLAS_NUM_THREADS="1", PYTHONUNBUFFERED="1"))
    for line in process.stdout:
        if line.startswith("training:"):
            break
    time.sleep(delay_s)
    os.killpg(process.pid, signal.SIGINT)
    _, err = process.communicate(timeout=60)
    assert process.returncode == 130, err
    lines = [row for row in err.splitlines() if row.strip() and "it/s]" not in row and "step/s]" not in row]
    assert lines[-1] == "interrupted; rerun the same command to resume", err
    assert "Traceback" not in err and "Error" not in err and "leaked" not in err, err


# ---------------------------------------------------------------------------
# The reward as part of the task (--reward)
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("item,match", [("nosuch=1", "unknown RewardConfig field 'nosuch'"),
                                        ("alpha_h=nan", "RewardConfig.alpha_h must be a finite number >= 0"),
                                        ("alpha_h=-1", "RewardConfig.alpha_h must be a finite number >= 0"),
                                        ("alpha_h", "--reward takes KEY=VALUE"),
                                        ("alpha_h=ten", "RewardConfig.alpha_h must be a number"),
                                        ("n_desired=2", "use --n-desired")])
def test_a_bad_reward_exits_2_naming_it_before_any_work(item, match, tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(reproduce, "train_all", lambda *a, **k: pytest.fail("trained"))
    with pytest.raises(SystemExit) as exit_:
        reproduce.main(["--quick", "--reward", item, "--out", str(tmp_path / "x")])
    assert exit_.value.code == 2 and match in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
    import hvac_hrl
    with pytest.raises(SystemExit) as exit_:
        hvac_hrl.main(["--agent", "hrl", "--profile", "quick", "--reward", item, "--out",
                       str(tmp_path / "y")])
    assert exit_.value.code == 2 and match in capsys.readouterr().err


def test_the_reward_is_in_every_name_the_folder_and_the_job_lines(capsys):
    profile = reproduce.profile_of(reproduce.parse_args(["--quick"]))
    paper = reproduce.plan_runs(profile, reproduce.Task())
    ten = reproduce.plan_runs(profile, reproduce.Task(reward_changes=(("alpha_h", 10.0),)))
    assert {r.key for r in paper}.isdisjoint({r.key for r in ten})
    assert reproduce.Task(reward_changes=(("alpha_h", 30),)) == reproduce.Task()    # the default is no change
    args = reproduce.parse_args(["--plant", "realistic", "--reward", "alpha_h=10"])
    assert args.out == "results_realistic_alpha_h10" and args.task.reward.alpha_h == 10.0
    assert reproduce.parse_args(["--reward", "lambda_h=3", "--reward", "alpha_h=10"]).out == \
        "results_alpha_h10_lambda_h3"
    reproduce.main(["--quick", "--plant", "realistic", "--reward", "alpha_h=10", "--print-jobs"])
    lines = capsys.readouterr().out.strip().splitlines()
    keys = {r.key for r in reproduce.plan_runs(profile, args.task)}
    assert all("--reward alpha_h=10.0" in line for line in lines)
    assert {shlex.split(line)[-1] for line in lines} == keys
    parsed = reproduce.parse_args(shlex.split(lines[0])[3:])
    assert parsed.task == args.task


@pytest.fixture(scope="module")
def sibling_runs(pipelines):
    """Three --quick tasks beside each other (conftest's pipelines): the paper task, the realistic plant at
    alpha_h = 10, and the paper plant at alpha_h = 10, HRL alone, run last in a folder that held the paper
    task's checkpoints, evaluations and studies."""
    quick, ten = pipelines.finished("quick"), pipelines.finished("alpha_h10")["out"]
    realistic = pipelines.finished("realistic")["out"]
    return {"root": ten.parent, "paper": ten.parent / "results", "ten": ten, "realistic": realistic,
            "before": quick["copied_checkpoints"]}


def test_cached_trainings_of_one_reward_are_never_reused_for_another(sibling_runs):
    ten = sibling_runs["ten"]
    timings = json.loads((ten / "timings.json").read_text())
    trained = 2                                            # HRL's main and limited parts
    assert len(timings["trained_this_run"]) == trained     # retrained, not taken from the alpha_h = 30 runs
    after = {p.name for p in (ten / "checkpoints").glob("*.npz")}
    snapshots = len(registry.PROFILES["quick"].snapshots)  # saved by HRL's main training on its way
    assert sibling_runs["before"] < after and len(after - sibling_runs["before"]) == trained + snapshots
    # nor the paper task's evaluations and reward studies, saved in the same eval/ folder
    paper, alpha = (reproduce.read_json(str(f / "results.json")) for f in (sibling_runs["paper"], ten))
    assert len(list((ten / "eval").glob("reward_studies_*.json"))) == 2
    assert paper["summary"]["main"]["hbp"]["task_return"] != alpha["summary"]["main"]["hbp"]["task_return"]
    assert paper["reward_studies"]["swap"] != alpha["reward_studies"]["swap"]


def test_a_quick_run_at_a_new_reward_records_it(sibling_runs):
    results = reproduce.read_json(str(sibling_runs["realistic"] / "results.json"))
    assert results["reward"]["alpha_h"] == 10.0 and results["sim"]["reward"]["alpha_h"] == 10.0
    assert results["reward_changes"] == {"alpha_h": 10.0}
    swap = results["reward_studies"]["swap"]
    assert results["best_scripted_swap_min"] == max(swap, key=lambda r: r["task_return"])["swap_every_min"]
    assert results["best_scripted_swap_min"] >= 60.0        # on this task the scripted optimum is not cycling
    text = (sibling_runs["realistic"] / "RESULTS.md").read_text()
    assert "but alpha_h = 10" in text.split("\n")[2]


def test_fig11_and_tasks_md_gather_the_sibling_runs(sibling_runs):
    realistic = sibling_runs["realistic"]
    results = reproduce.read_results(str(realistic / "results.json"))
    tasks = reproduce.sibling_tasks(str(realistic), results)[0]
    assert sorted(t["name"] for t in tasks) == ["alpha_h10", "paper", "realistic_alpha_h10"]
    values = [t["results"].limits.swap_value for t in tasks]          # along the value of swapping
    assert values == sorted(values) and all(0.0 <= v <= 1.0 for v in values)
    for t in tasks:        # what Fig. 11 needs, written by every run
        r = t["results"]
        assert r.limits.best_found_return >= r.limits.best_scripted_return
        pairs = ([("hrl", "dmpo"), ("hrl", "marl"), ("marl", "dmpo")] if r.agents != ["hrl"]
                 else [])                                                                   # HRL alone
        assert [(row["x"], row["y"]) for row in r.return_improvements] == pairs
        for row in r.return_improvements:
            assert 0.0 <= row["ci_low"] <= row["p_x_higher"] <= row["ci_high"] <= 1.0
    assert len(list(realistic.glob("fig*.png"))) == len(figures.FIGURES)   # every figure, on this plant
    ten = sibling_runs["ten"]                              # the run that came last: it gathered the others
    image = plt.imread(next(ten.glob("fig11_*.png")))
    assert image.shape[0] > 300 and image[..., :3].std() > 0.01
    text = (ten / "TASKS.md").read_text()
    for name in ("paper", "alpha_h10", "realistic_alpha_h10"):
        assert f"| {name} |" in text
    assert [row.split(" | ")[2] for row in text.splitlines() if row.startswith("| alpha_h10 |")
            and "best found" not in row
            and "P(" not in row] == ["HRL"]                 # a task run with some agents is tabled with those
    rows = [row for row in text.splitlines() if row.startswith("| realistic_alpha_h10 |")]
    assert sum("| HRL |" in row for row in rows) == 1 and sum("P(HRL > DMPO)" in row for row in rows) == 1
    hrl = next(row for row in rows if "| HRL |" in row)
    ratio = results.mean("hrl", "task_return") / results.limits.best_found_return
    assert f"| {ratio:.3f} [" in hrl and hrl.count("[") == 6          # every cell with its interval


def test_fig11_draws_a_variant_of_hrl_only_where_every_task_has_it():
    def task(*agents):                 # results whose other fields are not read here
        fields = dict.fromkeys(f.name for f in dataclasses.fields(results_json.Results))
        summary = {"main": {a: {} for a in agents}}
        return {"results": results_json.Results(**dict(fields, summary=summary, controllers={}))}
    two = [task("hrl", "marl", "dmpo", "hrl_goals12_updates4"),
           task("hrl", "marl", "hrl_goals12_updates4", "hrl_goals6")]
    agents = figures._figure11_agents(two)
    assert set(agents) == {"hrl", "marl", "dmpo", "hrl_goals12_updates4"}      # not hrl_goals6: on one task
    assert figures._figure11_agents(two[:1] + [task("hrl", "marl")]) == [
        a for a in registry.display_order() if a in ("hrl", "marl", "dmpo")]


def test_p_hrl_above_x_in_return_is_the_probability_of_improvement_reversed():
    x = {"task_return": np.array([[3.0, 5.0], [4.0, 6.0]])}
    y = {"task_return": np.array([[1.0, 5.0], [2.0, 7.0]])}
    rows = claims.return_improvements({"hrl": x, "dmpo": y})
    assert len(rows) == 1 and rows[0]["y"] == "dmpo"
    # Episode 0: HRL above DMPO in all 4 seed pairs; episode 1: (5 vs 5 tie, 5 < 7, 6 > 5, 6 < 7) = 1.5 / 4.
    assert rows[0]["p_x_higher"] == pytest.approx((1.0 + 1.5 / 4) / 2)


def test_a_claims_rule_text_and_verdict_come_from_the_same_threshold():
    c4 = next(s for s in claims.CLAIMS if s.id == "C4")
    assert ("energy saving of HRL vs DMPO >= 0.05" in c4.rule()
            and "energy saving of HRL vs HBP >= 0.085" in c4.rule())
    stricter = reproduce.dataclasses.replace(
        c4, checks=(reproduce.dataclasses.replace(c4.checks[0], threshold=0.07),) + c4.checks[1:])
    assert "HRL vs DMPO >= 0.07" in stricter.rule() and "0.05" not in stricter.rule()
    energy = {"hrl": 94.0, "dmpo": 100.0, "hbp": 200.0}          # savings: 0.06 vs DMPO, 0.53 vs HBP
    matrices = {a: {"energy_kwh": np.full((1, 4), e)} for a, e in energy.items()}
    judge = claims.Judge(matrices)
    assert claims.judge_claim(c4, judge).verdict == "holds"
    assert claims.judge_claim(stricter, judge).verdict == "does not hold"
    assert claims.judge_claim(stricter, judge).rule == stricter.rule()


def test_c8_names_the_agents_it_compares_and_judges_each():
    c8 = next(s for s in claims.CLAIMS if s.id == "C8")
    inside = {"violation_steps": 0.0, "avg_chiller_off_time_h": 5.0, "mean_power_kw": 50.0}
    outside = {"violation_steps": 9.0, "avg_chiller_off_time_h": 0.5, "mean_power_kw": 150.0}
    rows = {"hrl": inside, "dmpo": outside, "marl": outside, "hbp": {**outside, "mean_power_kw": 100.0}}
    matrices = {a: {m: np.full((1, 4), v) for m, v in r.items()} for a, r in rows.items()}
    claim = claims.judge_claim(c8, claims.Judge(matrices))
    assert claim.verdict == "holds" and "(compared with DMPO, MARL)" in claim.text
    assert claim.note == "DMPO: outside; MARL: outside; HRL: inside"
    assert "DMPO, MARL outside" in claim.rule and "<= 1" in claim.rule and ">= 2" in claim.rule
    rows["marl"] = inside
    matrices = {a: {m: np.full((1, 4), v) for m, v in r.items()} for a, r in rows.items()}
    assert claims.judge_claim(c8, claims.Judge(matrices)).verdict == "does not hold"


def test_a_quick_run_says_next_to_every_verdict_that_it_is_a_smoke_test(quick_run, capsys):
    text = (quick_run / "RESULTS.md").read_text()
    claim_lines = [row for row in text.splitlines() if re.match(r"\| C\d+:", row)]
    assert len(claim_lines) >= 8 and all(reports.SMOKE_TEST_MARK in row for row in claim_lines)
    assert "is a smoke test" in text
    console = (quick_run / "console.txt").read_text()
    verdict_lines = [row for row in console.splitlines() if re.match(r"\s+C\d+ ", row)]
    assert (len(verdict_lines) == len(claim_lines)
            and all(reports.SMOKE_TEST_MARK in row for row in verdict_lines))
    assert "smoke test" in console.split(verdict_lines[0])[0]


def test_the_default_and_paper_profiles_carry_no_smoke_test_mark_unless_their_budget_is_cut():
    assert reports.smoke_test_mark("default") == reports.smoke_test_mark("paper") == ""
    assert reports.smoke_test_mark("quick") == reports.SMOKE_TEST_MARK
    profile = lambda argv: reproduce.profile_of(reproduce.parse_args(argv))
    assert reports.smoke_test_mark("default", profile([])) == ""
    assert reports.smoke_test_mark("paper", profile(["--profile", "paper"])) == ""
    assert reports.smoke_test_mark("default", profile(["--steps", "300000"])) == ""        # more is fine
    assert reports.smoke_test_mark("default", profile(["--steps", "5000"])) == reports.SMOKE_TEST_MARK
    assert reports.smoke_test_mark("paper", profile(["--profile", "paper", "--train-seeds", "2"])) == ""
    reason = reports.smoke_test_reason("default", profile(["--steps", "5000"]))
    assert reason == ("this run trains on 5,000 env steps per main training, fewer than the default "
                      "profile's 200,000")
    judged = [{"id": "C1", "claim": "x", "rule": "r", "verdict": "holds", "conditions": [], "note": ""}]
    text = "\n".join(reports._claims_markdown(judged, "default", profile(["--steps", "5000"])))
    assert ("**This run trains on 5,000 env steps per main training, fewer than the default profile's "
            "200,000, a") in text
    assert reports.SMOKE_TEST_MARK in text
    assert not any(reports.SMOKE_TEST_MARK in row for row in reports._claims_markdown(judged, "paper"))
    assert any(reports.SMOKE_TEST_MARK in row for row in reports._claims_markdown(judged, "quick"))


def test_a_default_profile_run_cut_to_few_steps_is_marked_in_results_md(quick_run):
    results = reproduce.read_results(str(quick_run / "results.json"))
    timings = reproduce.read_json(str(quick_run / "timings.json"))
    as_default = dataclasses.replace(results, profile_name="default")      # as --steps 2304 would
    text = reports.results_markdown(as_default, timings)
    assert ("This run trains on 2,304 env steps per main training, fewer than the default profile's "
            "200,000") in text
    claim_lines = [row for row in text.splitlines() if re.match(r"\| C\d+:", row)]
    assert claim_lines and all(reports.SMOKE_TEST_MARK in row for row in claim_lines)


def test_a_saved_study_is_read_back_only_under_its_own_key(tmp_path, capsys):
    calls = []
    compute = lambda value: lambda: calls.append(value) or {"value": value, "missing": float("nan")}
    first = reproduce.cached_json(str(tmp_path), "study", {"seeds": [1]}, compute(1))
    again = reproduce.cached_json(str(tmp_path), "study", {"seeds": [1]}, compute(2))
    other = reproduce.cached_json(str(tmp_path), "study", {"seeds": [2]}, compute(3))
    assert calls == [1, 3] and again["value"] == first["value"] == 1 and other["value"] == 3
    assert np.isnan(first["missing"])                     # the read-back form: null read back as NaN
    path = next(p for p in tmp_path.glob("study_*.json") if '"value": 1' in p.read_text())
    path.write_text("{")
    assert reproduce.cached_json(str(tmp_path), "study", {"seeds": [1]}, compute(4))["value"] == 4
    assert f"saved study {path} cannot be used" in capsys.readouterr().out


def test_reward_folder_names_round_trip_and_numpy_floats_make_flags():
    name = lambda v: reproduce.Task(reward_changes=(("alpha_h", v),)).default_out()
    assert name(10.0) == "results_alpha_h10" and name(0.5) == "results_alpha_h0.5"
    assert name(10.0000001) != name(10.0)                # {v:g} gave both "alpha_h10"
    task = reproduce.Task(reward_changes=(("alpha_h", np.float64(10)),))
    assert task.flags() == ["--reward", "alpha_h=10.0"]  # np.float64's repr under NumPy 2 is np.float64(10.0)


def test_a_task_holds_its_reward_config_and_names_a_bad_change():
    task = reproduce.Task(n_desired=0, reward_changes=(("lambda_h", 3), ("alpha_h", np.float64(10))))
    assert task.reward is task.reward                     # built once, when the task is
    assert task.reward == sim.RewardConfig(n_desired=0, alpha_h=10.0, lambda_h=3.0)
    assert task.reward_changes == (("alpha_h", 10.0), ("lambda_h", 3.0))          # canonical order, floats
    assert list(dataclasses.asdict(task)) == ["plant_name", "chillers", "n_desired", "reward_changes"]
    assert pickle.loads(pickle.dumps(task)).reward == task.reward                # as a worker receives it
    for changes, words in (((("nosuch", 1.0),), "unknown RewardConfig field 'nosuch'"),
                           ((("alpha_h", "10"),), "RewardConfig.alpha_h must be a number, got '10'"),
                           ((("alpha_h", True),), "RewardConfig.alpha_h must be a number, got True"),
                           ((("alpha_h", -1.0),), "RewardConfig.alpha_h must be a finite number >= 0"),
                           ((("alpha_h", float("nan")),), "RewardConfig.alpha_h must be a finite number")):
        with pytest.raises(ValueError, match=re.escape(words)):
            reproduce.Task(reward_changes=changes)
    with pytest.raises(ValueError, match="RewardConfig.n_desired"):
        reproduce.Task(n_desired=-1)


def test_results_md_speaks_of_the_task_reward_and_fig11_skips_incomparable_folders(sibling_runs, capsys):
    realistic = sibling_runs["realistic"]
    text = (realistic / "RESULTS.md").read_text()
    assert "up to alpha_h = 10 a step" in text and "other weights the task's" in text
    assert "| overlap | swap every |" in text             # the periodic family of every overlap
    results = reproduce.read_results(str(realistic / "results.json"))
    root = sibling_runs["root"]
    odd = root / "results_odd_seeds"                       # another evaluation: skipped, and said so
    shutil.copytree(sibling_runs["ten"], odd, ignore=shutil.ignore_patterns("checkpoints"))
    data = dataclasses.replace(reproduce.read_results(str(odd / "results.json")), eval_seeds=[1, 2, 3])
    reproduce.write_results(str(odd / "results.json"), data)     # its checksum too: another run, not an edit
    twin = root / "results_twin"                           # a copy of a task already drawn: skipped
    shutil.copytree(sibling_runs["ten"], twin, ignore=shutil.ignore_patterns("checkpoints"))
    capsys.readouterr()
    try:
        tasks, lines = reproduce.sibling_tasks(str(realistic), results)
    finally:
        shutil.rmtree(odd), shutil.rmtree(twin)
    out = "\n".join(lines)
    assert sorted(t["name"] for t in tasks) == ["alpha_h10", "paper", "realistic_alpha_h10"]
    assert f"skipping {odd}: its eval_seeds differ" in out
    assert f"skipping {twin}: task alpha_h10 is already drawn" in out and "Fig. 11 / TASKS.md use:" in out
    first = tasks[0]["results"]                                    # a task where the search does not apply
    tasks[0]["results"] = dataclasses.replace(first, limits=dataclasses.replace(first.limits,
                                                                                best_found_kind="periodic"))
    table = reports.tasks_markdown(tasks)
    assert "best periodic: " in table and "best found: " in table and "best found / bound 0." in table


# ---------------------------------------------------------------------------
# Faults: files of someone else, files read back, pipes, flags
# ---------------------------------------------------------------------------
def test_an_out_holding_files_this_program_did_not_write_is_refused(tmp_path, capsys):
    """reproduce.py --quick --out docs rewrote a tracked docs/TASKS.md: a folder of someone else's files, with
    no marker of an earlier run, is refused before any work, unless --force."""
    docs = tmp_path / "docs"
    docs.mkdir()
    (docs / "TUTORIAL.md").write_text("mine")
    with pytest.raises(SystemExit) as stop:
        reproduce.main(["--quick", "--agents", "ddpg", "--out", str(docs)])
    assert ("holds files this program did not write ('TUTORIAL.md')" in str(stop.value)
            and "--force" in str(stop.value))
    assert sorted(p.name for p in docs.iterdir()) == ["TUTORIAL.md"]          # nothing written
    reproduce.check_out(str(docs), force=True)                               # --force writes into it anyway
    assert (docs / files.MARKER).exists() and (docs / "TUTORIAL.md").read_text() == "mine"
    link = tmp_path / "gone"
    link.symlink_to(tmp_path / "nowhere")
    with pytest.raises(SystemExit, match="is a broken symbolic link"):
        reproduce.check_out(str(link))
    notes = tmp_path / "notes"                  # a file of the name the program writes is not its file
    notes.mkdir()
    (notes / "RESULTS.md").write_text("my notes")
    with pytest.raises(SystemExit, match="it would write over 'RESULTS.md'"):
        reproduce.check_out(str(notes))
    assert (notes / "RESULTS.md").read_text() == "my notes" and not (notes / files.MARKER).exists()


def test_a_folder_where_a_result_file_goes_is_refused_before_any_work(copied_run):
    """A folder named results.json in --out: the run trained, evaluated and drew, then failed to write."""
    (copied_run / "results.json").unlink()
    (copied_run / "results.json").mkdir()
    in_the_way = r"holds a folder where this program writes a file \('results\.json'\)"
    with pytest.raises(SystemExit, match=in_the_way):
        reproduce.check_out(str(copied_run))


def test_a_command_started_with_a_closed_stdout_or_stderr_does_its_work(tmp_path):
    """`bench.py >&-` and `hvac_hrl.py ... 2>&-` died at their first print or progress bar (sys.stdout or
    sys.stderr is None), before any work was saved."""
    one = tmp_path / "one"
    commands = {f"{sys.executable} bench.py --only env_single --repeats 1 >&-": "Traceback",
                f"{sys.executable} hvac_hrl.py --agent ddpg --profile quick --steps 144 --envs 1 "
                f"--eval-seeds 1 --out {one} 2>&-": ""}
    for command, absent in commands.items():
        done = subprocess.run(["bash", "-c", command], cwd=ROOT, capture_output=True, text=True, timeout=300)
        assert done.returncode == 0 and (not absent or absent not in done.stderr), (command, done)
    assert list(one.glob("ddpg_main_seed0_*.npz"))               # the training was saved


@pytest.fixture
def copied_run(quick_run, tmp_path):
    out = tmp_path / "run"
    shutil.copytree(quick_run, out)
    return out


def _one(folder, pattern):
    """The one file of ``pattern``; "<agent>_main_*" in it: the quick profile's main training of that agent
    (_main), not its snapshot's."""
    for agent in registry.learned_agents("main"):
        if f"{agent}_main_*" in pattern:
            pattern = pattern.replace(f"{agent}_main_*", _main(agent).key + "*")
    [path] = sorted(folder.glob(pattern))
    return path


def _main(agent: str = "dmpo"):
    """The quick profile's main training of ``agent``, seed 0 (its files, not its snapshot's, are edited by
    the faults below)."""
    return next(r for r in reproduce.plan_runs(reproduce.profile_of(reproduce.parse_args(["--quick"])))
                if r.agent == agent and r.part == "main" and r.seed == 0)


def _resign_npz(path, change):
    arrays = files.read_npz(str(path))
    key = str(arrays.pop(files.NPZ_KEY))
    arrays.pop(files.NPZ_CHECKSUM)
    files.save_keyed_npz(str(path), key, change(arrays) or arrays)


def _edit_npz(path, change):                 # an edit that leaves the checksum as it was
    arrays = files.read_npz(str(path))
    np.savez(str(path), **(change(arrays) or arrays))


def _edit_json(path, change):
    data = json.loads(path.read_text())
    path.write_text(json.dumps(change(data) or data))


def _scaled(arrays, name, factor):
    arrays[name] = arrays[name] * factor


CHECKPOINT_FAULTS = {
    "a DDPG checkpoint over DMPO's": ("written for another key", lambda c: shutil.copy(
        _one(c, "ddpg_main_*.npz"), _one(c, "dmpo_main_*.npz"))),
    "DMPO's weights times 10": ("checksum", lambda c: _edit_npz(
        _one(c, "dmpo_main_*.npz"), lambda a: _scaled(a, "flat/policy.W0", 10.0))),
    "a log that is a JSON list": ("not a keyed file",
                                  lambda c: _one(c, "dmpo_main_*_log.json").write_text("[1, 2]")),
    "a log with one extra return": ("checksum", lambda c: _edit_json(
        _one(c, "dmpo_main_*_log.json"), lambda d: d["episode_return"].append(1.0))),
    "a log whose return is 1e9": ("checksum", lambda c: _edit_json(
        _one(c, "dmpo_main_*_log.json"), lambda d: d["episode_return"].__setitem__(0, 1e9))),
    "wall_time_s a string": ("checksum", lambda c: _edit_json(
        _one(c, "dmpo_main_*_log.json"), lambda d: d.__setitem__("wall_time_s", "long"))),
}


@pytest.mark.parametrize("fault", CHECKPOINT_FAULTS)
def test_a_checkpoint_or_log_that_is_not_this_runs_is_reported_and_trained_again(copied_run, capsys, fault):
    words, corrupt = CHECKPOINT_FAULTS[fault]
    corrupt(copied_run / "checkpoints")
    run = next(r for r in reproduce.plan_runs(reproduce.profile_of(reproduce.parse_args(["--quick"])))
               if r.agent == "dmpo" and r.part == "main")
    assert not reproduce.is_trained(run, str(copied_run / "checkpoints"))
    out = capsys.readouterr().out
    assert out.count("\n") == 1 and out.startswith("warning: training ") and words in out, out
    assert f"(or its log {run.key}_log.json)" in out


def test_a_folder_where_a_checkpoint_belongs_stops_the_run_before_any_work(copied_run):
    path = _one(copied_run / "checkpoints", "dmpo_main_*.npz")
    path.unlink()
    path.mkdir()
    run = next(r for r in reproduce.plan_runs(reproduce.profile_of(reproduce.parse_args(["--quick"])))
               if r.agent == "dmpo" and r.part == "main")
    with pytest.raises(SystemExit, match="is a folder where this run writes a file"):
        reproduce.is_trained(run, str(copied_run / "checkpoints"))


EVALUATION_FAULTS = {
    "HBP's evaluation over DMPO's": ("written for another key", lambda e: shutil.copy(
        _one(e, "hbp_*.npz"), _one(e, "dmpo_main_*.npz"))),
    "NaN episodes": ("checksum", lambda e: _edit_npz(
        _one(e, "dmpo_main_*.npz"), lambda a: _scaled(a, "episodes/task_return", np.nan))),
    "its seeds edited": ("checksum", lambda e: _edit_npz(
        _one(e, "dmpo_main_*.npz"), lambda a: a.__setitem__("seeds", np.array([1, 2, 3])))),
    "arrays cut to one episode (signed)": ("wrong structure", lambda e: _resign_npz(
        _one(e, "dmpo_main_*.npz"), lambda a: {k: v[:1] for k, v in a.items()})),
    "a metric missing (signed)": ("wrong structure", lambda e: _resign_npz(
        _one(e, "dmpo_main_*.npz"), lambda a: (a.pop("episodes/energy_kwh"), None)[1])),
    "NaN episodes (signed)": ("wrong structure", lambda e: _resign_npz(
        _one(e, "dmpo_main_*.npz"), lambda a: _scaled(a, "episodes/task_return", np.nan))),
}


@pytest.mark.parametrize("fault", EVALUATION_FAULTS)
def test_an_evaluation_that_is_not_this_runs_is_reported_not_used(copied_run, capsys, fault):
    words, corrupt = EVALUATION_FAULTS[fault]
    corrupt(copied_run / "eval")
    args = reproduce.parse_args(["--quick"])
    runs = [r for r in reproduce.plan_runs(reproduce.profile_of(args))
            if r.agent == "dmpo" and r.part == "main"]
    with pytest.raises(SystemExit, match="missing or unusable"):            # load_only: nothing recomputed
        reproduce.evaluate_all(runs, args.task, str(copied_run / "checkpoints"), str(copied_run / "eval"),
                               reproduce._eval_seeds(reproduce.profile_of(args)), load_only=True)
    out = capsys.readouterr().out
    assert out.startswith("warning: saved evaluation ") and words in out, out


STUDY_FAULTS = {
    "bounds of NaN": ("bounds", "checksum",
                      lambda d: d.__setitem__("bounds_kwh", [None] * len(d["bounds_kwh"]))),
    "one bound (signed)": ("bounds", "wrong structure", "[1.0]"),
    "bounds as a string (signed)": ("bounds", "wrong structure", '"many"'),
    "reward studies {}": ("reward_studies", "another key", lambda d: d.clear()),
    "swap rows of strings (signed)": ("reward_studies", "wrong structure", "swap"),
}


@pytest.mark.parametrize("fault", STUDY_FAULTS)
def test_a_saved_study_that_is_not_this_runs_is_reported_and_recomputed(copied_run, capsys, fault):
    name, words, change = STUDY_FAULTS[fault]
    path = _one(copied_run / "eval", f"{name}_*.json")
    body = json.loads(path.read_text())
    if callable(change):
        change(body)
        path.write_text(json.dumps(body))
    else:                                    # re-signed under its own key: the structure check must catch it
        content = {k: v for k, v in body.items() if k not in (files.KEY_FIELD, files.CHECKSUM_FIELD)}
        if name == "bounds":
            content["bounds_kwh"] = json.loads(change)
        else:
            content["swap"] = [{"swap_every_min": "x"}]
        files.write_keyed_json(str(path), body[files.KEY_FIELD], content)
    args = reproduce.parse_args(["--quick"])
    seeds = reproduce._eval_seeds(reproduce.profile_of(args))
    payload = {"seeds": seeds, "sim": args.task.configs(), "code": reproduce.LOADED_CODE["studies"]}
    check = (lambda b: reproduce.check_bounds(b, seeds)) if name == "bounds" else reproduce.check_studies
    if name == "reward_studies":
        payload["grid"] = "quick"
    recomputed = []
    fresh = {"bounds_kwh": [2000.0] * len(seeds)} if name == "bounds" else json.loads(
        (copied_run / "results.json").read_text())["reward_studies"]
    value = reproduce.cached_json(str(copied_run / "eval"), name, payload,
                                  lambda: recomputed.append(1) or fresh, check)
    out = capsys.readouterr().out
    assert recomputed and out.startswith("warning: saved study ") and words in out, out
    check(value)


def _first_line_then_close(command, cwd):
    """Run ``command``, read at most one line of its stdout, close the pipe (as ``| head -1`` does)."""
    process = subprocess.Popen(command, cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    process.stdout.readline()
    process.stdout.close()
    err = process.stderr.read().decode()
    return process.wait(timeout=300), err


def test_a_closed_stdout_loses_no_result_and_ends_every_command_quietly(quick_run, tmp_path):
    """`reproduce.py --quick | head -1` trained, evaluated and drew, then died of BrokenPipeError before
    writing results.json; hvac_hrl.py, baselines.py and bench.py died the same way."""
    out = tmp_path / "run"
    shutil.copytree(quick_run / "eval", out / "eval")       # the same task's bounds and studies, and its
    shutil.copytree(quick_run / "checkpoints", out / "checkpoints",    # trainings but one, which then trains
                    ignore=shutil.ignore_patterns("ddpg_limited_*"))   # after the pipe has closed
    status, err = _first_line_then_close([sys.executable, "reproduce.py", "--quick", "--agents", "ddpg",
                                          "--out", str(out), "--jobs", "1"], ROOT)
    assert status == files.SIGPIPE_STATUS and "Traceback" not in err and "BrokenPipe" not in err, err
    for name in ("results.json", "timings.json", "RESULTS.md", "TASKS.md", "fig11_across_tasks.png"):
        assert (out / name).exists(), name
    assert list((out / "checkpoints").glob("ddpg_limited_*.npz"))        # trained with its stdout closed
    for command in (["hvac_hrl.py", "--agent", "ddpg", "--profile", "quick", "--steps", "144", "--envs", "1",
                     "--eval-seeds", "1", "--out", str(tmp_path / "one")],
                    ["baselines.py", "--seeds", "1"], ["bench.py", "--only", "env_single", "--repeats", "1"],
                    ["reproduce.py", "--only", "fig1", "--out", str(out)]):
        status, err = _first_line_then_close([sys.executable] + command, ROOT)
        assert (status in (0, files.SIGPIPE_STATUS) and "Traceback" not in err
                and "Exception" not in err), (command, err)
    assert list((tmp_path / "one").glob("ddpg_main_seed0_*.npz"))               # the training was saved


@pytest.mark.parametrize("argv, words", [
    (["--agents", "hrl", "--agents", "dmpo"], "--agents is given twice"),
    (["--quick", "--quick"], "--quick is given twice"),
    (["--train-run", ""], "--train-run takes the name of one training"),
    (["--train-seeds", "1001"], "--train-seeds must be in 1..1,000"),
    (["--eval-seeds", "100000000000"], "--eval-seeds must be in 1..10,000"),
    (["--chillers", "40"], "--chillers must be in 1..6"),
])
def test_repeated_empty_or_huge_flags_are_refused(capsys, argv, words):
    with pytest.raises(SystemExit) as stop:
        reproduce.parse_args(argv)
    assert stop.value.code == 2 and words in capsys.readouterr().err


def test_your_own_controller_gets_its_row_beside_ours(feedback_controller_run):
    """--controller MODULE:FACTORY: evaluated on the run's seeds, its row in results.json, RESULTS.md and
    TASKS.md, its place in the probabilities of improvement, drawn in Figs. 9 and 11 (conftest's
    feedback_controller_run, read here)."""
    run = feedback_controller_run
    name = "controller_tiny_controllers_feedback"
    results = json.loads((run / "results.json").read_text())
    assert results["controllers"] == {name: "tiny_controllers:feedback"}
    for part in reproduce.PARTS:
        assert set(results["summary"][part][name]) >= {"energy_kwh", "task_return", "violation_steps"}
    assert {r["y"] for r in results["return_improvements"] if r["x"] == name} == {"hrl", "marl", "dmpo"}
    assert {r["y"] for r in results["improvements"] if r["x"] == name} == {"hrl", "marl", "dmpo", "hbp"}
    assert "| tiny_controllers:feedback |" in (run / "RESULTS.md").read_text()
    assert "tiny_controllers:feedback" in (run / "TASKS.md").read_text()
    assert (run / "fig9_tradeoff.png").exists() and (run / "fig11_across_tasks.png").exists()


def test_a_controller_is_evaluated_by_every_run_and_one_that_fails_late_is_named(quick_run, tmp_path,
                                                                                 monkeypatch, capsys):
    """A controller's actions can depend on more than its source (SB3's model file): a saved evaluation keyed
    by the source gave the first run's numbers for a changed controller. And one that passes the one-step
    check, then returns NaN, ended the run in a traceback."""
    run = tmp_path / "run"
    shutil.copytree(quick_run, run, ignore=shutil.ignore_patterns("fig*.png"))
    monkeypatch.syspath_prepend(os.path.join(ROOT, "tests"))
    name = "controller_tiny_controllers_from_environment"
    energies = []
    for setpoint in ("-1", "1"):
        monkeypatch.setenv("TINY_SETPOINT", setpoint)
        monkeypatch.setattr(registry, "REGISTRY", dict(registry.REGISTRY))
        monkeypatch.setattr(reproduce, "EXTERNAL", {})
        with drawing_only("fig1"):
            reproduce.main(["--quick", "--controller", "tiny_controllers:from_environment",
                            "--out", str(run)])
        energies.append(json.loads((run / "results.json").read_text())["summary"]["main"][name]["energy_kwh"])
    assert energies[0] != energies[1]
    monkeypatch.setattr(registry, "REGISTRY", dict(registry.REGISTRY))
    monkeypatch.setattr(reproduce, "EXTERNAL", {})
    monkeypatch.setattr(reproduce, "FAILED", {})
    capsys.readouterr()
    with drawing_only("fig1"):
        status = reproduce.main(["--quick", "--controller", "tiny_controllers:late_nan", "--out", str(run)])
    assert status == 1
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert ("--controller tiny_controllers:late_nan failed on scenario seed 10000 at step 6" in last
            and "finite" in last), last


@pytest.mark.parametrize("controller, words", [
    ("tiny_controllers:wrong_shape", "its actions must be 4 finite numbers (enable flags then setpoints, "
                                     "sim.encode_action), got shape (3,)"),
    ("tiny_controllers:nan_at_once", "finite numbers (enable flags then setpoints, sim.encode_action), got "
                                     "[nan, nan, nan, nan] on the first step"),   # not "got shape (4,)"
    ("tiny_controllers:nothing", "has no callable 'nothing'"),
    ("no_such_module:make", "cannot import 'no_such_module'"),
    ("tiny_controllers", "takes MODULE:FACTORY"),
])
def test_a_bad_controller_exits_2_before_any_work(monkeypatch, capsys, controller, words):
    monkeypatch.syspath_prepend(os.path.join(ROOT, "tests"))
    monkeypatch.setattr(registry, "REGISTRY", dict(registry.REGISTRY))
    with pytest.raises(SystemExit) as stop:
        reproduce.parse_args(["--quick", "--controller", controller])
    assert stop.value.code == 2 and words in capsys.readouterr().err


# ---------------------------------------------------------------------------
# Validation scenarios (--validation): seeds no reported table uses, in files of their own
# ---------------------------------------------------------------------------
# DMPO alone on the quick profile's one training seed and three evaluation seeds: a part of the quick run
SMALL = ["--quick", "--agents", "dmpo", "--jobs", "1"]
# quick_run's files that are SMALL's own: DMPO's trainings (main, limited, the main one's snapshot) and their
# evaluations, the fixed agents' evaluations, the energy bounds and the reward studies; in each folder the
# marker of a folder this program wrote
SMALLS_FILES = {".": [files.MARKER], "checkpoints": [files.MARKER, "dmpo_*"],
                "eval": [files.MARKER, "dmpo_*", "bounds_*", "reward_studies_*",
                         *(f"{a}_*" for a in registry.fixed_agents())]}


@pytest.fixture(scope="module")
def validation_runs(quick_run, tmp_path_factory):
    """An evaluation run, then a --validation run in a folder holding a copy of its checkpoints and eval/.
    The evaluation run is SMALL in a folder given quick_run's files of SMALL (SMALLS_FILES): it finds every
    training, evaluation and study saved, as a second run of the same command does (what it would compute is
    quick_run's, the same keys); the --validation run computes its own."""
    root = tmp_path_factory.mktemp("validation")
    evaluation, validation = root / "results", root / "validation"
    for saved, patterns in SMALLS_FILES.items():
        (evaluation / saved).mkdir(parents=True, exist_ok=True)
        for pattern in patterns:
            for path in (quick_run / saved).glob(pattern):
                shutil.copy(path, evaluation / saved / path.name)
    with drawing_only("fig1", "fig4"):
        with pytest.MonkeyPatch.context() as patch:      # the evaluation run finds it all: computes nothing
            for stage in ("energy_bounds", "reward_studies"):
                patch.setattr(reproduce, stage, lambda *a, **k: pytest.fail("recomputed a saved study"))
            patch.setattr(reproduce.baselines, "evaluate", lambda *a, **k: pytest.fail("re-evaluated"))
            reproduce.main(SMALL + ["--out", str(evaluation)])
        assert json.loads((evaluation / "timings.json").read_text())["trained_this_run"] == {}
        for saved in ("checkpoints", "eval"):
            shutil.copytree(evaluation / saved, validation / saved)
        copied = {p.name for p in (validation / "eval").iterdir()}
        reproduce.main(SMALL + ["--validation", "--out", str(validation)])
    return {"evaluation": evaluation, "validation": validation, "copied": copied}


def test_a_validation_run_evaluates_on_the_validation_seeds_into_its_own_files(validation_runs):
    evaluation, validation = validation_runs["evaluation"], validation_runs["validation"]
    results = reproduce.read_results(str(validation / "results.json"))
    assert results.validation is True and results.eval_seeds == [20_000, 20_001, 20_002]
    assert reproduce.read_results(str(evaluation / "results.json")).eval_seeds == [10_000, 10_001, 10_002]
    assert json.loads((validation / "timings.json").read_text())["trained_this_run"] == {}   # same trainings
    # every evaluation, bound and study computed again, none of the evaluation run's read
    new = {p.name for p in (validation / "eval").iterdir()} - validation_runs["copied"]
    fixed = registry.fixed_agents()
    assert {name.split("_")[0] for name in new} >= {"dmpo", "bounds", "reward", *fixed}
    assert len(new) == len({name for name in validation_runs["copied"] if not name.startswith(".")})
    report = (validation / "RESULTS.md").read_text()
    assert report.startswith("# Results on validation scenarios, not for reporting")
    assert "**validation** scenario seeds (20000..20002: validation scenarios, not for reporting)" in report
    report = (evaluation / "RESULTS.md").read_text()
    assert "not for reporting" not in report and "held-out scenario seeds (10000..)" in report


def test_validation_and_evaluation_results_are_never_mixed_in_one_folder(validation_runs, capsys,
                                                                         monkeypatch):
    monkeypatch.setattr(reproduce, "train_all", lambda *a, **k: pytest.fail("trained"))
    for folder, flags, words in ((validation_runs["validation"], [], "holds a --validation run's"),
                                 (validation_runs["evaluation"], ["--validation"],
                                  "holds an evaluation run's")):
        with pytest.raises(SystemExit, match=words):
            reproduce.main(SMALL + flags + ["--out", str(folder)])
    # --only draws a validation folder from its validation evaluations, computing nothing
    monkeypatch.setattr(reproduce.baselines, "evaluate", lambda *a, **k: pytest.fail("evaluated"))
    reproduce.main(["--only", "fig4", "--out", str(validation_runs["validation"])])
    assert "redrew" in capsys.readouterr().out
    assert reproduce.parse_args(["--validation"]).out == "validation"
    assert (reproduce.parse_args(["--validation", "--plant", "realistic", "--reward", "alpha_h=10"]).out
            == "validation_realistic_alpha_h10")


def test_results_whose_seeds_are_not_those_of_their_kind_are_refused(validation_runs, tmp_path):
    results = reproduce.read_results(str(validation_runs["validation"] / "results.json"))
    path = str(tmp_path / "results.json")
    called = dataclasses.replace(results, validation=False)          # validation seeds, called evaluation
    reproduce.write_results(path, called)
    with pytest.raises(files.StaleFile, match=r"eval_seeds of a reported run must not be validation seeds "
                                              r"\(20,000..29,999\)"):
        reproduce.read_results(path)
    evaluation = reproduce.read_results(str(validation_runs["evaluation"] / "results.json"))
    called = dataclasses.replace(evaluation, validation=True)        # evaluation seeds, called validation
    reproduce.write_results(path, called)
    with pytest.raises(files.StaleFile, match="eval_seeds of a validation run must be validation seeds"):
        reproduce.read_results(path)
