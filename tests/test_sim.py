"""The simulator: calibration invariants I1-I7, the exact task reward, the API and its errors."""
import copy
import dataclasses
import inspect
import math
from typing import Protocol

import numpy as np
import pytest

import baselines
import sim
from helpers import OPTIONS, SEEDS, run_episode

STEP_H = sim.PlantConfig().step_s / 3600.0


# ---------------------------------------------------------------------------
# Calibration invariants (each over >= 20 scenario seeds incl. amplitudes 1 and 10 °F)
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("seed,options", list(zip(SEEDS, OPTIONS)))
def test_i1_no_chiller_exceeds_60F_within_an_hour(seed, options):
    result = run_episode(baselines.FeedbackPolicy(n_on=0), seed, options)
    steps_to_60 = int(np.argmax(result["temperature"] > 60.0)) + 1
    assert result["temperature"].max() > 60.0
    assert steps_to_60 <= 12, f"took {steps_to_60} steps (> 1 h) to pass 60 °F"


def test_i1_supply_temperature_rises_toward_return_air_never_beyond():
    plant = sim.PlantConfig()
    env = sim.ChillerPlantEnv(scenario=sim.ScenarioConfig(episode_steps=2000))
    env.reset(seed=3)
    temps = []
    for _ in range(2000):
        temps.append(env.step(-np.ones(4))[4]["temperature_f"])
    temps = np.array(temps)
    assert temps.max() <= plant.return_air_f
    assert temps[-1] > plant.return_air_f - 0.5          # it gets there
    assert np.all(np.diff(temps[10:]) >= -1e-9)          # and keeps rising (no cooling at all)


@pytest.mark.parametrize("seed,options", list(zip(SEEDS, OPTIONS)))
def test_i2_one_chiller_with_feedback_holds_the_band(seed, options):
    result = run_episode(baselines.FeedbackPolicy(n_on=1), seed, options)
    assert result["violations"] == 0
    assert result["in_band"] >= 0.95
    assert result["starts"] == 0


def test_i3_two_chillers_cost_at_least_10_percent_more():
    ratios = []
    for seed, options in zip(SEEDS, OPTIONS):
        one = run_episode(baselines.FeedbackPolicy(n_on=1), seed, options)
        two = run_episode(baselines.FeedbackPolicy(n_on=2), seed, options)
        # the same temperatures: both in band, same mean
        assert two["in_band"] >= 0.95 and one["in_band"] >= 0.95
        assert abs(two["temperature"].mean() - one["temperature"].mean()) < 0.5
        ratios.append(two["energy_kwh"] / one["energy_kwh"])
    assert min(ratios) >= 1.10, ratios


def test_i4_swapping_every_5_minutes_costs_25_percent_more_than_every_4_hours():
    ratios = []
    for seed, options in zip(SEEDS, OPTIONS):
        fast = run_episode(baselines.FeedbackPolicy(n_on=1, swap_every=1), seed, options)
        slow = run_episode(baselines.FeedbackPolicy(n_on=1, swap_every=48), seed, options)
        assert fast["violations"] == 0 and slow["violations"] == 0
        assert abs(fast["temperature"].mean() - slow["temperature"].mean()) < 0.5
        assert fast["starts"] == 143 and slow["starts"] == 2
        ratios.append(fast["energy_kwh"] / slow["energy_kwh"])
    assert min(ratios) >= 1.25, ratios


def test_i5_power_is_monotone_in_setpoint_and_condenser_at_fixed_load():
    # Over the whole operating envelope: setpoints 38..46 °F; condenser water = dry bulb (80 ± 10 °F) + 5 °F.
    plant, scenario = sim.PlantConfig(), sim.ScenarioConfig()
    low = scenario.dry_bulb_mean_f - scenario.dry_bulb_amplitude_max_f + plant.condenser_offset_f
    high = scenario.dry_bulb_mean_f + scenario.dry_bulb_amplitude_max_f + plant.condenser_offset_f
    setpoint = np.linspace(plant.setpoint_min_f, plant.setpoint_max_f, 81)[:, None, None]
    condenser = np.linspace(low, high, 61)[None, :, None]
    load = np.linspace(0.0, 1300.0, 53)[None, None, :]
    power = sim.chiller_power_kw(load, setpoint, condenser, plant)
    assert np.all(np.diff(power, axis=0) <= 1e-9), "a lower setpoint drew less power"
    assert np.all(np.diff(power, axis=1) >= -1e-9), "a hotter condenser drew less power"


def _steady_power(setpoint_f, dry_bulb_mean_f):
    """Power after an hour at a constant load (no waves, load independent of the dry bulb)."""
    scenario = sim.ScenarioConfig(velocity_amplitude_m_s=0.0, dry_bulb_amplitude_min_f=0.0,
                                  dry_bulb_amplitude_max_f=0.0, dry_bulb_mean_f=dry_bulb_mean_f,
                                  load_kw_per_f=0.0)
    env = sim.ChillerPlantEnv(scenario=scenario)
    env.reset(seed=0)
    action = baselines.make_action([True, False], setpoint_f, env.plant)
    for _ in range(12):
        info = env.step(action)[4]
    return info["power_kw"]


def test_i5_in_the_env_steady_power_follows_setpoint_and_dry_bulb():
    by_setpoint = [_steady_power(sp, 80.0) for sp in (38.0, 40.0, 42.0, 44.0, 46.0)]
    assert all(a >= b for a, b in zip(by_setpoint, by_setpoint[1:])), by_setpoint
    by_dry_bulb = [_steady_power(42.0, db) for db in (70.0, 80.0, 90.0)]
    assert all(a <= b for a, b in zip(by_dry_bulb, by_dry_bulb[1:])), by_dry_bulb


@pytest.mark.parametrize("seed", range(20))
def test_i6_energy_balance_every_step(seed):
    env = sim.ChillerPlantEnv()
    rng = np.random.default_rng(seed)
    info = env.reset(seed=seed)[1]
    heat_capacity = env.plant.loop_heat_capacity_kj_per_f
    dt = env.plant.step_s
    for _ in range(144):
        water_before = info["chilled_water_f"]
        info = env.step(rng.uniform(-1, 1, 4))[4]
        stored_kj = heat_capacity * (info["chilled_water_f"] - water_before)
        load_kj, removed_kj = info["load_kw"] * dt, info["heat_removed_kw"] * dt
        scale = max(abs(load_kj), abs(stored_kj), 1.0)
        assert abs(removed_kj - (load_kj - stored_kj)) <= 1e-6 * scale


def test_i7_heuristic_violates_and_cycles_where_feedback_does_not():
    hbp_bad = 0
    for seed in SEEDS:
        hbp = run_episode(baselines.HeuristicPolicy(), seed)
        feedback = run_episode(baselines.FeedbackPolicy(), seed)
        hbp_bad += hbp["violations"] >= 1 and hbp["starts"] >= 1
        assert feedback["violations"] == 0 and feedback["starts"] == 0
    assert hbp_bad >= 11, f"HBP violated and started a chiller in only {hbp_bad} of 20 seeds"


def test_one_start_costs_at_least_ten_minutes_of_the_heaviest_chiller():
    plant = sim.PlantConfig()
    heaviest_kw = 0.0
    for setpoint in np.linspace(38, 46, 9):
        for condenser in np.linspace(75, 95, 21):
            capacity = sim.chiller_capacity_kw(setpoint, condenser, plant)
            heaviest_kw = max(heaviest_kw, sim.chiller_power_kw(capacity, setpoint, condenser, plant))
    assert plant.startup_energy_kwh >= heaviest_kw * 10.0 / 60.0


def test_reference_calibration_ranges():
    plant = sim.PlantConfig()
    rated = sim.chiller_capacity_kw(44.0, 85.0, plant)   # 6.67 °C / 29.4 °C, the curves' reference point
    assert 1000.0 <= rated <= 1210.0   # "about 1,000-1,200 kW"; CAPFT is 1.003 at its reference point
    cop = rated / (sim.chiller_power_kw(rated, 44.0, 85.0, plant) - plant.aux_kw_per_chiller)
    assert 4.5 <= cop <= 6.0
    env = sim.VecChillerPlantEnv(64)
    env.reset(seed=0)
    demand = [env.step(-np.ones((64, 4)))[4]["demand_kw"] for _ in range(144)]
    assert 300.0 <= np.min(demand) and np.max(demand) <= 1150.0
    assert np.percentile(demand, 5) <= 450.0 and np.percentile(demand, 95) >= 950.0


# ---------------------------------------------------------------------------
# The task reward: exact values
# ---------------------------------------------------------------------------
def test_entropy_one_two_and_unequal_chillers():
    assert sim.balance_entropy(np.array([[0, 0]]))[0] == 0.0
    assert sim.balance_entropy(np.array([[7, 0]]))[0] == 0.0        # one chiller has run
    assert sim.balance_entropy(np.array([[5, 5]]))[0] == pytest.approx(1.0, abs=1e-15)
    unequal = -(0.25 * math.log(0.25) + 0.75 * math.log(0.75)) / math.log(2)  # 0.8112781...
    assert sim.balance_entropy(np.array([[1, 3]]))[0] == pytest.approx(unequal, rel=1e-12)
    assert sim.balance_entropy(np.array([[2, 2, 2]]))[0] == pytest.approx(1.0, abs=1e-15)
    assert sim.balance_entropy(np.array([[4]]))[0] == 0.0           # a plant of one chiller


def test_reward_terms_hand_computed():
    reward_config = sim.RewardConfig()
    enabled = np.array([[True, False], [True, True], [False, False]])
    on_time = np.array([[3, 3], [1, 3], [0, 0]])
    power = np.array([250.0, 1000.0, 0.0])
    temperature = np.array([58.0, 52.5, 55.0])
    terms = sim.reward_terms(enabled, on_time, power, temperature, reward_config)
    h = -(0.25 * math.log(0.25) + 0.75 * math.log(0.75)) / math.log(2)
    np.testing.assert_allclose(terms["balance"], [30.0, 30.0 * h**5, 0.0], rtol=1e-12)
    np.testing.assert_array_equal(terms["onoff"], [0.0, -25.0, -25.0])
    np.testing.assert_allclose(terms["power"], [4.0 * 0.8**2, 4.0 * 0.5**2, 4.0], rtol=1e-12)
    np.testing.assert_allclose(terms["temperature"], [-2.0, -0.5, 0.0], rtol=1e-12)


def test_env_reward_is_the_sum_of_its_terms_computed_from_the_state_after_the_step():
    env = sim.ChillerPlantEnv()
    rng = np.random.default_rng(1)
    env.reset(seed=1)
    for _ in range(144):
        _, reward, _, _, info = env.step(rng.uniform(-1, 1, 4))
        terms = info["reward_terms"]
        assert reward == pytest.approx(sum(terms.values()), abs=1e-12)
        again = sim.reward_terms(info["enabled"][None], info["on_time_steps"][None],
                                 np.array([info["power_kw"]]), np.array([info["temperature_f"]]),
                                 env.reward_config)
        for key in terms:
            assert terms[key] == pytest.approx(again[key][0], rel=1e-12, abs=1e-12)


def test_on_time_counts_this_step_and_startup_is_in_power():
    env = sim.ChillerPlantEnv()
    env.reset(seed=0)
    plant = env.plant
    info = env.step(baselines.make_action([True, True], 42.0, plant))[4]   # chiller 2 starts
    np.testing.assert_array_equal(info["on_time_steps"], [1, 1])
    assert info["startup_kw"] == pytest.approx(plant.startup_energy_kwh * 3600.0 / plant.step_s)
    assert info["power_kw"] > info["startup_kw"]
    assert info["reward_terms"]["balance"] == pytest.approx(30.0)           # equal on-time: h = 1
    assert info["reward_terms"]["onoff"] == -25.0                           # n_e = 2 != n_d = 1
    info = env.step(baselines.make_action([True, True], 42.0, plant))[4]
    assert info["startup_kw"] == 0.0


# ---------------------------------------------------------------------------
# API, starting state and errors
# ---------------------------------------------------------------------------
def test_api_shapes_info_and_episode_end():
    env = sim.ChillerPlantEnv()
    obs, info = env.reset(seed=0)
    assert obs.shape == (env.obs_dim,) == (len(sim.observation_names(2)),) == (11 + 6 * 2,)
    keys = {"temperature_f", "power_kw", "startup_kw", "enabled", "setpoints_f", "n_enabled", "on_time_steps",
            "load_kw", "dry_bulb_f", "time_step", "reward_terms"}
    assert keys <= set(info)
    assert set(info["reward_terms"]) == {"balance", "onoff", "power", "temperature"}
    for t in range(1, 145):
        obs, reward, terminated, truncated, info = env.step(np.zeros(4))
        assert isinstance(reward, float) and np.isfinite(obs).all()
        assert terminated is False and truncated is (t == 144) and info["time_step"] == t
    with pytest.raises(RuntimeError, match="ended"):
        env.step(np.zeros(4))


def test_starting_state_is_normal_operation():
    for seed in SEEDS:
        obs, info = sim.ChillerPlantEnv().reset(seed=seed)
        np.testing.assert_array_equal(info["enabled"], [True, False])
        np.testing.assert_array_equal(info["on_time_steps"], [0, 0])
        assert 38.0 <= info["setpoints_f"][0] <= 46.0
        assert 53.0 <= info["temperature_f"] <= 57.0
        assert info["heat_removed_kw"] == pytest.approx(info["load_kw"])


def test_observation_matches_its_table():
    env = sim.ChillerPlantEnv()
    env.reset(seed=2)
    names = sim.observation_names(2)
    for _ in range(30):
        obs, _, _, _, info = env.step(np.array([1.0, 1.0, 0.3, -0.2]))
    ob = dict(zip(names, obs))
    assert ob["time_fraction"] == pytest.approx(30 / 144)
    assert ob["temperature"] == pytest.approx((info["temperature_f"] - 55.0) / 5.0)
    assert ob["chilled_water"] == pytest.approx((info["chilled_water_f"] - 42.0) / 4.0)
    assert ob["power"] == pytest.approx(info["power_kw"] / 1000.0)
    assert ob["n_enabled_fraction"] == 1.0 and ob["enabled_0"] == 1.0 and ob["enabled_1"] == 1.0
    assert ob["on_time_fraction_1"] == pytest.approx(30 / 144)
    assert ob["since_switch_1"] == pytest.approx(30 * 5 / 240)   # switched on 30 steps ago, / 4 h
    assert ob["setpoint_0"] == pytest.approx(0.3) and ob["setpoint_1"] == pytest.approx(-0.2)
    # default plant: nothing to wait for
    assert ob["since_start_0"] == 1.0 and ob["lockout_0"] == 0.0
    assert ob["velocity_phase_sin"] ** 2 + ob["velocity_phase_cos"] ** 2 == pytest.approx(1.0)
    # the next step's demand is what the observation announced
    next_demand = env.step(np.zeros(4))[4]["demand_kw"]
    assert ob["demand"] == pytest.approx(next_demand / 1000.0)


def test_scenario_follows_the_paper_sines():
    scenario = sim.ScenarioConfig()
    params = sim.draw_scenario(np.random.default_rng(0), scenario, num_envs=50)
    assert np.all((params[:, 1] >= 1.0) & (params[:, 1] <= 10.0))
    minutes = np.arange(0, 721, 5.0)[:, None]
    velocity, dry_bulb, demand = sim.scenario_at(params, minutes, scenario)
    np.testing.assert_allclose(velocity, 4.0 + 2.0 * np.sin(params[:, 0] + 2 * np.pi * minutes / 400.0),
                               atol=1e-12)
    np.testing.assert_allclose(dry_bulb,
                               80.0 + params[:, 1] * np.sin(params[:, 2] + 2 * np.pi * minutes / 200.0),
                               atol=1e-12)
    np.testing.assert_allclose(demand, 150.0 + 140.0 * velocity + 10.0 * (dry_bulb - 80.0), atol=1e-9)


def test_out_of_range_actions_are_clipped():
    a, b = sim.ChillerPlantEnv(), sim.ChillerPlantEnv()
    a.reset(seed=4)
    b.reset(seed=4)
    info_a = a.step(np.array([7.0, -3.0, 5.0, -9.0]))[4]
    info_b = b.step(np.array([1.0, -1.0, 1.0, -1.0]))[4]
    np.testing.assert_array_equal(info_a["setpoints_f"], [46.0, 38.0])
    assert info_a["temperature_f"] == info_b["temperature_f"]


@pytest.mark.parametrize("action,match", [
    (np.zeros(3), r"shape \(4,\)"),
    (np.zeros((1, 4)), r"shape \(4,\)"),
    (np.array([0.0, np.nan, 0.0, 0.0]), "finite"),
    (np.array([0.0, 0.0, np.inf, 0.0]), "finite"),
    (np.array([1.0, -1.0, 0.0, np.nan]), "finite"),     # the setpoint of chiller 1, which is off
])
def test_bad_actions_raise_and_change_nothing(action, match):
    env = sim.ChillerPlantEnv()
    env.reset(seed=0)
    before = copy.deepcopy(env)
    with pytest.raises(ValueError, match=match):
        env.step(action)
    assert env.t == 0
    np.testing.assert_array_equal(env.step(np.zeros(4))[0], before.step(np.zeros(4))[0])


def test_vec_env_bad_action_shape():
    env = sim.VecChillerPlantEnv(3)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"shape \(3, 4\)"):
        env.step(np.zeros((2, 4)))


def test_step_before_reset_raises():
    with pytest.raises(RuntimeError, match="reset"):
        sim.ChillerPlantEnv().step(np.zeros(4))


@pytest.mark.parametrize("make,match", [
    (lambda: sim.ChillerPlantEnv(reward=sim.RewardConfig(n_desired=3)), "n_desired must be in 0..2"),
    (lambda: sim.PlantConfig(setpoint_min_f=46.0, setpoint_max_f=38.0), "setpoint_min_f < setpoint_max_f"),
    (lambda: sim.PlantConfig(n_chillers=0), "n_chillers"),
    (lambda: sim.PlantConfig(rated_capacity_kw=-5.0), "rated_capacity_kw"),
    (lambda: sim.PlantConfig(soft_load_s=-60.0), "soft_load_s"),
    (lambda: sim.PlantConfig(prestart_s=float("nan")), "prestart_s"),
    (lambda: sim.PlantConfig(min_start_to_start_s=1e9), "min_start_to_start_s"),
    (lambda: sim.ScenarioConfig(dry_bulb_amplitude_min_f=-1.0), "dry_bulb_amplitude_min_f"),
    (lambda: sim.ScenarioConfig(dry_bulb_amplitude_min_f=10.0, dry_bulb_amplitude_max_f=1.0),
     "dry-bulb amplitude"),
    (lambda: sim.ScenarioConfig(velocity_amplitude_m_s=-2.0), "velocity_amplitude_m_s"),
    (lambda: sim.ScenarioConfig(episode_steps=0), "episode_steps"),
    (lambda: sim.RewardConfig(band_low_f=57.0, band_high_f=53.0), "band_low_f < band_high_f"),
    (lambda: sim.RewardConfig(alpha_h=-1.0), "alpha_h"),
    (lambda: sim.VecChillerPlantEnv(0), "num_envs"),
    (lambda: sim.ChillerPlantEnv().reset(options={"dry_bulb_amplitude_f": -2.0}), "dry_bulb_amplitude_f"),
    (lambda: sim.ChillerPlantEnv().reset(options={"weather": 1}), "unknown reset options"),
])
def test_invalid_configs_raise_value_error_naming_the_field(make, match):
    with pytest.raises(ValueError, match=match):
        make()


# ---------------------------------------------------------------------------
# Determinism, batching and copies
# ---------------------------------------------------------------------------
def _trajectory(env, seed, actions):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for a in actions:
        obs, reward, _, _, info = env.step(a)
        out += [obs, np.array([reward, info["power_kw"], info["temperature_f"]])]
    return np.concatenate([np.ravel(x) for x in out])


def test_same_seed_same_trajectory_bit_for_bit():
    actions = np.random.default_rng(0).uniform(-1, 1, (144, 4))
    first = _trajectory(sim.ChillerPlantEnv(), 11, actions)
    second = _trajectory(sim.ChillerPlantEnv(), 11, actions)
    np.testing.assert_array_equal(first, second)
    assert not np.array_equal(first, _trajectory(sim.ChillerPlantEnv(), 12, actions))


def test_vector_env_buildings_match_single_envs():
    seeds = [3, 8, 21]
    rng = np.random.default_rng(5)
    actions = rng.uniform(-1, 1, (144, 3, 4))
    vec = sim.VecChillerPlantEnv(3)
    obs, _ = vec.reset(seed=seeds)
    singles = [sim.ChillerPlantEnv() for _ in seeds]
    single_obs = [env.reset(seed=s)[0] for env, s in zip(singles, seeds)]
    np.testing.assert_allclose(obs, np.stack(single_obs), rtol=1e-12, atol=1e-12)
    for t in range(144):
        obs, reward, _, truncated, info = vec.step(actions[t])
        for b, env in enumerate(singles):
            s_obs, s_reward, _, s_truncated, s_info = env.step(actions[t, b])
            np.testing.assert_allclose(obs[b], s_obs, rtol=1e-10, atol=1e-10)
            assert reward[b] == pytest.approx(s_reward, rel=1e-10, abs=1e-10)
            np.testing.assert_array_equal(info["enabled"][b], s_info["enabled"])
            assert truncated[b] == s_truncated


def test_vector_env_int_seed_is_deterministic():
    a, b = sim.VecChillerPlantEnv(8), sim.VecChillerPlantEnv(8)
    np.testing.assert_array_equal(a.reset(seed=5)[0], b.reset(seed=5)[0])
    assert not np.array_equal(a.reset(seed=5)[0], a.reset(seed=6)[0])


def test_deepcopy_steps_identically():
    env = sim.ChillerPlantEnv()
    env.reset(seed=9)
    rng = np.random.default_rng(0)
    for _ in range(40):
        env.step(rng.uniform(-1, 1, 4))
    clone = copy.deepcopy(env)
    for _ in range(104):
        a = rng.uniform(-1, 1, 4)
        np.testing.assert_array_equal(env.step(a)[0], clone.step(a)[0])


# ---------------------------------------------------------------------------
# The action encoding, in one place
# ---------------------------------------------------------------------------
def test_encode_then_decode_round_trips_and_the_env_reads_actions_the_same_way():
    plant = sim.PlantConfig()
    enabled = np.array([[True, False], [False, True], [True, True]])
    setpoints = np.array([[38.0, 46.0], [41.0, 43.5], [50.0, 30.0]])   # the last row is outside 38..46
    action = sim.encode_action(enabled, setpoints, plant)
    assert action.shape == (3, 4)
    np.testing.assert_array_equal(action[:, :2], np.where(enabled, 1.0, -1.0))
    back_enabled, back_setpoints = sim.decode_action(action, plant)
    np.testing.assert_array_equal(back_enabled, enabled)
    np.testing.assert_allclose(back_setpoints, np.clip(setpoints, 38.0, 46.0), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(sim.encode_action([True, False], 42.0, plant), [1.0, -1.0, 0.0, 0.0])
    env = sim.VecChillerPlantEnv(3)
    env.reset(seed=0)
    raw = np.random.default_rng(0).uniform(-2, 2, (3, 4))
    info = env.step(raw)[4]
    decoded_enabled, decoded_setpoints = sim.decode_action(raw, plant)
    np.testing.assert_array_equal(info["requested"], decoded_enabled)
    np.testing.assert_array_equal(info["setpoints_f"], decoded_setpoints)


@pytest.mark.parametrize("setpoints", [float("nan"), [41.0, float("nan")], float("inf")])
def test_encode_action_refuses_a_setpoint_that_is_not_a_number(setpoints):
    """np.clip passed a NaN setpoint on into a NaN action (the env then refused it, naming the action)."""
    with pytest.raises(ValueError, match=r"setpoints_f must be finite numbers \(°F; outside 38..46"):
        sim.encode_action([True, False], setpoints, sim.PlantConfig())
    with pytest.raises(ValueError, match="setpoints_f must be finite"):
        baselines.make_action([True, False], setpoints, sim.PlantConfig())


def test_encode_and_decode_check_the_number_of_chillers():
    plant = sim.PlantConfig()
    with pytest.raises(ValueError, match="n_chillers"):
        sim.encode_action([True, False, True], 42.0, plant)
    with pytest.raises(ValueError, match="n_chillers"):
        sim.decode_action(np.zeros(3), plant)


# ---------------------------------------------------------------------------
# The default plant's physics is pinned: these are the values of the code before
# start-up physics existed (commit 485d162), recorded with NumPy 2 on glibc's libm.
# Bit for bit is promised within one environment (the same-seed tests here and above);
# across NumPy and libm versions sin, cos, exp and sums may differ in the last ulp
# (NumPy 1.24.4 gives 711.1345661835546 for ...547 below), and 144 steps carry such
# a difference through, so the pinned sums are compared to a relative 1e-12: ~4,500
# ulps at these magnitudes, far below any change of the physics (a 1e-9 change of one
# constant moves them by more).
# ---------------------------------------------------------------------------
OLD_OBSERVATION = ["time_fraction", "demand", "dry_bulb", "velocity_phase_sin", "velocity_phase_cos",
                   "dry_bulb_wave_sin", "dry_bulb_wave_cos", "temperature", "chilled_water", "power",
                   "n_enabled_fraction", "enabled_0", "enabled_1", "on_time_fraction_0", "on_time_fraction_1",
                   "since_switch_0", "since_switch_1", "setpoint_0", "setpoint_1"]
# seed -> sums over 144 random-action steps of temperature_f, power_kw, reward, and index-weighted old obs
PINNED = {0: (7980.104633456599, 68944.26476581072, 711.1345661835547, 6818.96522523603),
          1: (7932.706524734227, 73290.93677989415, 269.9619886876952, 5657.713379307768),
          2: (7615.695960633564, 70492.20573585882, 1844.1902725455388, 4871.175093609121)}
PINNED_VEC = ([7873.886864002551, 7806.200691912964, 8005.382209397007],
              [73016.35436603647, 72473.85942502876, 68111.01103629886],
              [1592.0901454838693, 1150.3936631259992, 508.95906031921726])
PINNED_RTOL = 1e-12   # last-ulp differences between NumPy / libm versions (see above), nothing more


def _pinned_trajectory(seed, plant=None):
    """The sums PINNED holds, of one env run for 144 random-action steps from ``seed``."""
    env = sim.ChillerPlantEnv(plant)
    obs, _ = env.reset(seed=seed)
    index = [sim.observation_names(2).index(name) for name in OLD_OBSERVATION]
    rng = np.random.default_rng(100 + seed)
    temps, powers, rewards, observed = [], [], [], [obs[index]]
    for _ in range(144):
        obs, reward, _, _, info = env.step(rng.uniform(-1, 1, 4))
        temps.append(info["temperature_f"])
        powers.append(info["power_kw"])
        rewards.append(reward)
        observed.append(obs[index])
    return (float(np.sum(temps)), float(np.sum(powers)), float(np.sum(rewards)),
            float(np.sum(np.array(observed) * np.arange(1, 20))))


def _pinned_vector_trajectory(plant=None):
    """The sums PINNED_VEC holds, of three buildings run together for 144 random-action steps."""
    env = sim.VecChillerPlantEnv(3, plant)
    env.reset(seed=[5, 6, 7])
    rng = np.random.default_rng(42)
    temps, powers, rewards = [], [], []
    for _ in range(144):
        _, reward, _, _, info = env.step(rng.uniform(-1, 1, (3, 4)))
        temps.append(info["temperature_f"])
        powers.append(info["power_kw"])
        rewards.append(reward)
    return tuple([float(x) for x in np.sum(values, axis=0)] for values in (temps, powers, rewards))


@pytest.mark.parametrize("seed", sorted(PINNED))
def test_default_plant_trajectories_match_the_pinned_ones(seed):
    got = _pinned_trajectory(seed)
    np.testing.assert_allclose(got, PINNED[seed], rtol=PINNED_RTOL, atol=0)
    assert _pinned_trajectory(seed) == got                 # bit for bit within this environment


def test_default_plant_vector_trajectories_match_the_pinned_ones():
    got = _pinned_vector_trajectory()
    np.testing.assert_allclose(np.array(got), np.array(PINNED_VEC), rtol=PINNED_RTOL, atol=0)
    assert _pinned_vector_trajectory() == got              # bit for bit within this environment


def test_the_pinned_tolerance_still_sees_a_change_of_the_physics():
    """rtol 1e-12 hides last-ulp differences only: a 1e-9 relative change of one constant is caught."""
    changed = sim.PlantConfig(rated_cop=5.5 * (1 + 1e-9))
    with pytest.raises(AssertionError):
        np.testing.assert_allclose(_pinned_trajectory(0, changed), PINNED[0], rtol=PINNED_RTOL, atol=0)
    with pytest.raises(AssertionError):
        np.testing.assert_allclose(np.array(_pinned_vector_trajectory(changed)), np.array(PINNED_VEC),
                                   rtol=PINNED_RTOL, atol=0)


# ---------------------------------------------------------------------------
# Start-up physics and the plant presets
# ---------------------------------------------------------------------------
REALISTIC = sim.plant_preset("realistic")
ON, OFF = True, False


def _act(env, enabled, setpoint_f=42.0):
    return env.step(sim.encode_action(np.array(enabled), setpoint_f, env.plant))[4]


def test_presets_paper_is_the_default_and_unknown_names_are_listed():
    assert sim.PLANT_PRESETS == ("paper", "realistic")
    assert sim.plant_preset("paper") == sim.PlantConfig()
    assert REALISTIC.prestart_s > 0 and REALISTIC.soft_load_s > REALISTIC.step_s
    assert REALISTIC.min_start_to_start_s >= 3 * REALISTIC.step_s
    with pytest.raises(ValueError, match="paper.*realistic"):
        sim.plant_preset("nosuch")


def test_default_start_up_profile_is_the_old_one_minute_ramp():
    capacity, compressor = sim.start_up_profile(sim.PlantConfig())
    assert capacity == [1.0 - 60.0 / (2 * 300.0), 1.0] and compressor == [1.0, 1.0]


def test_realistic_profile_is_the_mean_of_prestart_then_linear_soft_load():
    capacity, compressor = sim.start_up_profile(REALISTIC)
    # P = 60 s, L = 600 s: f(t) = clip((t - 60) / 600, 0, 1), averaged over each 300-s step.
    expected = [48.0 / 300.0, 195.0 / 300.0, 297.0 / 300.0, 1.0]
    np.testing.assert_allclose(capacity, expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(compressor, [240.0 / 300.0, 1.0, 1.0, 1.0], rtol=0, atol=1e-12)


@pytest.mark.parametrize("plant", [REALISTIC, sim.PlantConfig(prestart_s=100.0, soft_load_s=1000.0)])
def test_capacity_is_below_full_during_soft_load_and_full_after_it(plant):
    env = sim.ChillerPlantEnv(plant)
    env.reset(seed=0)
    fractions = [_act(env, [OFF, ON])["capacity_fraction"] for _ in range(8)]   # chiller 1 starts at t = 0
    running = np.array([f[1] for f in fractions])
    steps_to_full = math.ceil((plant.prestart_s + plant.soft_load_s) / plant.step_s)
    assert np.all(running[:steps_to_full] < 1.0) and np.all(np.diff(running[:steps_to_full + 1]) > 0)
    np.testing.assert_array_equal(running[steps_to_full:], 1.0)
    assert all(f[0] == 0.0 for f in fractions)                                # chiller 0 stopped


def test_prestart_gives_no_cooling_but_draws_auxiliary_power():
    plant = sim.PlantConfig(prestart_s=300.0, soft_load_s=300.0)   # the whole first step is pre-start
    env = sim.ChillerPlantEnv(plant)
    env.reset(seed=0)
    info = _act(env, [OFF, ON])                                     # hand over from chiller 0 to chiller 1
    np.testing.assert_array_equal(info["enabled"], [False, True])
    np.testing.assert_array_equal(info["capacity_fraction"], [0.0, 0.0])
    assert info["heat_removed_kw"] == 0.0
    assert info["power_kw"] == pytest.approx(plant.aux_kw_per_chiller + info["startup_kw"], rel=1e-12)
    assert info["startup_kw"] == pytest.approx(plant.startup_energy_kwh * 3600.0 / plant.step_s)
    info = _act(env, [OFF, ON])
    assert 0.0 < info["capacity_fraction"][1] < 1.0 and info["heat_removed_kw"] > 0.0


def test_realistic_restart_ten_minutes_after_a_start_is_held_until_the_lockout_ends():
    env = sim.ChillerPlantEnv(REALISTIC)
    env.reset(seed=0)
    names = sim.observation_names(2)
    for _ in range(2):                               # chiller 1 starts at t = 0 and runs 10 minutes
        info = _act(env, [ON, ON])
    assert info["on_time_steps"][1] == 2
    obs = env.step(sim.encode_action([ON, OFF], 42.0, env.plant))[0]   # stopped: always obeyed
    assert dict(zip(names, obs))["lockout_1"] == pytest.approx((1200.0 - 900.0) / 1200.0)
    info = _act(env, [ON, ON])                        # 15 minutes after its start: held
    np.testing.assert_array_equal(info["requested"], [True, True])
    np.testing.assert_array_equal(info["enabled"], [True, False])
    np.testing.assert_array_equal(info["held_off"], [False, True])
    assert info["startup_kw"] == 0.0 and info["capacity_fraction"][1] == 0.0
    assert info["on_time_steps"][1] == 2                 # a held chiller gains no on-time
    assert info["reward_terms"]["onoff"] == 0.0          # n_e = 1: what runs is what counts
    info = _act(env, [ON, ON])                        # 20 minutes after: the lockout has ended, it starts
    np.testing.assert_array_equal(info["enabled"], [True, True])
    np.testing.assert_array_equal(info["held_off"], [False, False])
    assert info["startup_kw"] > 0.0 and info["on_time_steps"][1] == 3


def test_paper_plant_restarts_at_once():
    env = sim.ChillerPlantEnv()
    env.reset(seed=0)
    for enabled in ([ON, ON], [ON, ON], [ON, OFF]):
        _act(env, enabled)
    info = _act(env, [ON, ON])
    np.testing.assert_array_equal(info["enabled"], [True, True])
    assert not info["held_off"].any()


def _hard_swap_temperatures_f(plant, seed):
    """Supply temperature in the hour after chiller 0 hands straight over to chiller 1, setpoint held."""
    env = sim.ChillerPlantEnv(plant)
    info = env.reset(seed=seed)[1]
    setpoint = float(info["setpoints_f"][0])
    for _ in range(3):
        _act(env, [ON, OFF], setpoint)
    return np.array([_act(env, [OFF, ON], setpoint)["temperature_f"] for _ in range(12)])


def test_a_hard_swap_heats_the_supply_air_more_on_the_realistic_plant():
    peaks = []
    for seed in range(10):
        warmer = (_hard_swap_temperatures_f(REALISTIC, seed)
                  - _hard_swap_temperatures_f(sim.PlantConfig(), seed))
        assert warmer.min() > 0.0          # warmer at every step of the hour after the swap
        peaks.append(warmer.max())
    assert min(peaks) > 0.1 and np.mean(peaks) > 0.4, peaks


@pytest.mark.parametrize("plant", [sim.PlantConfig(), REALISTIC], ids=sim.PLANT_PRESETS)
def test_observation_is_finite_o1_and_carries_the_start_up_state(plant):
    """Markov check: the observation before a step says what the chiller's controller will do in it."""
    env = sim.ChillerPlantEnv(plant)
    names = sim.observation_names(2)
    rng = np.random.default_rng(3)
    obs, info = env.reset(seed=3)
    held_seen = 0
    for _ in range(144):
        before = dict(zip(names, obs))
        obs, _, _, _, info = env.step(rng.uniform(-1, 1, 4) + np.array([0.3, 0.3, 0, 0]))
        assert np.all(np.isfinite(obs)) and np.abs(obs).max() <= 10.0
        for i in range(2):
            start_asked = info["requested"][i] and not before[f"enabled_{i}"]
            assert info["held_off"][i] == (start_asked and before[f"lockout_{i}"] > 0.0)
            # kept running: still loading iff since_start < 1
            if before[f"enabled_{i}"] and info["enabled"][i]:
                assert (info["capacity_fraction"][i] < 1.0) == (before[f"since_start_{i}"] < 1.0)
        held_seen += int(info["held_off"].sum())
    assert held_seen > 0 if plant.min_start_to_start_s > 0 else held_seen == 0


def test_realistic_vector_env_matches_single_envs():
    seeds, rng = [3, 8], np.random.default_rng(5)
    vec = sim.VecChillerPlantEnv(2, REALISTIC)
    vec.reset(seed=seeds)
    singles = [sim.ChillerPlantEnv(REALISTIC) for _ in seeds]
    for env, s in zip(singles, seeds):
        env.reset(seed=s)
    for _ in range(144):
        action = rng.uniform(-1, 1, (2, 4))
        obs, reward, _, _, info = vec.step(action)
        for b, env in enumerate(singles):
            s_obs, s_reward, _, _, s_info = env.step(action[b])
            np.testing.assert_allclose(obs[b], s_obs, rtol=1e-10, atol=1e-10)
            for key in ("enabled", "requested", "held_off", "capacity_fraction"):
                np.testing.assert_array_equal(info[key][b], s_info[key])


def _controllers(plant):
    classes = [c for _, c in inspect.getmembers(baselines, inspect.isclass)
               if c.__module__ == "baselines" and callable(getattr(c, "act", None))
               and Protocol not in c.__mro__ and "Protocol" not in [b.__name__ for b in c.__mro__[1:]]
               and "plant" in inspect.signature(c).parameters]       # not the wrapper of a policy function
    assert {"HeuristicPolicy", "FeedbackPolicy"} <= {c.__name__ for c in classes}
    out = [c(plant=plant) for c in classes]
    out.append(baselines.FeedbackPolicy(plant=plant, swap_every=3))
    return out


@pytest.mark.parametrize("name", sim.PLANT_PRESETS)
def test_every_baseline_controller_runs_an_episode_on_every_preset(name):
    plant = sim.plant_preset(name)
    for controller in _controllers(plant):
        result = run_episode(controller, seed=1, env=sim.ChillerPlantEnv(plant))
        assert np.isfinite(result["return"]) and len(result["temperature"]) == 144
    assert np.isfinite(baselines.energy_lower_bound_kwh(1, plant=plant))


# ---------------------------------------------------------------------------
# Bad input: each of these passed or failed obscurely before
# ---------------------------------------------------------------------------
def _float_fields(kind):
    return [f.name for f in dataclasses.fields(kind) if isinstance(f.default, float)]


CONFIG_FLOAT_FIELDS = [(kind, name) for kind in (sim.PlantConfig, sim.ScenarioConfig, sim.RewardConfig)
                       for name in _float_fields(kind)]


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf"), "1.0", 1j, True])
@pytest.mark.parametrize("kind,name", CONFIG_FLOAT_FIELDS,
                         ids=[f"{k.__name__}.{n}" for k, n in CONFIG_FLOAT_FIELDS])
def test_every_config_number_must_be_finite_and_real(kind, name, bad):
    with pytest.raises(ValueError, match=name):
        kind(**{name: bad})


@pytest.mark.parametrize("kind,name,value", [
    (sim.PlantConfig, "n_chillers", 2.5), (sim.PlantConfig, "n_chillers", 2.0),
    (sim.PlantConfig, "n_chillers", True),
    (sim.RewardConfig, "n_desired", 1.5), (sim.RewardConfig, "n_desired", -1),
    (sim.ScenarioConfig, "episode_steps", 144.0), (sim.ScenarioConfig, "episode_steps", "144"),
])
def test_integer_fields_must_be_integers(kind, name, value):
    with pytest.raises(ValueError, match=f"{name} must be an integer"):
        kind(**{name: value})


@pytest.mark.parametrize("kind,kwargs,match", [
    (sim.PlantConfig, {"rated_cop": 1e300},
     r"rated_cop must be a finite number >= 1 and <= 12.\d+ \(Carnot's COP"),
    (sim.PlantConfig, {"rated_capacity_kw": 1e300}, r"rated_capacity_kw .* <= 100000 kW"),
    (sim.PlantConfig, {"aux_kw_per_chiller": 1e300}, r"aux_kw_per_chiller .* <= 1200 kW"),
    (sim.PlantConfig, {"startup_energy_kwh": 1e300}, r"startup_energy_kwh .* <= 1200 kWh"),
    (sim.PlantConfig, {"loop_heat_capacity_kj_per_f": 1e300}, r"loop_heat_capacity_kj_per_f .* <= 1e\+09"),
    (sim.PlantConfig, {"supply_lag_s": 1e300}, r"supply_lag_s .* <= 21600 s"),
    (sim.PlantConfig, {"n_chillers": 10**30}, r"n_chillers must be an integer in 1..64"),
    (sim.PlantConfig, {"step_s": 1e-300}, r"step_s must be a finite number >= 1 s"),
    (sim.RewardConfig, {"band_high_f": 1e300}, r"band_high_f must be a finite number >= 32 °F and <= 100 °F"),
    (sim.RewardConfig, {"constraint_high_f": 1e300}, r"constraint_high_f must be a finite number >= 32 °F"),
    (sim.RewardConfig, {"band_low_f": 1e300}, r"band_low_f must be a finite number >= 32 °F"),
    (sim.RewardConfig, {"power_scale_kw": 1e300}, r"power_scale_kw .* <= 1e\+06 kW"),
    (sim.PlantConfig, {"rated_cop": 1e-300}, r"rated_cop must be a finite number >= 1 and <= 12"),
    (sim.RewardConfig, {"lambda_h": 1e308}, r"lambda_h must be a finite number > 0 and <= 100"),
    (sim.RewardConfig, {"lambda_p": 1e308}, r"lambda_p must be a finite number > 0 and <= 100"),
    (sim.RewardConfig, {"n_desired": 10**30}, r"n_desired must be an integer in 0..64"),
    (lambda **kw: sim.VecChillerPlantEnv(2**40), {}, r"num_envs must be an integer in 1..1000000"),
])
def test_values_that_exhaust_memory_or_mean_nothing_physically_are_refused(kind, kwargs, match):
    """Each of these was accepted (1e300 squashed the temperature observation to a constant, n_chillers=10**30
    and step_s=1e-300 died of MemoryError, band_low_f=1e300 raised OverflowError inside step; rated_cop=1e-300
    made the power infinite, VecChillerPlantEnv(2**40) died of MemoryError)."""
    with pytest.raises(ValueError, match=match):
        kind(**kwargs)


def test_a_ragged_action_names_the_shape_the_env_expects():
    env = sim.ChillerPlantEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must be an array of shape \(4,\) .* ragged"):
        env.step([[1, 2], [3]])
    vec = sim.VecChillerPlantEnv(2)
    vec.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must be an array of shape \(2, 4\)"):
        vec.step([[1, 2, 3, 4], [1]])


def test_numpy_integers_and_floats_are_accepted():
    plant = sim.PlantConfig(n_chillers=np.int64(3), rated_cop=np.float32(5.5))
    sim.ChillerPlantEnv(plant, sim.ScenarioConfig(episode_steps=np.int32(10)),
                        sim.RewardConfig(n_desired=np.int64(2)))


@pytest.mark.parametrize("kwargs,match", [
    ({"capft": (float("nan"),) * 6}, "capft must be 6 finite"),
    ({"eirft": (1.0,) * 5}, "eirft must be 6 finite"),
    ({"eirfplr": (0.2, 0.3, "0.4")}, "eirfplr must be 3 finite"),
    ({"eirfplr": 0.5}, "eirfplr must be 3 finite"),
    ({"min_unloading_kw": 2000.0}, r"min_unloading_kw must be a finite number >= 0 kW and <= 1200 kW"),
    ({"step_s": 0.0}, "step_s must be a finite number >= 1 s"),
    ({"setpoint_max_f": 80.0}, "return_air_f"),
])
def test_plant_curves_and_ranges(kwargs, match):
    with pytest.raises(ValueError, match=match):
        sim.PlantConfig(**kwargs)


@pytest.mark.parametrize("kwargs,match", [
    ({"dry_bulb_amplitude_max_f": 1e6},
     r"dry_bulb_amplitude_max_f must be a finite number >= 0 °F and <= 30 °F"),
    ({"dry_bulb_mean_f": 500.0}, "dry_bulb_mean_f"),
    ({"load_base_kw": -1.0}, "load_base_kw"),
])
def test_scenario_ranges(kwargs, match):
    with pytest.raises(ValueError, match=match):
        sim.ScenarioConfig(**kwargs)


@pytest.mark.parametrize("options,match", [
    ({"dry_bulb_amplitude_f": 1e6}, r"dry_bulb_amplitude_f'\] must be a finite number >= 0 °F and <= 30 °F"),
    ({"dry_bulb_amplitude_f": float("nan")}, "dry_bulb_amplitude_f"),
    ({"velocity_phase": float("inf")}, "velocity_phase"),
    ({"dry_bulb_phase": "north"}, "dry_bulb_phase"),
    ({"dry_bulb_phase": 1j}, "dry_bulb_phase"),
    ([("velocity_phase", 1.0)], "options must be None or a dict"),
])
def test_reset_options_are_bounded(options, match):
    with pytest.raises(ValueError, match=match):
        sim.ChillerPlantEnv().reset(options=options)


def test_the_largest_allowed_amplitude_gives_finite_rewards():
    env = sim.ChillerPlantEnv()
    env.reset(seed=0, options={"dry_bulb_amplitude_f": sim.MAX_DRY_BULB_AMPLITUDE_F})
    rewards = [env.step(np.zeros(4))[1] for _ in range(144)]
    assert np.all(np.isfinite(rewards)) and min(rewards) > -1e4


def test_huge_finite_actions_are_accepted_and_clipped():
    env = sim.ChillerPlantEnv()
    env.reset(seed=0)
    info = env.step([1e308, 1e308, 1.0, 1.0])[4]       # the old finiteness check summed and overflowed
    np.testing.assert_array_equal(info["requested"], [True, True])
    np.testing.assert_array_equal(info["setpoints_f"], [46.0, 46.0])
    vec = sim.VecChillerPlantEnv(2)
    vec.reset(seed=0)
    vec.step(np.full((2, 4), -1e308))


@pytest.mark.parametrize("action", [["1", "1", "0", "0"], np.zeros(4, dtype=complex), [1.0, None, 0.0, 0.0],
                                    "1111"])
def test_string_complex_and_object_actions_are_rejected(action):
    env = sim.ChillerPlantEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match="real numbers|shape"):
        env.step(action)
    assert env.t == 0


def test_bool_and_integer_actions_are_accepted():
    env = sim.ChillerPlantEnv()
    env.reset(seed=0)
    info = env.step(np.array([True, False, True, False]))[4]
    np.testing.assert_array_equal(info["requested"], [True, False])
    np.testing.assert_array_equal(info["setpoints_f"], [46.0, 42.0])
    env.step([1, 0, 0, 0])


SEED_MESSAGE = r"seed must be None or an integer >= 0"


@pytest.mark.parametrize("seed", [2.0, 1.7, -1, True, "3", np.float64(2.0)])
def test_bad_seeds_give_one_clear_error_on_both_envs(seed):
    with pytest.raises(ValueError, match=SEED_MESSAGE):
        sim.ChillerPlantEnv().reset(seed=seed)
    with pytest.raises(ValueError, match=SEED_MESSAGE):
        sim.VecChillerPlantEnv(3).reset(seed=seed)
    with pytest.raises(ValueError, match=SEED_MESSAGE):
        sim.VecChillerPlantEnv(3).reset(seed=[1, seed, 3])


def test_vector_seeds_are_not_truncated_and_numpy_integers_are_fine():
    with pytest.raises(ValueError, match=SEED_MESSAGE):
        sim.VecChillerPlantEnv(3).reset(seed=[1.7, 2.2, 3.9])          # used to run as seeds 1, 2, 3
    a = sim.VecChillerPlantEnv(3).reset(seed=np.array([1, 2, 3]))[0]
    b = sim.VecChillerPlantEnv(3).reset(seed=[np.int32(1), 2, np.uint8(3)])[0]
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(sim.ChillerPlantEnv().reset(seed=np.int64(2))[0],
                                  sim.ChillerPlantEnv().reset(seed=2)[0])


@pytest.mark.parametrize("num_envs", [True, 2.0, 0, "3", sim.MAX_NUM_ENVS + 1])
def test_num_envs_must_be_a_positive_integer(num_envs):
    with pytest.raises(ValueError, match=r"num_envs must be an integer in 1\.\.1000000"):
        sim.VecChillerPlantEnv(num_envs)


def test_curves_given_as_lists_become_tuples_so_configs_stay_hashable_and_equal():
    default = sim.PlantConfig()
    from_json = sim.PlantConfig(**{**dataclasses.asdict(default), "capft": list(default.capft)})
    assert from_json == default and hash(from_json) == hash(default)


# ---------------------------------------------------------------------------
# Physically impossible configs are refused when built
# ---------------------------------------------------------------------------
@pytest.mark.parametrize("kwargs,match", [
    ({"condenser_offset_f": 100.0}, r"condenser_offset_f must be a finite number >= 0 °F and <= 30 °F"),
    ({"condenser_offset_f": 1e300}, r"condenser_offset_f must be a finite number >= 0 °F and <= 30 °F"),
    ({"coil_approach_f": 100.0},
     r"coil_approach_f must be .* <= return_air_f - coil_full_duty_water_f = 23 °F"),
    ({"coil_approach_f": 1e300},
     r"coil_approach_f must be .* <= return_air_f - coil_full_duty_water_f = 23 °F"),
    ({"capft": (-1.0, 0.0, 0.0, 0.0, 0.0, 0.0)},
     r"capft must be > 0 over setpoints 38..46 °F x entering condenser "
     r"water 55..115 °F"),
    ({"capft": (0.0,) * 6}, r"capft must be > 0 over setpoints"),
    ({"eirft": (0.0,) * 6}, r"eirft must be > 0 over setpoints"),
    ({"eirfplr": (0.2, -1.0, 0.0)}, r"eirfplr must be > 0 for part-load ratios 0..1"),
    ({"setpoint_max_f": 1e300},
     r"setpoint_max_f must be a finite number >= 32 °F and < return_air_f \(75 °F\)"),
    ({"return_air_f": 1e300}, r"return_air_f must be a finite number >= 50 °F and <= 100 °F"),
    ({"coil_full_duty_water_f": 20.0}, r"coil_full_duty_water_f must be a finite number >= 32 °F"),
])
def test_physically_impossible_plants_are_refused_when_built(kwargs, match):
    with pytest.raises(ValueError, match=match):
        sim.PlantConfig(**kwargs)


def test_the_curve_check_is_exact_where_the_least_value_is_inside_the_range():
    """A biquadratic whose minimum lies inside the rectangle (not at a corner or edge): found exactly."""
    c = (1.0, -2.0, 1.0, -4.0, 2.0, 0.0)                 # (x - 1)^2 + 2 (y - 1)^2 - 2: least -2 at (1, 1)
    assert sim.biquadratic_min(c, (0.0, 3.0), (0.0, 3.0)) == pytest.approx(-2.0)
    assert sim.biquadratic_min(c, (2.0, 3.0), (0.0, 3.0)) == pytest.approx(-1.0)   # on the edge x = 2
    rng = np.random.default_rng(0)
    for _ in range(20):
        c = rng.normal(size=6)
        x, y = np.meshgrid(np.linspace(-1, 2, 301), np.linspace(0.5, 3, 301))
        grid = c[0] + c[1] * x + c[2] * x * x + c[3] * y + c[4] * y * y + c[5] * x * y
        assert sim.biquadratic_min(c, (-1, 2), (0.5, 3)) <= grid.min() + 1e-12
        assert sim.biquadratic_min(c, (-1, 2), (0.5, 3)) >= grid.min() - 1e-3


@pytest.mark.parametrize("plant,scenario,reward,match", [
    # the curves over the condenser water of the scenario in use: 130 °F +- 30 °F + 5 °F
    (sim.PlantConfig(), sim.ScenarioConfig(dry_bulb_mean_f=130.0), None,
     r"capft must be > 0 over setpoints 38..46 °F x entering condenser water 105..165 °F "
     r"\(ScenarioConfig.dry_bulb_mean_f 130 °F"),
    (sim.PlantConfig(coil_approach_f_per_kw=0.02), None, None,
     r"coil_approach_f \+ coil_approach_f_per_kw x the scenario's peak demand \(1290 kW\) must be <= "
     r"return_air_f - coil_full_duty_water_f = 23 °F"),
    (sim.PlantConfig(loop_heat_capacity_kj_per_f=1000.0), None, None,
     r"loop_heat_capacity_kj_per_f must be >= peak demand x step_s / 23 °F"),
    (None, sim.ScenarioConfig(load_base_kw=5e4), None,
     r"coil_approach_f_per_kw x the scenario's peak demand"),
])
def test_plants_that_do_not_fit_the_scenario_are_refused_when_the_env_is_built(plant, scenario, reward,
                                                                                match):
    for make in (lambda: sim.ChillerPlantEnv(plant, scenario, reward),
                 lambda: sim.VecChillerPlantEnv(2, plant, scenario, reward)):
        with pytest.raises(ValueError, match=match):
            make()


@pytest.mark.parametrize("kwargs,match", [
    ({"load_base_kw": 1e300}, r"load_base_kw must be a finite number >= 0 and <= 100000"),
    ({"load_kw_per_m_s": 1e300}, r"load_kw_per_m_s must be a finite number >= 0 and <= 100000"),
    ({"velocity_mean_m_s": 1e300}, r"velocity_mean_m_s must be a finite number <= 100 m/s"),
])
def test_scenario_loads_have_upper_bounds(kwargs, match):
    with pytest.raises(ValueError, match=match):
        sim.ScenarioConfig(**kwargs)


@pytest.mark.parametrize("kwargs,match", [
    ({"lambda_c": 1000.0}, r"lambda_c must be a finite number > 0 and <= 10"),
    ({"alpha_c": 1e300}, r"alpha_c must be a finite number >= 0 and <= 1e\+06"),
])
def test_reward_exponent_and_weights_have_upper_bounds(kwargs, match):
    with pytest.raises(ValueError, match=match):
        sim.RewardConfig(**kwargs)


@pytest.mark.parametrize("plant", [sim.plant_preset("paper"), sim.plant_preset("realistic")])
def test_the_presets_validate_and_every_step_stays_within_the_return_air(plant):
    """The bounds above are what keeps the supply air at or below the return air: the presets pass them,
    and under the hottest reset they allow (amplitude 30 °F) and no chiller the supply stays below it."""
    env = sim.VecChillerPlantEnv(4, plant, sim.ScenarioConfig(dry_bulb_amplitude_max_f=30.0))
    env.reset(seed=0, options={"dry_bulb_amplitude_f": 30.0})
    for t in range(144):
        obs, _, _, _, info = env.step(np.tile([-1.0, -1.0, 1.0, 1.0], (4, 1)) if t > 20 else np.ones((4, 4)))
        assert np.isfinite(obs).all() and (info["temperature_f"] <= plant.return_air_f).all()


def test_a_non_finite_observation_is_refused_with_the_entries_named(monkeypatch):
    env = sim.ChillerPlantEnv()
    env.reset(seed=0)
    monkeypatch.setattr(env._sim, "t_supply", float("inf"))
    with pytest.raises(ValueError, match=r"observation is not finite in \['temperature'\]"):
        env.step(np.zeros(4))
    vec = sim.VecChillerPlantEnv(3)
    vec.reset(seed=0)
    original = vec._sim.observation

    def broken():
        obs = original()
        obs[1, 8] = np.nan                               # chilled_water of building 1
        return obs
    monkeypatch.setattr(vec._sim, "observation", broken)
    with pytest.raises(ValueError, match=r"observation is not finite in \['chilled_water'\]"):
        vec.step(np.zeros((3, 4)))
