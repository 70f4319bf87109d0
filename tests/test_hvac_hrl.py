"""hvac_hrl.py: the two-level mechanics, the reward split, evaluation metrics, training and checkpoints."""
import dataclasses
import os

import numpy as np
import pytest

import agents
import baselines
import files
import hvac_hrl
import registry
import sim
from helpers import sigint_as_in_a_terminal

GAMMA = 0.99


def _resigned(path, arrays):
    """Save ``arrays`` (a checkpoint's, changed) with a checksum that fits them, as a damaged file made by
    code that still signs its files would be: the checkpoint's own checks, not the checksum, must catch it."""
    rest = {k: v for k, v in arrays.items() if k not in (files.NPZ_KEY, files.NPZ_CHECKSUM)}
    files.save_keyed_npz(str(path), str(arrays.get(files.NPZ_KEY, "")), rest)


# ---------------------------------------------------------------------------
# Scripted learners and a recording env, to check the training loop's bookkeeping
# ---------------------------------------------------------------------------
class ScriptedLearner:
    """Stands in for a Learner: scripted actions, records what it is asked to store."""

    def __init__(self, script, gamma=GAMMA, n_step=1):
        self.script, self.calls = script, 0
        self.config = agents.LearnerConfig(preset="scripted", gamma=gamma, n_step=n_step)
        self.stored = []
        self.can_update = False

    def act(self, obs, explore):
        self.calls += 1
        return self.script(obs, self.calls)

    def observe(self, obs, action, reward, discount, next_obs):
        self.stored.append((np.array(obs), np.array(action), np.array(reward), np.array(discount),
                            np.array(next_obs)))

    def policy(self, obs):             # what the training loop's diagnostics read: uniform logits ...
        return np.zeros((len(obs), 4 + len(hvac_hrl.STEP_GOALS)), dtype=np.float32)

    def q_values(self, obs):           # ... and a critic that values everything at 0
        return np.zeros((len(obs), 4 * len(hvac_hrl.STEP_GOALS)))


@pytest.fixture
def recorded(monkeypatch):
    """Every (action, info) the vector env sees during a test."""
    steps = []
    original = sim.VecChillerPlantEnv.step

    def step(self, action):
        out = original(self, action)
        steps.append((np.array(action), out[4]))
        return out
    monkeypatch.setattr(sim.VecChillerPlantEnv, "step", step)
    return steps


def _scripted_pair(monkeypatch, hla_script, n_step=1):
    hla = ScriptedLearner(hla_script)
    lla = ScriptedLearner(lambda obs, calls: np.zeros((len(obs), 2)), n_step=n_step)
    made = {"dmpo_discrete": hla, "dmpo": lla}
    monkeypatch.setattr(hvac_hrl.agents, "make_learner", lambda preset, *a, **k: made[preset])
    return hla, lla


# HLA script: patterns cycle 1, 2, 1, 2 ... (chiller 0 alone, chiller 1 alone); goals cycle through indices
GOAL_INDICES = [3, 0, 5, 1, 4, 2]          # k = 12, 1, 48, 3, 24, 6


def _cycling_hla(obs, calls):
    n = len(obs)
    pattern = np.full(n, 1 + (calls + 1) % 2)
    goal = np.full(n, GOAL_INDICES[(calls - 1) % len(GOAL_INDICES)])
    return np.stack([pattern, goal], axis=1)


def test_hrl_runs_the_lla_exactly_k_steps_and_switches_only_at_decisions(monkeypatch, recorded):
    hla, lla = _scripted_pair(monkeypatch, _cycling_hla)
    config = hvac_hrl.default_config("hrl", num_envs=3)
    hvac_hrl.train("hrl", 3 * 144, seed=0, config=config, progress=False)
    goals = [hvac_hrl.STEP_GOALS[i] for i in GOAL_INDICES]
    decision_steps, t, i = [], 0, 0
    while t < 144:
        decision_steps.append(t)
        t += goals[i % len(goals)]
        i += 1
    assert hla.calls == len(decision_steps)                        # one HLA call per decision
    assert lla.calls == 144                                        # the LLA acts every step
    flags = np.array([a[:, :2] > 0 for a, _ in recorded])          # (144, 3, 2)
    changes = [t for t in range(1, 144) if (flags[t] != flags[t - 1]).any()]
    assert set(changes) <= set(decision_steps)                     # enable states change only at decisions
    assert changes == [s for s in decision_steps if s > 0]         # and this script changes them at every one


def test_hla_transition_sums_discounted_rewards_and_discounts_by_gamma_k(monkeypatch, recorded):
    hla, _ = _scripted_pair(monkeypatch, _cycling_hla)
    config = hvac_hrl.default_config("hrl", num_envs=2)
    hvac_hrl.train("hrl", 2 * 144, seed=1, config=config, progress=False)
    r_hla = np.array([hvac_hrl.hla_reward(info["reward_terms"]) for _, info in recorded])   # (144, 2)
    obs, action, reward, discount, next_obs = (np.concatenate(x) for x in zip(*hla.stored))
    goals = [hvac_hrl.STEP_GOALS[i] for i in GOAL_INDICES]
    expected, t, i = [], 0, 0
    while t < 144:
        k = goals[i % len(goals)]
        run = min(k, 144 - t)
        ret = sum(GAMMA**j * config.reward_scale * r_hla[t + j] for j in range(run))
        cut = t + k >= 144
        expected.append((ret, 0.0 if cut else GAMMA**k, run))       # the horizon does not bootstrap
        t += k
        i += 1
    # transitions are stored for both buildings at once; building 0's are every other row
    np.testing.assert_allclose(reward[0::2], [e[0][0] for e in expected], rtol=1e-5)
    np.testing.assert_allclose(reward[1::2], [e[0][1] for e in expected], rtol=1e-5)
    np.testing.assert_allclose(discount[0::2], [e[1] for e in expected], rtol=1e-6)
    np.testing.assert_array_equal(action[0::2, 1], [GOAL_INDICES[j % 6] for j in range(len(expected))])


def test_the_episode_end_cuts_an_option_short_and_can_bootstrap(monkeypatch, recorded):
    # always k = 48 from t = 0: options at 0, 48, 96 end exactly at 144; then k = 24 from 0 .. 120 then cut
    always = lambda k_index: (lambda obs, calls: np.stack([np.ones(len(obs), int),
                                                           np.full(len(obs), k_index)], axis=1))
    hla, _ = _scripted_pair(monkeypatch, always(5))
    config = hvac_hrl.default_config("hrl", num_envs=1, bootstrap_at_horizon=True)
    hvac_hrl.train("hrl", 144, seed=2, config=config, progress=False)
    discounts = np.concatenate([s[3] for s in hla.stored])
    np.testing.assert_allclose(discounts, [GAMMA**48] * 3, rtol=1e-6)  # the last one ends at the horizon
    hla, _ = _scripted_pair(monkeypatch, lambda obs, calls: np.stack(
        [np.ones(len(obs), int), np.full(len(obs), 4 if calls < 6 else 1)], axis=1))   # k = 24 x 5, then 3
    recorded.clear()
    hvac_hrl.train("hrl", 144, seed=2, config=config, progress=False)
    rewards = np.concatenate([s[2] for s in hla.stored])
    discounts = np.concatenate([s[3] for s in hla.stored])
    assert len(discounts) == 5 + 8                                  # 5 x 24 = 120, then 8 x 3 = 24 steps
    np.testing.assert_allclose(discounts[-1], GAMMA**3, rtol=1e-6)
    config = hvac_hrl.default_config("hrl", num_envs=1)              # default: no bootstrap at the horizon
    hla, _ = _scripted_pair(monkeypatch, always(5))
    hvac_hrl.train("hrl", 144, seed=2, config=config, progress=False)
    np.testing.assert_allclose(np.concatenate([s[3] for s in hla.stored]), [GAMMA**48, GAMMA**48, 0.0],
                               rtol=1e-6)
    assert np.isfinite(rewards).all()


def test_an_option_longer_than_the_time_left_runs_only_the_steps_left(monkeypatch, recorded):
    # k = 48 chosen at t = 120 runs 24 steps and is stored with the 24 steps' rewards
    script = lambda obs, calls: np.stack([np.ones(len(obs), int), np.full(len(obs), 4 if calls <= 5 else 5)],
                                         axis=1)
    hla, _ = _scripted_pair(monkeypatch, script)
    config = hvac_hrl.default_config("hrl", num_envs=1, bootstrap_at_horizon=True)
    hvac_hrl.train("hrl", 144, seed=3, config=config, progress=False)
    r_hla = np.array([hvac_hrl.hla_reward(info["reward_terms"])[0] for _, info in recorded])
    last_reward, last_discount = hla.stored[-1][2][0], hla.stored[-1][3][0]
    expected = sum(GAMMA**j * config.reward_scale * r_hla[120 + j] for j in range(24))
    assert last_reward == pytest.approx(expected, rel=1e-5)
    assert last_discount == pytest.approx(GAMMA**24, rel=1e-6)        # gamma^(steps actually run)


def test_marl_decides_chillers_every_12_steps(monkeypatch, recorded):
    hla, lla = _scripted_pair(monkeypatch, lambda obs, calls: np.full((len(obs), 1), 1 + calls % 2))
    hvac_hrl.train("marl", 144, seed=0, config=hvac_hrl.default_config("marl", num_envs=1), progress=False)
    assert hla.calls == 12 and lla.calls == 144
    flags = np.array([a[0, :2] > 0 for a, _ in recorded])
    changes = [t for t in range(1, 144) if (flags[t] != flags[t - 1]).any()]
    assert changes == list(range(12, 144, 12))
    discounts = np.concatenate([s[3] for s in hla.stored])
    np.testing.assert_allclose(discounts, [GAMMA**12] * 11 + [0.0], rtol=1e-6)


def test_lla_observes_the_env_the_pattern_the_goal_and_the_steps_left(monkeypatch):
    hla, lla = _scripted_pair(monkeypatch, _cycling_hla)
    seen = []
    lla.script = lambda obs, calls: (seen.append(obs.copy()), np.zeros((len(obs), 2)))[1]
    hvac_hrl.train("hrl", 144, seed=0, config=hvac_hrl.default_config("hrl", num_envs=1), progress=False)
    first, second = seen[0][0], seen[1][0]
    O = len(sim.observation_names(2))                                  # the env's observation size
    assert first.shape == (hvac_hrl.lla_obs_dim(O, 2),)
    np.testing.assert_array_equal(first[O:O + 2], [1.0, 0.0])         # pattern 1: the first chiller alone
    assert first[O + 2] == pytest.approx(12 / 48) and first[O + 3] == pytest.approx(12 / 48)
    assert second[O + 3] == pytest.approx(11 / 48)                    # one step used


# ---------------------------------------------------------------------------
# The reward split
# ---------------------------------------------------------------------------
def test_reward_split_exact_values():
    terms = {"balance": np.array([30.0, 2.5]), "onoff": np.array([0.0, -25.0]),
             "power": np.array([2.56, 3.0]), "temperature": np.array([-2.0, 0.0])}
    np.testing.assert_allclose(hvac_hrl.hla_reward(terms), [32.56, -19.5])
    np.testing.assert_allclose(hvac_hrl.lla_reward(terms), [0.56, 3.0])
    np.testing.assert_allclose(hvac_hrl.task_reward(terms), [30.56, -19.5])


def test_reward_split_on_scripted_env_steps():
    env = sim.ChillerPlantEnv()
    env.reset(seed=0)
    plant = env.plant
    # step 1: chiller 2 joins (n_e = 2); step 2: chiller 1 leaves; both at 41 °F
    for flags in ([True, True], [False, True]):
        _, reward, _, _, info = env.step(baselines.make_action(flags, 41.0, plant))
        t = info["reward_terms"]
        p = 1.0 / (info["power_kw"] / 1000.0 + 1.0)
        c = max(0.0, info["temperature_f"] - 57.0, 53.0 - info["temperature_f"])
        h = sim.balance_entropy(info["on_time_steps"][None])[0]
        onoff = -25.0 if sum(flags) != 1 else 0.0
        assert hvac_hrl.hla_reward(t) == pytest.approx(30 * h**5 + onoff + 4 * p**2, rel=1e-12)
        assert hvac_hrl.lla_reward(t) == pytest.approx(4 * p**2 - 2 * c**2, rel=1e-12, abs=1e-12)
        assert hvac_hrl.task_reward(t) == pytest.approx(reward, rel=1e-12)


# ---------------------------------------------------------------------------
# Training, determinism and checkpoints
# ---------------------------------------------------------------------------
TINY = dict(num_envs=4, updates_per_step=1.0, hla_updates_per_step=1.0,
            learner_overrides=dict(critic_hidden=(16, 16), policy_hidden=(16, 16), batch_size=32,
                                   min_replay=64),
            hla_learner_overrides=dict(critic_hidden=(16, 16), policy_hidden=(16, 16), batch_size=32,
                                       min_replay=32))


# The grid's points are left out: they are their base agents at other widths and update counts, which TINY
# sets for every agent (test_the_grid_changes_updates_and_width_alone checks they differ in nothing else).
NOT_GRID = tuple(a for a in registry.learned_agents() if registry.spec(a).group != "grid")


@pytest.mark.parametrize("agent", NOT_GRID)
def test_training_smoke_run_and_checkpoint_round_trip(agent, tmp_path):
    config = hvac_hrl.default_config(agent, **TINY)
    controller, log = hvac_hrl.train(agent, 2 * 4 * 144, seed=0, config=config, progress=False)
    assert log["env_steps"] == [576, 1152] and len(log["episode_return"]) == 2
    assert np.isfinite(log["episode_return"]).all() and log["total_env_steps"] == 1152
    if registry.spec(agent).family == "flat":
        assert controller.learner.steps > 0
    else:
        assert controller.lla.steps > 0 and controller.hla.steps > 0
    path = tmp_path / f"{agent}.npz"
    hvac_hrl.save_controller(controller, str(path))
    loaded = hvac_hrl.load_controller(str(path))
    assert loaded.config == controller.config
    first = baselines.evaluate(controller, seeds=[5, 6])["traces"]
    second = baselines.evaluate(loaded, seeds=[5, 6])["traces"]
    np.testing.assert_array_equal(first["enabled"], second["enabled"])
    np.testing.assert_array_equal(first["setpoints_f"], second["setpoints_f"])


@pytest.mark.parametrize("agent", ["hrl", "dmpo"])
def test_training_is_deterministic_by_seed(agent):
    config = hvac_hrl.default_config(agent, **TINY)
    a, log_a = hvac_hrl.train(agent, 2 * 4 * 144, seed=3, config=config, progress=False)
    b, log_b = hvac_hrl.train(agent, 2 * 4 * 144, seed=3, config=config, progress=False)
    assert log_a["episode_return"] == log_b["episode_return"]
    ta, tb = (baselines.evaluate(c, seeds=[1, 2])["traces"] for c in (a, b))
    np.testing.assert_array_equal(ta["setpoints_f"], tb["setpoints_f"])


def test_batched_and_single_evaluation_agree():
    config = hvac_hrl.default_config("hrl", **TINY)
    controller, _ = hvac_hrl.train("hrl", 4 * 144, seed=4, config=config, progress=False)

    class OneAtATime:                                  # the same controller without its batched path
        def reset(self, seed=None):
            controller.reset(seed)

        def act(self, obs, info):
            return controller.act(obs, info)
    batched = baselines.evaluate(controller, seeds=[7, 8])
    single = baselines.evaluate(OneAtATime(), seeds=[7, 8])
    np.testing.assert_array_equal(batched["traces"]["enabled"], single["traces"]["enabled"])
    np.testing.assert_allclose(batched["traces"]["temperature_f"], single["traces"]["temperature_f"],
                               rtol=1e-9)


def test_bad_agent_configs_raise():
    with pytest.raises(ValueError, match="agent must be one of"):
        hvac_hrl.AgentConfig(agent="ppo")                  # not registered
    with pytest.raises(ValueError, match="step_goals must be .* in 1..48"):
        hvac_hrl.AgentConfig(step_goals=(0, 12))
    with pytest.raises(ValueError, match="env_steps must be an integer in 1"):
        hvac_hrl.train("dmpo", 0)


@pytest.mark.parametrize("overrides, field", [
    (dict(updates_per_step=1e300), "updates_per_step"),
    (dict(hla_updates_per_step=1025), "hla_updates_per_step"),
    (dict(num_envs=True), "num_envs"), (dict(marl_period=True), "marl_period"),
    (dict(reward_scale=True), "reward_scale"), (dict(lla_reward_scale=False), "lla_reward_scale"),
    (dict(updates_per_step=True), "updates_per_step"),
    (dict(hla_updates_per_step=True), "hla_updates_per_step"),
    (dict(marl_period=2.5), "marl_period"), (dict(marl_period="x"), "marl_period"),
    (dict(step_goals=(1.9, 2.9)), "step_goals"), (dict(step_goals=("3", "6")), "step_goals"),
    (dict(step_goals=0), "step_goals"), (dict(step_goals=(3, 3)), "step_goals"),
    (dict(step_goals=(6, 3)), "step_goals"),
    (dict(step_goals=(True,)), "step_goals"), (dict(step_goals=()), "step_goals"),
    (dict(learner_overrides=0), "learner_overrides"),
    (dict(learner_overrides={"bogus": 1}), "learner_overrides has keys \\['bogus'\\]"),
    (dict(learner_overrides={"batch_size": -5}), "learner_overrides: LearnerConfig\\(dmpo\\).batch_size"),
    (dict(hla_learner_overrides={"batch_size": -5}),
     "hla_learner_overrides: LearnerConfig\\(dmpo_discrete\\).batch_size"),
    (dict(agent="ddpg", learner_overrides={"critic": "nosuch"}),
     "learner_overrides: LearnerConfig\\(ddpg\\).critic"),
    (dict(learner_overrides={"obs_dim": 3}), "learner_overrides has keys \\['obs_dim'\\]"),
    (dict(hla_terms=("balance", "comfort")), "hla_terms"), (dict(lla_goal_inputs=1), "lla_goal_inputs"),
    (dict(hla_samples_per_insert=0.0), "hla_samples_per_insert"), (dict(num_envs=10**9), "num_envs"),
])
def test_agent_config_refuses_what_would_fail_or_lie_later(overrides, field):
    with pytest.raises(ValueError, match=f"AgentConfig.{field}"):
        hvac_hrl.AgentConfig(**overrides)


def test_agent_config_still_takes_what_the_profiles_and_json_give():
    config = hvac_hrl.AgentConfig(step_goals=[1, 2], num_envs=np.int64(4), marl_period=np.int64(6),
                                  learner_overrides={"critic_hidden": [8, 8]},
                                  updates_per_step=registry.MAX_UPDATES_PER_STEP)
    assert config.step_goals == (1, 2) and config.learner_overrides == {"critic_hidden": (8, 8)}
    for agent in registry.learned_agents():
        for profile in registry.PROFILES:
            for part in registry.PARTS:
                hvac_hrl.training_config(agent, profile, part)


def test_command_line_help_explains_every_flag(capsys):
    with pytest.raises(SystemExit):
        hvac_hrl.main(["--help"])
    text = capsys.readouterr().out
    for flag in ("--agent", "--profile", "--part", "--steps", "--seed", "--envs", "--plant", "--chillers",
                 "--n-desired", "--out", "--eval-seeds"):
        assert flag in text
    assert "training_config" in " ".join(text.split())             # says what it trains: the profile's config
    assert "694" not in text                                       # 200,000 steps are 694 days


# ---------------------------------------------------------------------------
# Training profiles: one source of truth for the command line and reproduce.py
# ---------------------------------------------------------------------------
class _StopTraining(Exception):
    pass


def _config_the_cli_trains(monkeypatch, argv):
    """(AgentConfig, env steps, plant, reward) that ``main(argv)`` hands to ``train``; nothing is trained."""
    seen = {}

    def fake_train(agent, steps, seed, config, plant=None, reward=None, **kwargs):
        seen.update(agent=agent, steps=steps, config=config, plant=plant, reward=reward)
        raise _StopTraining
    monkeypatch.setattr(hvac_hrl, "train", fake_train)
    with pytest.raises(_StopTraining):
        hvac_hrl.main(argv)
    assert seen["config"].agent == seen["agent"]
    return seen


@pytest.mark.parametrize("agent", NOT_GRID)
def test_the_command_line_trains_the_default_profile_by_default(monkeypatch, tmp_path, agent):
    seen = _config_the_cli_trains(monkeypatch, ["--agent", agent, "--out", str(tmp_path)])
    expected = hvac_hrl.training_config(agent, "default", "main")
    assert (seen["config"], seen["steps"]) == expected
    overrides = registry.spec(agent).config_overrides
    if "updates_per_step" not in overrides:                                  # sac_sb3 sets SB3's own
        assert expected[0].updates_per_step == 4.0
    assert expected[0].hla_updates_per_step == overrides.get("hla_updates_per_step", 1.0)   # a variant's own
    # the AgentConfig defaults are the profile's
    assert hvac_hrl.default_config(agent) == expected[0]


@pytest.mark.parametrize("profile", sorted(registry.PROFILES))
@pytest.mark.parametrize("part", registry.PARTS)
def test_the_command_line_trains_exactly_training_config(monkeypatch, tmp_path, profile, part):
    for agent in ("hrl", "dmpo"):
        seen = _config_the_cli_trains(monkeypatch, ["--agent", agent, "--profile", profile, "--part", part,
                                                    "--out", str(tmp_path)])
        assert (seen["config"], seen["steps"]) == hvac_hrl.training_config(agent, profile, part)


def test_profiles_hold_reproduces_budgets():
    default, quick, paper = (registry.PROFILES[k] for k in ("default", "quick", "paper"))
    config, steps = hvac_hrl.training_config("hrl", "default", "limited")
    assert steps == registry.LIMITED_STEPS == 8064 and config.num_envs == 8
    assert config.learner_overrides == config.hla_learner_overrides == {"min_replay": 256}
    config, steps = hvac_hrl.training_config("marl", "quick", "limited")
    assert steps == quick.steps == 2 * 8 * 144 and config.learner_overrides == registry.QUICK_LEARNER
    assert paper.steps == 1_000_000 and paper.snapshots   # saved on the way at snapshots
    assert dataclasses.replace(paper, steps=default.steps, snapshots=()) == default
    # the HLA never updates more often than the level below it
    slow = dataclasses.replace(default, limited_updates_per_step=0.5)
    assert hvac_hrl.training_config("hrl", slow, "limited")[0].hla_updates_per_step == 0.5
    with pytest.raises(ValueError, match="profile must be one of"):
        hvac_hrl.training_config("hrl", "fast")
    with pytest.raises(ValueError, match="part must be one of"):
        hvac_hrl.training_config("hrl", "default", "short")
    with pytest.raises(ValueError, match="Profile.steps must be an integer in 1..100000000"):
        dataclasses.replace(default, steps=0)
    # reproduce.py keeps its profile in results.json: the JSON round trip gives the same profile
    import json
    assert registry.Profile(**json.loads(json.dumps(dataclasses.asdict(quick)))) == quick


def test_reproduce_trains_the_profiles_configs():
    reproduce = pytest.importorskip("reproduce")
    for name, profile in registry.PROFILES.items():
        runs = reproduce.plan_runs(profile)
        assert {r.part for r in runs} == set(registry.PARTS)
        for run in runs:
            assert (run.config, run.steps) == hvac_hrl.training_config(run.agent, name, run.part), run.key


# ---------------------------------------------------------------------------
# Faults and bad input
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("script", ["hvac_hrl.py", "reproduce.py"])
def test_the_script_sets_one_blas_thread_before_numpy_is_imported(script):
    # An import hook records OPENBLAS_NUM_THREADS at the moment numpy is first imported: OpenBLAS
    # reads it then, so a value set afterwards has no effect. reproduce.py's too: a --train-run line typed
    # without its OPENBLAS_NUM_THREADS=1 trains in that process (docs/CROSS_CPU.md).
    import os
    import subprocess
    import sys
    path = os.path.join(os.path.dirname(hvac_hrl.__file__), script)
    probe = (
        "import os, sys, runpy\n"
        "seen = []\n"
        "class Hook:\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name == 'numpy' and not seen:\n"
        "            seen.append(os.environ.get('OPENBLAS_NUM_THREADS'))\n"
        "        return None\n"
        "sys.meta_path.insert(0, Hook())\n"
        f"sys.argv = [{script!r}, '--help']\n"
        "try:\n"
        f"    runpy.run_path({path!r}, run_name='__main__')\n"
        "except SystemExit:\n"
        "    pass\n"
        "print('at numpy import:', seen[0])\n")
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}
    out = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, text=True, timeout=60,
                         cwd=os.path.dirname(hvac_hrl.__file__))
    assert out.returncode == 0, out.stderr
    assert "at numpy import: 1" in out.stdout
    env["OPENBLAS_NUM_THREADS"] = "2"                                 # a user's own setting is kept
    out = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, text=True, timeout=60,
                         cwd=os.path.dirname(hvac_hrl.__file__))
    assert "at numpy import: 2" in out.stdout


def test_train_runs_at_one_blas_thread_whatever_the_process_has(monkeypatch):
    # `import hvac_hrl; hvac_hrl.train(...)` from a REPL gets NumPy's default, a thread a core, and at 2
    # threads a training's float32 products give other bits (docs/CROSS_CPU.md); train sets one thread for
    # the training and gives the process its count back.
    def mapped():                                    # the OpenBLAS files loaded (SciPy's may be one of them)
        with open("/proc/self/maps") as f:
            return {line.split()[-1] for line in f if "openblas" in line.split()[-1]}
    loaded = mapped() if os.path.exists("/proc/self/maps") else None
    found = agents.numpy_openblas()
    if found is None:
        pytest.skip("NumPy here does not bundle OpenBLAS (a conda or distribution build)")
    get, set_ = found
    if loaded is not None:                           # the handle is NumPy's own library, not a second copy
        assert mapped() == loaded and any("numpy" in path for path in loaded), loaded
    during = []

    def trainer(*args):
        during.append(get())
        raise KeyboardInterrupt                          # as a user's Ctrl-C: the count comes back too
    monkeypatch.setattr(hvac_hrl, "train_flat", trainer)
    before = get()
    set_(2)
    try:
        with pytest.raises(KeyboardInterrupt):
            hvac_hrl.train("dmpo", 144, progress=False)
        assert during == [1] and get() == 2
    finally:
        set_(before)


def _no_training(monkeypatch):
    def train(*args, **kwargs):
        raise AssertionError("trained although --out is unusable")
    monkeypatch.setattr(hvac_hrl, "train", train)


def test_a_bad_out_is_reported_before_any_training(monkeypatch, tmp_path, capsys):
    import os
    _no_training(monkeypatch)
    regular = tmp_path / "a_file"
    regular.write_text("not a folder")
    for out in (regular, regular / "below"):
        with pytest.raises(SystemExit) as stop:
            hvac_hrl.main(["--agent", "hrl", "--out", str(out)])
        assert stop.value.code == 2
        assert str(regular) in capsys.readouterr().err
    if os.geteuid() != 0:                       # root may write into a read-only folder
        locked = tmp_path / "locked"
        locked.mkdir()
        locked.chmod(0o500)
        with pytest.raises(SystemExit) as stop:
            hvac_hrl.main(["--agent", "dmpo", "--out", str(locked)])
        assert stop.value.code == 2 and "not a writable folder" in capsys.readouterr().err
    # a folder where a checkpoint goes: it trained, then lost the training to IsADirectoryError at the save
    (tmp_path / "runs" / "dmpo_main_seed0_cb7e2b85e2.npz").mkdir(parents=True)
    with pytest.raises(SystemExit) as stop:
        hvac_hrl.main(["--agent", "dmpo", "--out", str(tmp_path / "runs")])
    err = capsys.readouterr().err
    assert stop.value.code == 2 and "holds a folder where this program writes a file" in err


@pytest.mark.parametrize("argv, message", [
    (["--chillers", "0"], "--chillers must be in 1..6"),
    # one rule with reproduce.py (was MemoryError, 119 s)
    (["--chillers", "40"], "--chillers must be in 1..6"),
    (["--chillers", "3", "--n-desired", "4"], r"--n-desired must be in 0..3"),
    (["--n-desired", "-1"], r"--n-desired must be in 0..2"),
    (["--steps", "0"], "--steps must be in 1..100,000,000"),
    (["--steps", "100000001"], "--steps must be in 1..100,000,000"),
    (["--envs", "1025"], "--envs must be in 1..1,024"),
    (["--envs", "100000000000"], "--envs must be in 1..1,024"),
    (["--eval-seeds", "-1"], "--eval-seeds must be in 0..10,000"),
    # was a MemoryError after training
    (["--eval-seeds", "100000000000"], "--eval-seeds must be in 0..10,000"),
    (["--seed", "-1"], "--seed must be in 0..2,147,483,647"),
    (["--agent", "dmpo"], "--agent is given twice"),
])
def test_bad_command_line_values_exit_with_code_2(monkeypatch, tmp_path, capsys, argv, message):
    _no_training(monkeypatch)
    with pytest.raises(SystemExit) as stop:
        hvac_hrl.main(["--agent", "hrl", "--out", str(tmp_path)] + argv)
    assert stop.value.code == 2
    assert message.replace("\\", "") in capsys.readouterr().err


@pytest.fixture(scope="module")
def tiny_hrl():
    config = hvac_hrl.default_config("hrl", **TINY)
    return hvac_hrl.train("hrl", 4 * 144, seed=5, config=config, progress=False)[0]


def test_unreadable_checkpoints_name_the_file_and_the_fault(tiny_hrl, tmp_path):
    import zipfile
    good = tmp_path / "good.npz"
    hvac_hrl.save_controller(tiny_hrl, str(good))
    data = good.read_bytes()
    cases = {}
    cases["truncated"] = data[: len(data) // 2]
    cases["text"] = b"this is not a checkpoint\n"
    np.save(tmp_path / "array.npy", np.zeros(3))
    cases["npy"] = (tmp_path / "array.npy").read_bytes()
    with np.load(good) as full:
        arrays = {k: full[k] for k in full.files}
    missing = {k: v for k, v in arrays.items() if not k.startswith("lla/critic")}
    wrong = dict(arrays, **{"hla/critic.W0": np.zeros((3, 3), np.float32)})
    assert int(arrays["format_version"]) == agents.CHECKPOINT_VERSION      # every checkpoint says its version
    other = dict(arrays, format_version=np.array(agents.CHECKPOINT_VERSION - 1))
    unversioned = {k: v for k, v in arrays.items() if k != "format_version"}
    no_plant = {k: v for k, v in arrays.items() if k != "plant_config"}    # no default filled in any more
    messages = {"other": f"format version {agents.CHECKPOINT_VERSION - 1}; this code reads format version "
                         f"{agents.CHECKPOINT_VERSION} only", "unversioned": "no format version",
                "no_plant": "missing the array plant_config", "truncated": "not a readable .npz",
                "text": "not a readable .npz", "npy": "single .npy array",
                "missing": "missing arrays lla/critic", "wrong": r"hla/critic.W0 has shape \(3, 3\)",
                "none": "missing the array agent_config"}
    for name, content in cases.items():
        (tmp_path / f"{name}.npz").write_bytes(content)
    _resigned(tmp_path / "missing.npz", missing)
    _resigned(tmp_path / "wrong.npz", wrong)
    np.savez(tmp_path / "none.npz", x=np.zeros(1))
    for name, content in (("other", other), ("unversioned", unversioned), ("no_plant", no_plant)):
        _resigned(tmp_path / f"{name}.npz", content)
    np.savez(tmp_path / "edited.npz", **dict(arrays, **{"hla/critic.W0": 10 * arrays["hla/critic.W0"]}))
    messages["edited"] = "do not match their checksum"        # weights x 10, the checksum left as it was
    for name, pattern in messages.items():
        path = str(tmp_path / f"{name}.npz")
        with pytest.raises(hvac_hrl.CheckpointError, match=pattern) as error:
            hvac_hrl.load_controller(path)
        assert path in str(error.value) and isinstance(error.value, ValueError)
        assert not isinstance(error.value, (KeyError, zipfile.BadZipFile, EOFError))
    with pytest.raises(FileNotFoundError):
        hvac_hrl.load_controller(str(tmp_path / "absent.npz"))


@pytest.mark.parametrize("fault", ["nan", "inf", "plant_config", "scenario_config", "reward_config",
                                   "n_chillers", "bad_plant"])
def test_checkpoints_with_nan_weights_or_missing_configs_are_refused(tiny_hrl, tmp_path, fault):
    good = tmp_path / "good.npz"
    hvac_hrl.save_controller(tiny_hrl, str(good))
    with np.load(good) as full:
        arrays = {k: full[k] for k in full.files}
    if fault in ("nan", "inf"):
        weight = arrays["lla/policy.W0"].copy()
        weight[0, 0] = np.nan if fault == "nan" else np.inf
        arrays["lla/policy.W0"], key = weight, "lla/policy.W0"
    elif fault == "bad_plant":
        arrays["plant_config"], key = np.array('{"n_chillers": -1}'), "plant_config"
    else:
        key = fault
        del arrays[key]
    path = str(tmp_path / f"{fault}.npz")
    _resigned(path, arrays)
    with pytest.raises(hvac_hrl.CheckpointError) as error:
        hvac_hrl.load_controller(path)
    assert path in str(error.value) and key in str(error.value), str(error.value)


def test_a_wrong_observation_size_reports_the_envs_size(tiny_hrl):
    O = len(sim.observation_names(2))
    with pytest.raises(ValueError, match=rf"\(B, {O}\), the env's observation of a 2-chiller plant") as error:
        tiny_hrl.act(np.zeros(O - 1))
    assert str(hvac_hrl.lla_obs_dim(O, 2)) not in str(error.value)   # not the LLA's internal size


# ---------------------------------------------------------------------------
# n chillers, n_d
# ---------------------------------------------------------------------------
def test_three_chillers_two_desired_train_evaluate_and_keep_their_configs(tmp_path, capsys):
    hvac_hrl.main(["--agent", "hrl", "--chillers", "3", "--n-desired", "2", "--profile", "quick",
                   "--steps", "288", "--envs", "2", "--eval-seeds", "2", "--out", str(tmp_path)])
    text = capsys.readouterr().out
    assert "trained hrl on 288 env steps" in text and "handovers" in text
    [path] = tmp_path.glob("hrl_main_seed0_*.npz")                      # named by registry.training_key
    controller = hvac_hrl.load_controller(str(path))
    assert controller.plant.n_chillers == 3 and controller.reward.n_desired == 2
    assert controller.options.heads == (8, len(hvac_hrl.STEP_GOALS))       # 2^3 patterns
    result = baselines.evaluate(controller, [1, 2])                        # the checkpoint's plant and n_d
    assert result["traces"]["enabled"].shape == (2, 144, 3)
    wrong = (result["traces"]["enabled"].sum(axis=2) != 2).sum(axis=1)
    np.testing.assert_array_equal(result["episodes"]["wrong_count_steps"], wrong)
    with pytest.raises(ValueError):                                       # a 2-chiller env does not fit it
        baselines.evaluate(controller, [1], plant=sim.PlantConfig())


def test_checkpoints_keep_the_plant_scenario_and_reward(tmp_path):
    plant, scenario = sim.plant_preset("realistic"), sim.ScenarioConfig(dry_bulb_mean_f=85.0)
    reward = sim.RewardConfig(alpha_h=3.0)
    config = hvac_hrl.default_config("dmpo", **TINY)
    controller, log = hvac_hrl.train("dmpo", 4 * 144, seed=0, config=config, plant=plant, scenario=scenario,
                                     reward=reward, progress=False)
    hvac_hrl.save_controller(controller, str(tmp_path / "c.npz"))
    loaded = hvac_hrl.load_controller(str(tmp_path / "c.npz"))
    assert (loaded.plant, loaded.scenario, loaded.reward) == (plant, scenario, reward)
    own = baselines.evaluate(loaded, [3])
    explicit = baselines.evaluate(loaded, [3], plant=plant, scenario=scenario, reward=reward)
    paper = baselines.evaluate(loaded, [3], plant=sim.PlantConfig(), scenario=sim.ScenarioConfig(),
                              reward=sim.RewardConfig())
    assert own["mean"] == explicit["mean"] and own["mean"]["task_return"] != paper["mean"]["task_return"]


# ---------------------------------------------------------------------------
# Learning correctness: the reward scales and the horizon
# ---------------------------------------------------------------------------
def test_the_last_lla_observation_carries_the_next_option_when_the_horizon_bootstraps(monkeypatch):
    # k = 48 from t = 0: options at 0, 48, 96 run out exactly at the horizon (left = 0)
    script = lambda obs, calls: np.stack([np.ones(len(obs), int), np.full(len(obs), 5)], axis=1)
    O = len(sim.observation_names(2))
    for bootstrap, hla_calls in ((True, 4), (False, 3)):
        hla, lla = _scripted_pair(monkeypatch, script, n_step=5)
        config = hvac_hrl.default_config("hrl", num_envs=1, bootstrap_at_horizon=bootstrap)
        hvac_hrl.train("hrl", 144, seed=2, config=config, progress=False)
        _, _, _, discount, next_obs = lla.stored[-1]
        assert hla.calls == hla_calls
        assert discount[-1] == (pytest.approx(GAMMA) if bootstrap else 0.0)
        if bootstrap:   # a fresh option: 48 steps left, not the stale left = 0
            assert next_obs[-1, O + 3] == pytest.approx(48 / 48)
        else:           # a terminal placeholder (its value is never used)
            assert next_obs[-1, O + 3] == 0.0


def test_lla_returns_fit_the_support():
    # The discounted R_LLA returns of controllers that run a chiller, scaled by lla_reward_scale,
    # fit the critic's support [-150, 150] (docs/DEVIATIONS.md, deviation 11, has the full table).
    class RandomSetpoints:
        def reset(self, seed=None):
            self.rng = np.random.default_rng(seed)

        def act(self, obs, info):
            return np.concatenate([[1.0, -1.0], self.rng.uniform(-1, 1, 2)])
    config, support = hvac_hrl.AgentConfig(), agents.LearnerConfig()
    worst = []
    for controller in (baselines.HeuristicPolicy(), RandomSetpoints()):
        traces = baselines.run_episodes(controller, [hvac_hrl.EVAL_SEED_BASE + i for i in range(10)])
        r = traces["reward_power"] + traces["reward_temperature"]           # R_LLA, (E, T)
        g, returns = np.zeros(len(r)), []
        for t in reversed(range(r.shape[1])):
            g = r[:, t] + GAMMA * g
            returns.append(g)
        worst.append(np.min(returns))
    assert min(worst) * config.lla_reward_scale > support.v_min
    assert min(worst) * 0.25 < support.v_min                            # the old scale hit the floor


def test_ctrl_c_prints_one_line_and_exits_130(tmp_path):
    import os
    import re
    import signal
    import subprocess
    import sys
    import time
    out, stderr = tmp_path / "out", tmp_path / "stderr.txt"
    command = [sys.executable, hvac_hrl.__file__, "--agent", "dmpo", "--profile", "quick",
               "--steps", "10000000", "--envs", "1", "--out", str(out)]
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    with open(stderr, "w") as err_file:
        process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=err_file, text=True, env=env,
                                   cwd=os.path.dirname(hvac_hrl.__file__), preexec_fn=sigint_as_in_a_terminal)
        deadline = time.time() + 60
        while not re.search(r"[1-9]\d*/\d+ \[", stderr.read_text()) and time.time() < deadline:
            assert process.poll() is None, stderr.read_text()
            # steps counted on the progress bar: training is under way
            time.sleep(0.1)
        assert re.search(r"[1-9]\d*/\d+ \[", stderr.read_text()), "training did not start within 60 s"
        process.send_signal(signal.SIGINT)
        process.wait(timeout=60)
    err = stderr.read_text()
    assert process.returncode == 130
    assert "Traceback" not in err and err.count("interrupted") == 1
    assert err.rstrip().endswith("interrupted; the unfinished training was not saved")
    assert not out.exists() or [p.name for p in out.iterdir()] == [files.MARKER]     # nothing half-written


def test_strict_json_writes_null_for_nan_and_infinity():
    import json
    value = {"a": float("nan"), "b": (1.0, np.inf), "c": np.array([np.nan, 2.0], np.float32),
             "d": np.int64(3), "e": np.bool_(True), "f": "text"}
    text = json.dumps(files.strict_json(value), allow_nan=False)
    assert json.loads(text) == {"a": None, "b": [1.0, None], "c": [None, 2.0], "d": 3, "e": True, "f": "text"}
    assert json.loads(json.dumps(files.strict_json(sim.ScenarioConfig()), allow_nan=False)) == \
        json.loads(json.dumps(hvac_hrl.dataclasses.asdict(sim.ScenarioConfig())))


def test_the_hla_keeps_its_own_policy_on_terminal_through_its_configuration(monkeypatch):
    """The general dmpo_discrete preset keeps ACME's policy_on_terminal=True; the HLA is built
    with hvac_hrl.HLA_LEARNER (False, docs/DEVIATIONS.md, deviation 12) unless
    AgentConfig.hla_learner_overrides overrides it."""
    assert hvac_hrl.HLA_LEARNER == {"policy_on_terminal": False}
    built = {}
    real = agents.make_learner

    def recording(kind, *args, **overrides):
        built[kind] = real(kind, *args, **overrides)
        return built[kind]
    monkeypatch.setattr(hvac_hrl.agents, "make_learner", recording)
    small = dict(critic_hidden=(8,), policy_hidden=(8,), batch_size=8, min_replay=10_000)   # never updates
    for hla_overrides, expected in (({}, False), ({"policy_on_terminal": True}, True)):
        config = dataclasses.replace(hvac_hrl.default_config("hrl", num_envs=1), learner_overrides=small,
                                     hla_learner_overrides=dict(small, **hla_overrides))
        hvac_hrl.train("hrl", 144, seed=0, config=config, progress=False)
        assert built["dmpo_discrete"].config.policy_on_terminal is expected
        assert built["dmpo"].config.policy_on_terminal is True


def test_reward_flag_sets_the_training_reward():
    parser = hvac_hrl._parser()
    args = parser.parse_args(["--agent", "hrl", "--profile", "quick", "--reward", "alpha_h=10", "--reward",
                              "alpha_o=5", "--n-desired", "1"])
    reward = hvac_hrl._run_from_args(args, parser)[3]
    assert (reward.alpha_h, reward.alpha_o, reward.lambda_h) == (10.0, 5.0, sim.RewardConfig().lambda_h)
    assert sim.reward_overrides([]) == {}
    with pytest.raises(ValueError, match="given twice"):
        sim.reward_overrides(["alpha_h=1", "alpha_h=2"])


def test_trainings_of_different_tasks_or_settings_get_different_names():
    """hvac_hrl.py --agent dmpo --steps 3000, then --steps 1 into the same --out, replaced the first training:
    a name is now the hash of everything that defines the training, as reproduce.py's are."""
    config, steps = hvac_hrl.training_config("dmpo", "default")
    paper = {"plant": sim.PlantConfig(), "scenario": sim.ScenarioConfig(), "reward": sim.RewardConfig()}
    key = lambda **changes: registry.training_key(**dict(dict(agent="dmpo", part="main", seed=0, steps=steps,
                                                               config=config, sim_configs=paper, code="c"),
                                                         **changes))
    realistic = dict(paper, plant=sim.plant_preset("realistic"))
    near = dict(paper, reward=sim.RewardConfig(alpha_h=30.0000001))
    names = {key(), key(steps=3000), key(steps=1), key(seed=1), key(sim_configs=realistic),
             key(sim_configs=near), key(code="d"), key(config=dataclasses.replace(config, num_envs=8))}
    assert len(names) == 8 and all(name.startswith("dmpo_main_seed") for name in names)
    assert key() == key()


def test_a_second_training_of_other_settings_into_one_out_keeps_the_first(tmp_path, capsys):
    argv = ["--agent", "dmpo", "--profile", "quick", "--envs", "1", "--eval-seeds", "0",
            "--out", str(tmp_path)]
    hvac_hrl.main(argv + ["--steps", "288"])
    first = sorted(tmp_path.glob("*.npz"))
    hvac_hrl.main(argv + ["--steps", "144"])
    assert len(sorted(tmp_path.glob("*.npz"))) == 2 and set(first) < set(tmp_path.glob("*.npz"))
    # the same training again: found, not retrained
    hvac_hrl.main(argv + ["--steps", "288"])
    assert "already trained" in capsys.readouterr().out


def test_an_out_of_someone_elses_files_is_refused_unless_forced(tmp_path, capsys):
    (tmp_path / "thesis.tex").write_text("mine")
    argv = ["--agent", "dmpo", "--profile", "quick", "--steps", "144", "--envs", "1", "--eval-seeds", "0",
            "--out", str(tmp_path)]
    with pytest.raises(SystemExit) as stop:
        hvac_hrl.main(argv)
    assert stop.value.code == 2 \
        and "holds files this program did not write ('thesis.tex')" in capsys.readouterr().err
    hvac_hrl.main(argv + ["--force"])
    assert (tmp_path / "thesis.tex").read_text() == "mine" and len(list(tmp_path.glob("*.npz"))) == 1


def test_the_grid_changes_updates_and_width_alone():
    """Each grid point trains as its base agent but for its updates per step (x1, x4, x8 of the base's,
    both levels) and its networks' width, in both parts of every profile."""
    grid = registry.learned_agents("grid")
    assert len(grid) == 13 and "hrl_goals12_updates4_x4_w64" in grid and "sac_x8_w64" in grid
    for agent in grid:
        entry = registry.spec(agent)
        base, factor, width = registry.grid_point(agent)
        assert entry.compared_with == (base,) and agent == f"{base}_x{factor}_w{width}"
        assert entry.training_facts() == registry.spec(base).training_facts()
        for profile in registry.PROFILES:
            for part in registry.PARTS:
                (mine, steps), (theirs, base_steps) = (hvac_hrl.training_config(a, profile, part)
                                                       for a in (agent, base))
                wide = {"critic_hidden": (width, width), "policy_hidden": (width, width)}
                two_level = entry.family == "two-level"
                expected = dataclasses.replace(
                    theirs, agent=agent, updates_per_step=factor * theirs.updates_per_step,
                    hla_updates_per_step=(factor if two_level else 1) * theirs.hla_updates_per_step,
                    learner_overrides={**theirs.learner_overrides, **wide},
                    hla_learner_overrides={**theirs.hla_learner_overrides, **(wide if two_level else {})})
                assert (mine, steps) == (expected, base_steps), (agent, profile, part)
    default = lambda agent: hvac_hrl.training_config(agent)[0]
    assert default("sac_x8_w64").updates_per_step / default("sac_x8_w64").num_envs == 1.0     # 1 per env step
    assert default("marl_x4_w64").updates_per_step / default("marl_x4_w64").num_envs == 0.5
    assert default("hrl_goals12_updates4_x4_w64").hla_updates_per_step == 16.0           # its own 4, x4
    assert registry.grid_point("hrl_goals12_updates4_x1_w256") == ("hrl_goals12_updates4", 1, 256)
    assert registry.grid_point("hrl") is None and registry.grid_point("not_an_agent") is None
    for point in ((4, 128), (2, 64), (1, 64)):
        with pytest.raises(ValueError, match=rf"register_grid: a point must be .*got \({point[0]}, "):
            registry.register_grid(("dmpo",), (point,))
    with pytest.raises(ValueError, match="register_grid: base must be a learned agent, got 'hbp'"):
        registry.register_grid(("hbp",), ((4, 64),))
    with pytest.raises(ValueError, match=r"register: updates_factor must be in \(0, 64\], got 0"):
        registry.register("bad", "flat", "Bad", "#000000", preset="dmpo", updates_factor=0)
    assert "bad" not in registry.REGISTRY


def test_the_high_levels_flag_not_its_name_decides_step_goal_or_fixed_period(monkeypatch):
    monkeypatch.setattr(registry, "REGISTRY", dict(registry.REGISTRY))
    registry.register("hourly", "two-level", "Hourly", "#000000", preset="dmpo", hla_preset="dmpo_discrete")
    registry.register("goals", "two-level", "Goals", "#000000", preset="dmpo", hla_preset="dmpo_discrete",
                      step_goal=True)
    hourly = hvac_hrl.Options(2, 2, hvac_hrl.default_config("hourly"))
    goals = hvac_hrl.Options(2, 2, hvac_hrl.default_config("goals"))
    assert hourly.heads == (4,) and goals.heads == (4, len(hvac_hrl.STEP_GOALS))
    mask = np.array([True, True])
    hourly.decide(mask, np.array([[1], [2]]))
    goals.decide(mask, np.array([[1, 0], [2, 5]]))
    assert hourly.goal.tolist() == [hvac_hrl.MARL_PERIOD] * 2 and goals.goal.tolist() == [1, 48]
    with pytest.raises(ValueError, match="register: preset must be one of"):
        registry.register("bad", "flat", "Bad", "#000000", preset="ppo")
    with pytest.raises(ValueError, match="agent must be one of"):
        hvac_hrl.default_config("nosuch")


def test_a_new_agent_retrains_itself_not_every_other(tmp_path):
    """The register(...) calls are left out of the training code's hash (files.code_hash's skip_calls): what
    of an entry shapes a training is in its key (AgentSpec.training_facts, the AgentConfig it makes)."""
    import shutil
    for name in registry.TRAINING_CODE:
        shutil.copy(os.path.join(os.path.dirname(hvac_hrl.__file__), name), tmp_path / name)
    code = lambda: files.code_hash(registry.TRAINING_CODE, str(tmp_path), registry.TRAINING_CODE_SKIPS)
    before = code()
    assert before == registry.training_code()
    with open(tmp_path / "registry.py", "a") as f:
        f.write('\nregister("dmpo_wide", "flat", "Wide", "#000000", preset="dmpo", '
                'learner_overrides={"critic_hidden": (99,)})\n')
        f.write('\ndeclare_group("extras", "more")\nregister_grid(("hrl",), ((4, 256),))\n')
    assert code() == before
    with open(tmp_path / "hvac_hrl.py", "a") as f:
        f.write("\nHLA_LEARNER = {}\n")
    assert code() != before
    dmpo = hvac_hrl.training_config("dmpo", "default")[0]
    wide = dataclasses.replace(dmpo, learner_overrides={"critic_hidden": (99,)})
    configs = {"plant": sim.PlantConfig(), "scenario": sim.ScenarioConfig(), "reward": sim.RewardConfig()}
    assert registry.training_key("dmpo", "main", 0, 10, dmpo, configs, before) != \
        registry.training_key("dmpo", "main", 0, 10, wide, configs, before)


def test_the_hlas_updates_are_owed_per_vector_step_or_per_stored_transition():
    per_step = hvac_hrl.hla_schedule(hvac_hrl.default_config("hrl", hla_updates_per_step=0.5), batch_size=64)
    assert [per_step.take() for _ in range(4)] == [0, 1, 0, 1]
    per_step.stored(100)                                       # storing owes nothing on a per-step schedule
    assert per_step.take() == 0
    # ACME's 32 samples per insert with batches of 64: half an update per stored transition, none per step
    per_insert = hvac_hrl.hla_schedule(hvac_hrl.default_config("hrl_hla_per_insert"), batch_size=64)
    assert per_insert.take() == 0
    per_insert.stored(3)
    assert per_insert.take() == 1                               # 1.5 owed: one now, half an update on
    per_insert.stored(1)
    assert [per_insert.take(), per_insert.take()] == [1, 0]


class _Replay:
    """What Trajectory.store needs of a learner: its n-step settings and observe(), here recorded."""

    def __init__(self):
        self.config = agents.LearnerConfig(preset="dmpo", obs_dim=1, action_dim=1, n_step=3, gamma=0.5)

    def observe(self, *transition):
        self.transition = transition


@pytest.mark.parametrize("cut, reward, next_obs", [(False, 1 + 0.5 * 2 + 0.25 * 4, 3.0), (True, 1.0, 1.0)])
def test_the_llas_n_step_transitions_stop_at_the_next_decision_only_when_cut(cut, reward, next_obs):
    trajectory, learner = hvac_hrl.Trajectory(cut_at_decisions=cut), _Replay()
    for t, r in enumerate((1.0, 2.0, 4.0)):
        trajectory.record(np.array([[float(t)]]), np.zeros((1, 1)), np.array([r]), np.array([t == 0]))
    trajectory.store(learner, np.array([[3.0]]), hvac_hrl.default_config("hrl", bootstrap_at_horizon=True))
    obs, action, rewards, discount, next_ = learner.transition
    assert rewards[0] == reward and next_[0, 0] == next_obs         # the first step's: decided anew at o_1
