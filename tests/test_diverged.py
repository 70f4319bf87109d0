"""A training whose learner diverges (agents.NonFiniteError) is a result, not a crash (issue 36: 1M-step
trainings of `hrl_goals12_updates4` did): reproduce.py records it beside the checkpoints under the training's
key, never trains it again, leaves it out of every table at its full budget, keeps its earlier snapshots in
the budget curves and says so in results.json, RESULTS.md and its printed summary."""
import dataclasses
import json
import os
import shutil

import pytest

import agents
import figures
import files
import hvac_hrl
import registry
import reports
import reproduce

ERROR = "learner 'dmpo': q_mean is inf at learner step 7"
SNAPSHOT = registry.PROFILES["quick"].snapshots[0]          # 1,152 env steps: the first of its two rounds


def _diverging_train(real_train):
    """hvac_hrl.train, but its learner 'diverges' in the round after its snapshot is saved."""
    def train(*args, on_episode=None, on_snapshot=None, **kwargs):
        saved = []

        def snapshot(steps, controller, log):
            on_snapshot(steps, controller, log)
            saved.append(steps)

        def episode(done):
            if saved:
                raise agents.NonFiniteError(ERROR)
            on_episode(done)
        return real_train(*args, on_episode=episode, on_snapshot=snapshot, **kwargs)
    return train


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """DMPO on the quick profile, two training seeds: seed 0's main training diverges after its snapshot,
    every other training finishes (each a --train-run, in this process); then the gathering run."""
    out = str(tmp_path_factory.mktemp("diverged") / "out")
    argv = ["--quick", "--agents", "dmpo", "--train-seeds", "2", "--eval-seeds", "2", "--out", out]
    args = reproduce.parse_args(argv)
    runs = reproduce.plan_runs(reproduce.profile_of(args), args.task, args.agents)
    diverging = next(r for r in runs if r.part == "main" and r.seed == 0)
    patch = pytest.MonkeyPatch()
    patch.setattr(hvac_hrl, "train", _diverging_train(hvac_hrl.train))
    assert reproduce.main(argv + ["--train-run", diverging.key]) == 0
    patch.undo()
    for other in runs:
        if other is not diverging:
            assert reproduce.main(argv + ["--train-run", other.key]) == 0
    assert reproduce.main(argv + ["--jobs", "1"]) == 0
    return argv, out, runs, diverging


def test_the_diverged_training_is_recorded_under_its_key_and_never_trained_again(run, capsys):
    argv, out, runs, diverging = run
    checkpoints = os.path.join(out, "checkpoints")
    record = reproduce.read_diverged(diverging, checkpoints)
    assert record["error"] == ERROR and record["seed"] == 0 and record["part"] == "main"
    assert record["env_steps_done"] == SNAPSHOT                    # the rounds done: the first
    assert not reproduce.is_trained(diverging, checkpoints)
    assert reproduce.to_train(runs, checkpoints) == []             # nothing to train, the snapshot saved
    assert reproduce.main(argv + ["--train-run", diverging.key]) == 0
    assert "diverged in an earlier run" in capsys.readouterr().out
    # a record of another key (another training's name) is not taken for this one
    other = next(r for r in runs if r.part == "main" and r.seed == 1)
    assert reproduce.read_diverged(other, checkpoints) is None
    borrowed = reproduce.diverged_file(checkpoints, other.key)
    os.link(reproduce.diverged_file(checkpoints, diverging.key), borrowed)
    try:
        assert reproduce.read_diverged(other, checkpoints) is None
        assert "cannot be used" in capsys.readouterr().out
    finally:
        os.remove(borrowed)


def test_the_run_reports_it_and_tables_the_seeds_that_finished(run):
    _, out, _, _ = run
    results = reproduce.read_results(os.path.join(out, "results.json"))
    (record,) = results.diverged
    assert record["agent"] == "dmpo" and record["env_steps_done"] == SNAPSHOT
    assert len(results.per_seed("dmpo")) == 1                    # seed 1 only
    assert len(results.per_seed("dmpo", "limited")) == 2         # its limited part finished
    points = results.budget["dmpo"]
    assert len(points[str(SNAPSHOT)]["per_seed"]) == 2          # both seeds got to the snapshot
    assert len(points[str(2 * SNAPSHOT)]["per_seed"]) == 1      # one to the end
    text = open(os.path.join(out, "RESULTS.md")).read()
    assert "## Trainings that diverged" in text and ERROR in text and "(1 of 2 seeds)" in text
    # Figs. 14 and 15 say so in the legend
    assert [words for _, _, words in figures._budget_agents(results)] == ["2 seeds, 1 to the end"]


def test_a_tampered_record_in_results_json_is_refused(run):
    _, out, _, _ = run
    results = json.loads(open(os.path.join(out, "results.json")).read())
    results["diverged"][0]["env_steps_done"] = -1
    with pytest.raises(ValueError, match="env_steps_done"):
        reproduce.check_results(results)
    del results["diverged"][0]["error"]
    with pytest.raises(ValueError, match="record has"):
        reproduce.check_results(results)


def test_only_redraws_a_run_with_a_diverged_training(run, capsys):
    _, out, _, _ = run
    assert reproduce.main(["--only", "fig3,fig15", "--out", out]) == 0
    assert "redrew" in capsys.readouterr().out


def test_a_record_that_is_not_one_is_reported_and_the_training_retrained(tmp_path, capsys):
    args = reproduce.parse_args(["--quick", "--agents", "dmpo", "--out", str(tmp_path)])
    main = next(r for r in reproduce.plan_runs(reproduce.profile_of(args), args.task, args.agents)
                if r.part == "main")
    files.write_keyed_json(reproduce.diverged_file(str(tmp_path), main.key), main.key, {"agent": "dmpo"})
    assert reproduce.read_diverged(main, str(tmp_path)) is None
    assert "cannot be used" in capsys.readouterr().out
    assert main in reproduce.to_train([main], str(tmp_path))


def test_only_draws_the_trainings_results_json_names_whatever_the_record_says_now(run, tmp_path, capsys):
    # --only redraws what results.json was built from: a record edited since (so unusable) does not make
    # it take the diverged training for a finished one and stop at its missing log
    _, out, _, diverging = run
    copy = tmp_path / "out"
    shutil.copytree(out, copy, ignore=shutil.ignore_patterns("fig*.png"))
    record = reproduce.diverged_file(str(copy / "checkpoints"), diverging.key)
    edited = json.loads(open(record).read())
    edited["env_steps_done"] = 0
    with open(record, "w", encoding="utf-8") as f:
        json.dump(edited, f)                                   # its checksum no longer matches
    capsys.readouterr()
    assert reproduce.main(["--only", "fig3,fig15", "--out", str(copy)]) == 0
    printed = capsys.readouterr().out
    assert "redrew" in printed and "cannot be used" not in printed


def test_a_diverged_training_retrains_only_its_missing_snapshots_it_got_past(tmp_path):
    args = reproduce.parse_args(["--quick", "--agents", "dmpo", "--out", str(tmp_path)])
    main = next(r for r in reproduce.plan_runs(reproduce.profile_of(args), args.task, args.agents)
                if r.part == "main")
    (snapshot,) = reproduce.snapshot_runs([main])
    folder = str(tmp_path)
    reproduce.save_diverged(main, folder, SNAPSHOT, 1.0, ERROR)       # diverged after its snapshot's round
    assert reproduce.to_train([main], folder) == [snapshot]           # the snapshot (missing) was reached
    reproduce.save_diverged(main, folder, SNAPSHOT - 1, 1.0, ERROR)   # ... before it
    assert reproduce.to_train([main], folder) == []


# ---------------------------------------------------------------------------
# Every main training of an agent diverged: what the claims, RESULTS.md and Figs. 14-15 say of it
# ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def all_diverged(run, tmp_path_factory):
    """``run`` gathered again with seed 1's main training diverged too (its record saved after its snapshot,
    its checkpoint gone): no main training of DMPO finished, the snapshots of both did. Returns (its
    folder, its read-back results)."""
    argv, out, runs, _ = run
    copy = tmp_path_factory.mktemp("all_diverged") / "out"
    shutil.copytree(out, copy, ignore=shutil.ignore_patterns("fig*.png"))
    checkpoints = str(copy / "checkpoints")
    other = next(r for r in runs if r.part == "main" and r.seed == 1)
    for path in registry.training_files(checkpoints, other.key):
        os.remove(path)
    reproduce.save_diverged(other, checkpoints, SNAPSHOT, 1.0, ERROR)
    at = argv.index("--out")
    assert reproduce.main(argv[:at] + ["--out", str(copy), "--jobs", "1"]) == 0
    return copy, reproduce.read_results(str(copy / "results.json"))


def test_claims_about_an_agent_whose_every_training_diverged_say_it_diverged(all_diverged):
    _, results = all_diverged
    assert not results.has("dmpo") and len(results.diverged) == 2
    c1 = next(c for c in results.claims if c["id"] == "C1")            # HRL against DMPO
    assert c1["verdict"] == "not judged"
    assert c1["note"] == "diverged in every training of this run: DMPO; not trained in this run: HRL"
    at_snapshot = next(c for c in results.claims_at(SNAPSHOT) if c["id"] == "C1")
    assert at_snapshot["note"] == "not trained in this run: HRL"         # DMPO's snapshots judged there
    assert reproduce.diverged_agents([], results.diverged) == {"main": {"dmpo"}, "limited": set()}


def test_results_md_says_the_last_budget_column_is_a_snapshot_when_no_main_training_finished(all_diverged):
    folder, results = all_diverged
    assert results.judged_budgets() == [SNAPSHOT]                      # no full-budget column
    text = (folder / "RESULTS.md").read_text(encoding="utf-8")
    section = text.split("## The claims at each budget")[1].split("\n## ")[0]
    assert (f"the last ({SNAPSHOT:,}) a snapshot's, not the full training's "
            f"{registry.PROFILES['quick'].steps:,}: no main training finished") in section
    assert "the last the full training's" not in section


def test_figs14_15_say_no_seed_reached_the_end_when_every_one_diverged(all_diverged):
    _, results = all_diverged
    assert [words for _, _, words in figures._budget_agents(results)] == ["2 seeds, none to the end"]


def test_the_budget_claims_table_each_pair_judged_at_any_budget(run):
    # a pair whose agent diverged before the full budget is judged at the budgets it reached: its row is
    # kept, "not judged" at the full budget, not dropped with it
    _, out, _, _ = run
    results = reproduce.read_results(os.path.join(out, "results.json"))
    full = str(registry.PROFILES["quick"].steps)
    early = {"x": "dmpo", "y": "hbp", "metric": "task_return", "p_x_higher": 0.5, "ci_low": 0.25,
             "ci_high": 0.75}
    judged = dict(results.budget_claims, **{str(SNAPSHOT): dict(results.budget_claims[str(SNAPSHOT)],
                                                                 return_improvements=[early])})
    assert results.return_improvements_at(int(full)) == []                # DMPO alone: no pair at the end
    text = "\n".join(reports._budget_claims_markdown(dataclasses.replace(results, budget_claims=judged)))
    assert "| P(DMPO > HBP) | 0.50 [0.25, 0.75] | not judged |" in text


def test_a_training_that_diverged_is_not_counted_as_trained(tmp_path, monkeypatch, capsys):
    # what RESULTS.md's "it trained N of the M trainings" counts: M those that finished
    args = reproduce.parse_args(["--quick", "--agents", "dmpo", "--out", str(tmp_path)])
    main = next(r for r in reproduce.plan_runs(reproduce.profile_of(args), args.task, args.agents)
                if r.part == "main")
    monkeypatch.setattr(reproduce, "_train_worker", lambda run, folder, progress: (run.key, 2.0, ERROR))
    assert reproduce.train_one(main, str(tmp_path)) == {}
    assert f"diverged: {main.key} after 2 s ({ERROR})" in capsys.readouterr().out
    monkeypatch.setattr(reproduce, "_train_worker", lambda run, folder, progress: (run.key, 2.0, None))
    assert reproduce.train_one(main, str(tmp_path)) == {main.key: 2.0}
    assert f"trained {main.key} in 2 s" in capsys.readouterr().out
