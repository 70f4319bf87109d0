"""Snapshots of a training (issue 36): the learners at chosen env steps, each the training of that many steps,
bit for bit, saved under that training's name; taking them changes nothing of the training."""
import dataclasses
import json
import os

import numpy as np
import pytest

import hvac_hrl
import registry
import sim

B, T = 2, registry.EPISODE_STEPS          # two buildings, 144-step episodes: a round is 288 env steps
ROUND = B * T
# Quick-sized learners (small networks, small batches) that update from the first rounds on: the LLA once its
# replay holds round 1's 288 transitions, the HLA within round 1 (one transition per decision).
QUICK = dict(num_envs=B, updates_per_step=1.0, hla_updates_per_step=1.0,
             learner_overrides=dict(critic_hidden=(16, 16), policy_hidden=(16, 16), batch_size=32,
                                    min_replay=64),
             hla_learner_overrides=dict(critic_hidden=(16, 16), policy_hidden=(16, 16), batch_size=32,
                                        min_replay=32))
ROUNDS, AT = 3, 2                          # a training of 3 rounds, a snapshot at round 2
# Two snapshots of round 2: its first env step past round 1 and its last (rounded up as a training is).
SNAPSHOTS = ((AT - 1) * ROUND + 1, AT * ROUND)
SEED = 7


def _config(agent: str) -> hvac_hrl.AgentConfig:
    return hvac_hrl.default_config(agent, **QUICK)


def _arrays(controller) -> dict:
    """Every array of the controller's checkpoint, as save_controller writes it (copies)."""
    return {k: np.array(v) for k, v in hvac_hrl.checkpoint_arrays(controller).items()}


def _without_time(log: dict) -> dict:
    return {k: v for k, v in log.items() if k != "wall_time_s"}


def _text(log: dict) -> str:
    """A log read back, as comparable text (a null read back is NaN, which equals nothing)."""
    return json.dumps(_without_time(log), sort_keys=True)


def _assert_same_arrays(got: dict, want: dict):
    assert sorted(got) == sorted(want)
    for name in want:
        np.testing.assert_array_equal(got[name], want[name], err_msg=name, strict=True)


def _train(agent: str, steps: int, **kwargs) -> tuple:
    return hvac_hrl.train(agent, steps, SEED, _config(agent), progress=False, **kwargs)


# ---------------------------------------------------------------------------
# Validation: before any work
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("snapshots, on_snapshot, message", [
    ((0,), print, "snapshots must be distinct integers in 1..576"),
    ((577,), print, "snapshots must be distinct integers in 1..576"),
    ((288.5,), print, "snapshots must be distinct integers"),
    ((288, 288), print, "snapshots must be distinct integers"),
    ("288", print, "snapshots must be distinct integers"),
    ((True,), print, "snapshots must be distinct integers"),
    ((288,), None, "on_snapshot must be given with snapshots"),
    ((288,), "save", "on_snapshot must be a callable"),
])
def test_bad_snapshots_raise_a_value_error_naming_the_argument(monkeypatch, snapshots, on_snapshot, message):
    def no_env(*args, **kwargs):
        raise AssertionError("the env was built before the arguments were checked")
    monkeypatch.setattr(sim, "VecChillerPlantEnv", no_env)
    with pytest.raises(ValueError, match=message):
        hvac_hrl.train("dmpo", 2 * ROUND, config=_config("dmpo"), progress=False, snapshots=snapshots,
                       on_snapshot=on_snapshot)


# ---------------------------------------------------------------------------
# The snapshot at S is the training of S steps; taking it changes nothing
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("agent", ["dmpo", "hrl"])
def test_a_snapshot_is_the_shorter_training_bit_for_bit(agent):
    taken = {}

    def on_snapshot(steps, controller, log):
        taken[steps] = (_arrays(controller), log, controller)    # the controller object kept, not copied

    controller, log = _train(agent, ROUNDS * ROUND, snapshots=SNAPSHOTS, on_snapshot=on_snapshot)
    plain, plain_log = _train(agent, ROUNDS * ROUND)
    # a run with snapshots trains the same learners as one without
    _assert_same_arrays(_arrays(controller), _arrays(plain))
    assert _without_time(log) == _without_time(plain_log)

    short, short_log = _train(agent, SNAPSHOTS[0])               # 2 rounds: the trainings of both snapshots
    assert short_log["total_env_steps"] == AT * ROUND
    want = _arrays(short)
    assert sorted(taken) == list(SNAPSHOTS)
    for arrays, snap_log, kept in taken.values():
        _assert_same_arrays(arrays, want)                         # at the snapshot: every checkpoint array
        _assert_same_arrays(_arrays(kept), want)                  # and after training went on: a copy
        assert _without_time(snap_log) == _without_time(short_log)
        assert snap_log["env_steps"] == [ROUND, AT * ROUND]
        assert 0 <= snap_log["wall_time_s"] <= log["wall_time_s"]
        hvac_hrl.check_log(snap_log)
    # the learners did learn between the snapshot and the end (else the test above could not fail)
    assert any(not np.array_equal(want[k], v) for k, v in _arrays(controller).items() if k.endswith("W0"))



# ---------------------------------------------------------------------------
# The command line: each snapshot saved under the name of the training of its steps
# ---------------------------------------------------------------------------
def _argv(out, snapshots) -> list:
    return ["--agent", "dmpo", "--profile", "quick", "--steps", str(ROUNDS * ROUND), "--envs", str(B),
            "--seed", str(SEED), "--eval-seeds", "0", "--snapshots", ",".join(map(str, snapshots)),
            "--out", str(out)]


def _key(steps: int) -> str:
    """The training key of the quick dmpo training of ``steps`` env steps that _argv trains."""
    config = _quick_config()
    sim_configs = {"plant": sim.PlantConfig(), "scenario": sim.ScenarioConfig(), "reward": sim.RewardConfig()}
    return registry.training_key("dmpo", "main", SEED, steps, config, sim_configs, registry.training_code())


def _quick_config() -> hvac_hrl.AgentConfig:
    """The quick profile's dmpo with B buildings (what _argv's --profile quick --envs B trains)."""
    return dataclasses.replace(hvac_hrl.training_config("dmpo", "quick")[0], num_envs=B)


def test_the_command_line_saves_each_snapshot_as_the_training_of_its_steps(tmp_path, capsys, monkeypatch):
    out = tmp_path / "runs"
    hvac_hrl.main(_argv(out, SNAPSHOTS + (ROUNDS * ROUND,)))   # the last is the training itself
    text = capsys.readouterr().out
    for steps in SNAPSHOTS:
        assert f"snapshot at {steps:,} env steps: saved" in text
        assert registry.is_trained(str(out), _key(steps), hvac_hrl.check_log)
    assert registry.is_trained(str(out), _key(ROUNDS * ROUND), hvac_hrl.check_log)
    assert len(list(out.glob("*.npz"))) == 3 and len(list(out.glob("*_log.json"))) == 3
    # what is saved under the key of S steps is the training of S steps (its log cut there)
    short = str(tmp_path / "short")
    for steps in SNAPSHOTS:                    # the training of S steps, saved as a training is
        trained = hvac_hrl.train("dmpo", steps, SEED, _quick_config(), progress=False)
        hvac_hrl.save_training(*trained, short, _key(steps))
        controller, log = hvac_hrl.load_training(str(out), _key(steps))
        want, want_log = hvac_hrl.load_training(short, _key(steps))
        _assert_same_arrays(_arrays(controller), _arrays(want))
        assert _text(log) == _text(want_log) and log["total_env_steps"] == AT * ROUND

    # run again: everything is on disk, nothing is trained or rewritten
    stamps = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}

    def no_training(*args, **kwargs):
        raise AssertionError("trained again although the training and its snapshots are saved")
    monkeypatch.setattr(hvac_hrl, "train", no_training)
    hvac_hrl.main(_argv(out, SNAPSHOTS))
    assert "already trained" in capsys.readouterr().out
    assert {p.name: p.stat().st_mtime_ns for p in out.iterdir()} == stamps
    monkeypatch.undo()

    # one snapshot missing: trained again as far as it, for it alone; the training and the other snapshot
    # are kept, and what is saved is again the training of its steps
    for path in registry.training_files(str(out), _key(SNAPSHOTS[0])):
        os.remove(path)
        del stamps[os.path.basename(path)]
    trained_steps, train = [], hvac_hrl.train

    def recorded_train(agent, steps, *args, **kwargs):
        trained_steps.append(steps)
        return train(agent, steps, *args, **kwargs)
    monkeypatch.setattr(hvac_hrl, "train", recorded_train)
    hvac_hrl.main(_argv(out, SNAPSHOTS))
    text = capsys.readouterr().out
    assert "training it again up to 289 env steps for its snapshots at 289" in text and trained_steps == [289]
    assert {p.name: p.stat().st_mtime_ns for p in out.iterdir() if p.name in stamps} == stamps
    controller, log = hvac_hrl.load_training(str(out), _key(SNAPSHOTS[0]))
    want, want_log = hvac_hrl.load_training(short, _key(SNAPSHOTS[0]))
    _assert_same_arrays(_arrays(controller), _arrays(want))
    assert _text(log) == _text(want_log)


def test_a_snapshot_of_the_paper_budget_is_named_as_the_default_training():
    """The paper profile's 1M training differs from the default profile's only in its steps, so its snapshot
    at 200,000 is saved under the default run's key (reproduce.py finds it as that training)."""
    sim_configs = {"plant": sim.PlantConfig(), "scenario": sim.ScenarioConfig(), "reward": sim.RewardConfig()}
    code = registry.training_code()
    for agent in registry.learned_agents("main"):
        paper, paper_steps = hvac_hrl.training_config(agent, "paper")
        default, default_steps = hvac_hrl.training_config(agent, "default")
        assert (paper_steps, default_steps) == (1_000_000, 200_000)
        assert (registry.training_key(agent, "main", 0, default_steps, paper, sim_configs, code)
                == registry.training_key(agent, "main", 0, default_steps, default, sim_configs, code))


@pytest.mark.parametrize("snapshots, message", [
    ("0", "--snapshots must be distinct env steps in 1..864"),
    ("865", "--snapshots must be distinct env steps in 1..864"),
    ("288,288", "--snapshots must be distinct env steps in 1..864"),
    ("288,x", "must be whole env steps separated by commas"),
])
def test_bad_snapshots_on_the_command_line_exit_with_code_2(tmp_path, capsys, monkeypatch, snapshots,
                                                            message):
    def no_training(*args, **kwargs):
        raise AssertionError("trained although --snapshots is bad")
    monkeypatch.setattr(hvac_hrl, "train", no_training)
    argv = _argv(tmp_path, ())
    argv[argv.index("--snapshots") + 1] = snapshots
    with pytest.raises(SystemExit) as stop:
        hvac_hrl.main(argv)
    assert stop.value.code == 2 and message in capsys.readouterr().err
