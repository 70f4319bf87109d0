"""reproduce.py end to end on its --quick profile: every figure, results.json, RESULTS.md, resume, --only."""
import json
import os

import matplotlib.pyplot as plt
import numpy as np
import pytest

import reproduce

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("quick")
    reproduce.main(["--quick", "--out", str(out), "--jobs", "1"])
    return out


def test_quick_run_draws_every_figure_as_a_valid_png(quick_run):
    for fig in reproduce.FIGURES:
        paths = list(quick_run.glob(f"{fig}_*.png"))
        assert len(paths) == 1, fig
        assert paths[0].read_bytes()[:8] == PNG_MAGIC
        image = plt.imread(paths[0])
        assert image.shape[0] > 300 and image.shape[1] > 400
        assert image[..., :3].std() > 0.01            # not a blank canvas


def test_results_json_has_every_agent_and_metric(quick_run):
    results = json.loads((quick_run / "results.json").read_text())
    expected = {"energy_kwh", "mean_power_kw", "violation_steps", "violation_degree_hours", "chiller_starts",
                "handovers", "avg_chiller_off_time_h", "short_cycles", "zero_chiller_steps", "wrong_count_steps",
                "task_return", "return_balance", "return_onoff", "return_power", "return_temperature"}
    assert set(results["summary"]["main"]["hrl"]) == expected
    for part in ("main", "limited"):
        assert set(results["summary"][part]) == set(reproduce.ORDER)
        for agent, values in results["summary"][part].items():
            assert set(values) == set(results["summary"]["main"]["hbp"]), agent
            for metric, stats in values.items():
                assert set(stats) == {"mean", "ci_low", "ci_high"}
                if np.isfinite(stats["mean"]):
                    assert stats["ci_low"] <= stats["mean"] + 1e-9 <= stats["ci_high"] + 2e-9, (agent, metric)
    assert {"python", "numpy", "matplotlib", "tqdm"} <= set(results["versions"])
    assert {"train", "evaluate", "figures", "total"} <= set(results["wall_time_s"])
    assert [c["id"] for c in results["claims"]] == [f"C{i}" for i in range(1, 9)]
    diagnostic = results["reward_diagnostic"]
    assert [row["swap_every_min"] for row in diagnostic] == [5 * k for k in reproduce.SWAP_PERIODS]
    assert diagnostic[0]["chiller_starts"] == 143 and diagnostic[-1]["chiller_starts"] == 0


def test_results_md_has_a_verdict_and_a_rule_for_each_claim(quick_run):
    text = (quick_run / "RESULTS.md").read_text()
    for i in range(1, 9):
        line = next(l for l in text.splitlines() if l.startswith(f"| C{i}:"))
        assert "**holds**" in line or "**does not hold**" in line
        assert line.count("|") >= 5
    for label in reproduce.LABELS.values():
        assert f"| {label} |" in text
    assert "## What the task reward prefers" in text and "| 5 min |" in text and "| never |" in text


def test_a_second_run_retrains_nothing(quick_run, capsys):
    before = {p: p.stat().st_mtime_ns for p in (quick_run / "checkpoints").glob("*.npz")}
    reproduce.main(["--quick", "--out", str(quick_run), "--jobs", "1"])
    assert "10 of 10 agents already" in capsys.readouterr().out
    assert {p: p.stat().st_mtime_ns for p in (quick_run / "checkpoints").glob("*.npz")} == before
    assert json.loads((quick_run / "results.json").read_text())["trained_this_run"] == {}
    assert not list(quick_run.rglob("*.tmp"))


def test_only_redraws_the_named_figures(quick_run):
    fig5 = next(quick_run.glob("fig5_*.png"))
    fig7 = next(quick_run.glob("fig7_*.png"))
    before5, before7 = fig5.stat().st_mtime_ns, fig7.stat().st_mtime_ns
    reproduce.main(["--out", str(quick_run), "--only", "fig5,fig9"])
    assert fig5.stat().st_mtime_ns > before5 and fig7.stat().st_mtime_ns == before7


def test_only_without_results_says_what_to_do(tmp_path):
    with pytest.raises(SystemExit, match="run without --only first"):
        reproduce.main(["--out", str(tmp_path), "--only", "fig3"])


def test_help_explains_every_flag(capsys):
    with pytest.raises(SystemExit):
        reproduce.main(["--help"])
    text = capsys.readouterr().out
    for flag in ("--quick", "--out", "--eval-seeds", "--steps", "--train-seeds", "--jobs", "--only"):
        assert flag in text


@pytest.mark.parametrize("argv,match", [(["--only", "fig10"], "--only takes figure names"),
                                        (["--jobs", "0"], "--jobs must be >= 1"),
                                        (["--steps", "0"], "--steps must be >= 1")])
def test_bad_flags_are_refused(argv, match, capsys):
    with pytest.raises(SystemExit):
        reproduce.parse_args(argv)
    assert match in capsys.readouterr().err


def test_bootstrap_interval_contains_the_mean_and_shrinks_with_data():
    rng = np.random.default_rng(0)
    small = reproduce.bootstrap_ci(rng.normal(size=(1, 10)), np.random.default_rng(1))
    large = reproduce.bootstrap_ci(rng.normal(size=(2, 400)), np.random.default_rng(1))
    assert small[1] <= small[0] <= small[2] and large[1] <= large[0] <= large[2]
    assert large[2] - large[1] < small[2] - small[1]
    assert reproduce.bootstrap_ci(np.full((1, 5), 3.0), np.random.default_rng(0)) == (3.0, 3.0, 3.0)


def test_run_names_change_with_the_config():
    profile = reproduce.PROFILES["quick"]
    a = reproduce.plan_runs(profile, quick=True)
    b = reproduce.plan_runs(reproduce.Profile(**{**profile.__dict__, "steps": profile.steps + 1}), quick=True)
    assert len(a) == 10 and len({r.key for r in a}) == 10
    assert {r.key for r in a}.isdisjoint({r.key for r in b if r.part == "main"})
    assert os.path.sep not in a[0].key
