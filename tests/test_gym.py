"""The optional Gymnasium face (gym_env.py): Gymnasium's checker, episodes equal to sim's envs bit for bit
(autoreset included), the keyword arguments' errors, and observations inside observation_space.

Skipped as a whole without Gymnasium; tests/test_gym_absent.py checks sim without it."""
import dataclasses
import warnings

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium", minversion="1.1",
                          reason="the Gymnasium face needs Gymnasium: pip install -r requirements-gym.txt")

from gymnasium.utils.env_checker import check_env  # noqa: E402
from gymnasium.vector import AutoresetMode  # noqa: E402

import gym_env  # noqa: E402  (after the skip: it imports gymnasium)
import sim  # noqa: E402

REALISTIC_TASK = {"plant": "realistic", "reward": {"alpha_h": 10}}   # docs/USING_WITH_SB3.md's task
EPISODE = sim.ScenarioConfig().episode_steps


def assert_same(a, b):
    """Equal bit for bit: arrays (dtype too), floats, bools, and tuples and dicts of them, recursively."""
    if isinstance(a, tuple):
        assert isinstance(b, tuple) and len(a) == len(b)
        for x, y in zip(a, b):
            assert_same(x, y)
    elif isinstance(a, dict):
        assert isinstance(b, dict) and a.keys() == b.keys()
        for key in a:
            assert_same(a[key], b[key])
    elif isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        assert np.asarray(a).dtype == np.asarray(b).dtype
        np.testing.assert_array_equal(a, b, strict=True)
    else:
        assert type(a) is type(b) and a == b, (a, b)


def random_actions(rng, shape, p_on):
    """Enable flags on with probability p_on, setpoints uniform in [-1, 1], float32 as a learner samples
    them."""
    n = shape[-1] // 2
    flags = np.where(rng.uniform(size=shape[:-1] + (n,)) < p_on, 1.0, -1.0)
    return np.concatenate([flags, rng.uniform(-1.0, 1.0, size=shape[:-1] + (n,))], axis=-1).astype(np.float32)


# ---------------------------------------------------------------------------
# Gymnasium's own checks
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("kwargs", [{}, REALISTIC_TASK, {"plant": "realistic", "reward": ["alpha_h=10"],
                                                         "render_mode": "ansi"}])
def test_gymnasium_env_checker_passes_without_a_warning(kwargs):
    env = gym.make(sim.GYM_ENV_ID, **kwargs)
    with warnings.catch_warnings():
        warnings.simplefilter("error")          # Gymnasium's checker warns through warnings.warn
        check_env(env.unwrapped)


def test_register_twice_is_harmless_and_the_entry_points_are_strings():
    with warnings.catch_warnings():
        warnings.simplefilter("error")          # Gymnasium warns when an id is overridden
        sim.register_gymnasium()
        sim.register_gymnasium()
    spec = gym.spec(sim.GYM_ENV_ID)
    assert spec.entry_point == "gym_env:ChillerPlantGymEnv"
    assert spec.vector_entry_point == "gym_env:VecChillerPlantGymEnv"
    assert spec.max_episode_steps is None       # the env truncates itself, after ScenarioConfig.episode_steps


def test_spaces_are_the_true_ones():
    env = gym.make(sim.GYM_ENV_ID, **REALISTIC_TASK).unwrapped
    n = env.native.n_chillers
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (2 * n,), np.float32)
    space = env.observation_space
    assert space.dtype == np.float64 and space.shape == (env.native.obs_dim,) and space.is_bounded()
    names = sim.observation_names(n)
    bounds = dict(zip(names, zip(space.low, space.high)))
    # 38 .. 75 °F, (T - 42) / 4
    np.testing.assert_allclose(bounds["chilled_water"], (-1.0, 8.25), atol=1e-8)
    np.testing.assert_allclose(bounds["dry_bulb"], (-1.0, 1.0), atol=1e-8)
    np.testing.assert_allclose(bounds["demand"], (0.33, 1.09), atol=1e-8)   # 150 + 140 (4 -+ 2) -+ 10 x 10 kW
    assert all(bounds[f"enabled_{i}"] == pytest.approx((0.0, 1.0), abs=1e-8) for i in range(n))


# ---------------------------------------------------------------------------
# The same episodes as sim's envs, bit for bit
# ---------------------------------------------------------------------------
def test_make_gives_the_native_episode_bit_for_bit():
    env = gym.make(sim.GYM_ENV_ID, **REALISTIC_TASK)
    configs = gym_env.task_configs(**REALISTIC_TASK)
    native = sim.ChillerPlantEnv(*configs)
    rng = np.random.default_rng(0)
    for seed, p_on in ((11, 0.5), (np.int64(12), 0.9)):
        assert_same(env.reset(seed=seed), native.reset(seed=int(seed)))
        for t in range(EPISODE):
            action = random_actions(rng, (4,), p_on)
            ours, theirs = env.step(action), native.step(action)
            # obs, reward, terminated, truncated, info (reward_terms)
            assert_same(ours, theirs)
            assert ours[3] is (t == EPISODE - 1) and ours[2] is False
    with pytest.raises(RuntimeError, match="episode ended"):
        env.step(np.zeros(4, dtype=np.float32))


def test_reset_without_a_seed_draws_the_next_scenario_seed_from_np_random():
    env, again = (gym.make(sim.GYM_ENV_ID).unwrapped for _ in range(2))
    env.reset(seed=5)
    again.reset(seed=5)
    obs, info = env.reset()
    assert_same((obs, info), again.reset())                 # the same stream after the same seed
    assert env.scenario_seed != 5
    assert_same((obs, info), sim.ChillerPlantEnv().reset(seed=env.scenario_seed))   # a native replay
    assert not np.array_equal(obs, env.reset()[0])          # and the stream moves on


def test_make_vec_equals_sim_vector_env_with_next_step_autoreset():
    envs = gym.make_vec(sim.GYM_ENV_ID, num_envs=3, vectorization_mode="vector_entry_point", **REALISTIC_TASK)
    assert envs.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    assert envs.single_observation_space == gym.make(sim.GYM_ENV_ID, **REALISTIC_TASK).observation_space
    assert envs.action_space.shape == (3, 4)
    native = sim.VecChillerPlantEnv(3, *gym_env.task_configs(**REALISTIC_TASK))
    rng = np.random.default_rng(1)
    assert_same(envs.reset(seed=21), native.reset(seed=21))
    for t in range(EPISODE):
        actions = random_actions(rng, (3, 4), 0.6)
        ours = envs.step(actions)
        assert_same(ours, native.step(actions))
        assert ours[3].all() == (t == EPISODE - 1) and not ours[2].any()
    # The next step starts new episodes in every building, ignoring its actions: reward 0, no end flags.
    obs, rewards, terminations, truncations, info = envs.step(np.full((3, 4), np.nan))
    first_seed = envs.unwrapped.scenario_seed
    assert_same((obs, info), native.reset(seed=first_seed))
    assert_same((rewards, terminations, truncations), (np.zeros(3), np.zeros(3, bool), np.zeros(3, bool)))
    for _ in range(3):
        actions = random_actions(rng, (3, 4), 0.6)
        assert_same(envs.step(actions), native.step(actions))


def test_make_vec_with_a_seed_per_building_gives_the_single_envs_episodes():
    envs = gym_env.VecChillerPlantGymEnv(num_envs=2, plant="realistic")
    singles = [gym_env.ChillerPlantGymEnv(plant="realistic") for _ in range(2)]
    obs, _ = envs.reset(seed=[3, 4])
    for b, env in enumerate(singles):
        assert_same(obs[b], env.reset(seed=3 + b)[0])
    actions = random_actions(np.random.default_rng(2), (2, 4), 0.5)
    obs = envs.step(actions)[0]
    for b, env in enumerate(singles):
        assert_same(obs[b], env.step(actions[b])[0])


# ---------------------------------------------------------------------------
# The keyword arguments: what they take, and our errors
# ---------------------------------------------------------------------------
def test_reward_overrides_take_a_dict_strings_or_a_config_alike():
    expected = sim.RewardConfig(alpha_h=10.0, alpha_c=0.5, n_desired=2)
    for reward in ({"alpha_h": 10, "alpha_c": np.float32(0.5)}, ["alpha_h=10", "alpha_c=0.5"],
                   sim.RewardConfig(alpha_h=10.0, alpha_c=0.5)):
        env = gym_env.ChillerPlantGymEnv(plant=dataclasses.replace(sim.PlantConfig(), n_chillers=3),
                                         reward=reward, n_desired=2)
        assert env.native.reward_config == expected
    assert gym_env.reward_config("alpha_h=3").alpha_h == 3.0
    env = gym_env.ChillerPlantGymEnv(scenario={"episode_steps": 2, "dry_bulb_amplitude_max_f": 5.0})
    assert env.native.scenario == sim.ScenarioConfig(episode_steps=2, dry_bulb_amplitude_max_f=5.0)


@pytest.mark.parametrize("kwargs,message", [
    ({"plant": "paperr"}, r"unknown plant preset 'paperr'; the presets are \['paper', 'realistic'\]"),
    ({"plant": {"n_chillers": 2}}, "plant must be a sim.plant_preset name"),
    ({"reward": {"alpha_hh": 10}},
     r"reward: unknown RewardConfig field 'alpha_hh'; the fields are alpha_h, "),
    ({"reward": {"n_desired": 2}}, r"\(n_desired: use the n_desired argument\)"),
    ({"reward": {"alpha_h": float("nan")}},
     r"RewardConfig.alpha_h must be a finite number >= 0 and <= 1e\+06, got nan"),
    ({"reward": {"alpha_h": True}}, r"reward: RewardConfig.alpha_h must be a number, got 'True'"),
    ({"reward": ["alpha_h"]}, r"reward takes KEY=VALUE .*\(no '='\)"),
    ({"reward": ["alpha_h=1", "alpha_h=2"]}, "RewardConfig.alpha_h is given twice"),
    ({"reward": 10}, "reward must be None, a dict"),
    ({"n_desired": 3}, r"RewardConfig.n_desired must be in 0..2"),
    ({"scenario": {"episode_step": 10}}, r"scenario: unknown ScenarioConfig fields \['episode_step'\]"),
    ({"scenario": {"episode_steps": 0}}, "ScenarioConfig.episode_steps must be an integer"),
    ({"render_mode": "human"}, r"render_mode must be None or one of \['ansi'\], got 'human'"),
])
def test_bad_keyword_arguments_give_our_clear_value_errors(kwargs, message):
    with pytest.raises(ValueError, match=message):
        gym_env.ChillerPlantGymEnv(**kwargs)
    with pytest.raises(ValueError, match=message):
        gym_env.VecChillerPlantGymEnv(num_envs=2, **kwargs)
    with warnings.catch_warnings(), pytest.raises(ValueError, match=message):
        # gym.make warns of a render_mode not in metadata, then makes our env
        warnings.simplefilter("ignore")
        gym.make(sim.GYM_ENV_ID, **kwargs)


def test_reset_rejects_an_amplitude_outside_the_space_and_sims_own_errors_pass_through():
    env = gym_env.ChillerPlantGymEnv()
    with pytest.raises(ValueError, match=r"dry_bulb_amplitude_max_f \(10 °F\), the range observation_space"):
        env.reset(seed=0, options={"dry_bulb_amplitude_f": 20.0})
    with pytest.raises(ValueError, match="unknown reset options"):
        env.reset(seed=0, options={"velocity": 1.0})
    with pytest.raises(ValueError, match="seed must be None or an integer >= 0"):
        env.reset(seed=-1)
    obs, _ = env.reset(seed=0, options={"dry_bulb_amplitude_f": 10.0})
    assert obs in env.observation_space


# ---------------------------------------------------------------------------
# Every observation inside observation_space; render
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("plant", ["paper", "realistic"])
def test_every_observation_of_many_random_episodes_lies_in_the_space(plant):
    """32 buildings x 4 episodes, each episode with its own share of chillers asked on (none .. all, the
    extremes drive the loop toward the return air and the setpoints' ends), amplitudes at both ends too."""
    envs = gym_env.VecChillerPlantGymEnv(num_envs=32, plant=plant)
    low, high = envs.single_observation_space.low, envs.single_observation_space.high
    rng = np.random.default_rng(3)
    for episode, options in enumerate([None, {"dry_bulb_amplitude_f": 10.0}, {"dry_bulb_amplitude_f": 0.0},
                                       None]):
        obs, _ = envs.reset(seed=100 + episode, options=options)
        p_on = rng.uniform(size=(32, 1)) ** 2 if episode % 2 else np.linspace(0.0, 1.0, 32)[:, None]
        seen = [obs]
        for _ in range(EPISODE):
            obs = envs.step(random_actions(rng, (32, 4), p_on))[0]
            seen.append(obs)
        seen = np.stack(seen)
        outside = (seen < low) | (seen > high)
        assert not outside.any(), sorted({sim.observation_names(2)[i] for i in np.nonzero(outside)[2]})
        assert obs in envs.observation_space
    span = seen.max(axis=(0, 1)) - seen.min(axis=(0, 1))
    assert span[sim.observation_names(2).index("chilled_water")] > 1.0    # the loop did wander


def test_render_ansi_is_one_line_of_the_state():
    env = gym.make(sim.GYM_ENV_ID, render_mode="ansi")
    with pytest.raises(gym.error.ResetNeeded):          # Gymnasium's order check, before ours
        env.render()
    env.reset(seed=0)
    line = env.render()
    assert isinstance(line, str) and "\n" not in line and line.startswith("step   0/144 | supply  ")
    env.step(np.array([1.0, 1.0, 0.0, 0.0], dtype=np.float32))
    assert "| on 11 | setpoints 42.0 42.0 °F | reward " in env.render()
    envs = gym_env.VecChillerPlantGymEnv(num_envs=2, render_mode="ansi")
    envs.reset(seed=0)
    assert len(envs.render()) == 2 and all(line.startswith("step   0/144") for line in envs.render())
    quiet = gym_env.ChillerPlantGymEnv()
    quiet.reset(seed=0)
    with pytest.warns(UserWarning, match="without a render_mode"):
        assert quiet.render() is None


def test_the_sb3_example_controller_is_a_baselines_controller():
    """docs/sb3_controller.py's wrapper, around a stand-in for an SB3 model (no SB3 or torch needed here)."""
    import importlib.util
    import pathlib
    path = pathlib.Path(__file__).resolve().parents[1] / "docs" / "sb3_controller.py"
    spec = importlib.util.spec_from_file_location("sb3_controller", path)
    example = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(example)

    class OneChillerAtMidSetpoint:        # SB3's predict: (action, state), a float32 action in [-1, 1]
        def predict(self, obs, deterministic=False):
            assert deterministic and obs.shape == (23,) and obs.dtype == np.float64
            return np.array([1.0, -1.0, 0.0, 0.0], dtype=np.float32), None

    configs = gym_env.task_configs(**example.TASK)
    controller = example.SB3Controller(OneChillerAtMidSetpoint(), *configs)
    result = example.baselines.evaluate(controller, [10000, 10001])          # on the controller's own task
    assert result["mean"]["chiller_starts"] == 0.0 and result["mean"]["handovers"] == 0.0
    with pytest.raises(FileNotFoundError, match="train one with"):
        example.make_controller(pathlib.Path("no/such/model.zip"))
