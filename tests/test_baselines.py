"""The heuristic policy's rules on scripted traces, the feedback controller, the rotation, the energy-optimal
controller and its lower bound, the scripted swap study and the look-ahead reference."""
import os

import numpy as np
import pytest

import baselines
import sim
from helpers import BOUND_SEEDS, run_episode

PLANT = sim.PlantConfig()


def _info(temperature_f, enabled, on_time):
    return {"temperature_f": temperature_f, "enabled": np.array(enabled), "on_time_steps": np.array(on_time)}


def _decode(action):
    flags = action[:2] > 0
    setpoints = 42.0 + 4.0 * action[2:]
    return flags, setpoints


def test_hbp_turns_a_chiller_on_after_ten_minutes_above_60F():
    hbp = baselines.HeuristicPolicy()
    hbp.reset()
    flags, setpoints = _decode(hbp.act(None, _info(61.0, [True, False], [10, 4])))
    np.testing.assert_array_equal(flags, [True, False])            # 5 minutes: not yet
    np.testing.assert_allclose(setpoints, [41.0, 41.0])              # paper §5.2: fixed 41 °F
    flags, _ = _decode(hbp.act(None, _info(60.5, [True, False], [11, 4])))
    np.testing.assert_array_equal(flags, [True, True])              # 10 minutes: one more
    flags, _ = _decode(hbp.act(None, _info(61.0, [True, True], [12, 5])))
    np.testing.assert_array_equal(flags, [True, True])              # timer restarted, all on anyway


def test_hbp_starts_the_chiller_with_least_on_time():
    hbp = baselines.HeuristicPolicy()
    hbp.reset()
    info = _info(62.0, [False, False], [30, 12])
    hbp.act(None, info)
    flags, _ = _decode(hbp.act(None, info))
    np.testing.assert_array_equal(flags, [False, True])


def test_hbp_turns_one_off_after_fifteen_minutes_below_50F():
    hbp = baselines.HeuristicPolicy()
    hbp.reset()
    for _ in range(2):
        flags, _ = _decode(hbp.act(None, _info(49.0, [True, True], [20, 25])))
        np.testing.assert_array_equal(flags, [True, True])
    flags, _ = _decode(hbp.act(None, _info(49.0, [True, True], [20, 25])))
    np.testing.assert_array_equal(flags, [True, False])             # the one with most on-time
    for _ in range(2):                                               # the timer restarts after acting
        flags, _ = _decode(hbp.act(None, _info(49.0, [True, False], [21, 25])))
        np.testing.assert_array_equal(flags, [True, False])
    flags, _ = _decode(hbp.act(None, _info(49.0, [True, False], [22, 25])))
    np.testing.assert_array_equal(flags, [False, False])            # the last one can go too


def test_hbp_an_interrupted_violation_restarts_the_timer():
    hbp = baselines.HeuristicPolicy()
    hbp.reset()
    for temperature in (49.0, 49.0, 51.0, 49.0, 49.0):
        flags, _ = _decode(hbp.act(None, _info(temperature, [True, False], [5, 0])))
        np.testing.assert_array_equal(flags, [True, False])
    hbp.reset()
    hbp.act(None, _info(61.0, [True, False], [5, 0]))
    flags, _ = _decode(hbp.act(None, _info(61.0, [True, False], [5, 0])))
    np.testing.assert_array_equal(flags, [True, True])


def test_feedback_policy_rotates_on_its_schedule_and_validates():
    fb = baselines.FeedbackPolicy(n_on=1, swap_every=3)
    assert [int(np.argmax(fb.enabled_at(t))) for t in range(9)] == [0, 0, 0, 1, 1, 1, 0, 0, 0]
    np.testing.assert_array_equal(baselines.FeedbackPolicy(n_on=2).enabled_at(5), [True, True])
    with pytest.raises(ValueError, match="n_on must be in 0..2"):
        baselines.FeedbackPolicy(n_on=3)
    with pytest.raises(ValueError, match="swap_every"):
        baselines.FeedbackPolicy(swap_every=0)
    with pytest.raises(ValueError, match="swap_every"):
        baselines.FeedbackPolicy(swap_every=2.5)
    with pytest.raises(ValueError, match="gain"):
        baselines.FeedbackPolicy(gain=float("nan"))
    with pytest.raises(ValueError, match="startup_energy_kwh"):
        baselines.startup_sensitivity(range(1), startup_energies_kwh=(-1.0,), soft_loads_s=(60.0,),
                                      lockouts=(False,), alpha_h_values=())


def test_feedback_policy_raises_setpoint_when_too_cold():
    fb = baselines.FeedbackPolicy()
    fb.reset()
    info = {"temperature_f": 52.0, "setpoints_f": np.array([42.0, 42.0])}
    _, setpoints = _decode(fb.act(None, info))
    assert setpoints[0] > 42.0


def test_setpoint_action_round_trip():
    for setpoint in (38.0, 41.0, 44.5, 46.0):
        action = baselines.make_action([True, False], setpoint, PLANT)
        env = sim.ChillerPlantEnv()
        env.reset(seed=0)
        assert env.step(action)[4]["setpoints_f"][0] == pytest.approx(setpoint)


@pytest.mark.parametrize("seed", [0, 7])
def test_lookahead_reference_holds_the_band_hands_over_once_and_beats_feedback(seed):
    reference = run_episode(baselines.LookaheadReference(), seed)
    assert reference["violations"] == 0
    assert reference["in_band"] >= 0.97
    assert reference["starts"] == 1                                 # one hand-over at mid-episode
    same_schedule = run_episode(baselines.FeedbackPolicy(n_on=1, swap_every=72), seed)
    assert reference["energy_kwh"] < same_schedule["energy_kwh"]


def test_lookahead_reference_detects_a_different_plant():
    env = sim.ChillerPlantEnv()
    obs, info = env.reset(seed=1)
    reference = baselines.LookaheadReference()
    reference.reset(seed=2)                                          # not the env's seed
    with pytest.raises(RuntimeError, match="out of sync"):
        reference.act(obs, info)
    with pytest.raises(RuntimeError, match="reset"):
        baselines.LookaheadReference().act(obs, info)


def test_hbp_keeps_requesting_a_start_the_plant_holds():
    hbp = baselines.HeuristicPolicy()
    hbp.reset()
    info = _info(61.0, [False, False], [30, 12])
    hbp.act(None, info)
    flags, _ = _decode(hbp.act(None, info))
    np.testing.assert_array_equal(flags, [False, True])              # asks chiller 1 to start
    held = dict(_info(61.0, [False, False], [30, 12]), requested=np.array([False, True]))
    flags, _ = _decode(hbp.act(None, held))                          # held by a lockout: still asked for
    np.testing.assert_array_equal(flags, [False, True])


@pytest.mark.parametrize("n, n_d, expected", [(2, 1, [72, 72]), (3, 2, [96, 96, 96]), (3, 1, [48, 48, 48]),
                                              (4, 2, [72, 72, 72, 72])])
def test_rotation_gives_equal_run_time_with_n_d_on_at_every_step(n, n_d, expected):
    schedule = baselines.rotation_schedule(n, n_d, 144)
    np.testing.assert_array_equal(schedule.sum(axis=0), expected)
    assert (schedule.sum(axis=1) == n_d).all()
    np.testing.assert_array_equal(schedule[0], np.arange(n) < n_d)   # the env's starting state
    overlapped = baselines.rotation_schedule(2, 1, 144, overlap_steps=2)
    assert np.flatnonzero(overlapped.sum(axis=1) == 2).tolist() == [70, 71]


def test_feedback_policy_batched_equals_single_env_step_for_step():
    seeds = [0, 3, 5]
    batch = baselines.run_episodes(baselines.FeedbackPolicy(swap_every=12, target_f=58.0), seeds)
    for e, seed in enumerate(seeds):
        env, policy = sim.ChillerPlantEnv(), baselines.FeedbackPolicy(swap_every=12, target_f=58.0)
        obs, info = env.reset(seed=seed)
        policy.reset(seed)
        for t in range(144):
            obs, reward, _, _, info = env.step(policy.act(obs, info))
            assert info["power_kw"] == batch["power_kw"][e, t]                # the physics: bit for bit
            assert info["temperature_f"] == batch["temperature_f"][e, t]
            np.testing.assert_array_equal(info["setpoints_f"], batch["setpoints_f"][e, t])
            # R(t)'s entropy uses math.log on one building, np.log on B: they may differ by one ulp
            assert reward == pytest.approx(batch["reward"][e, t], rel=1e-14, abs=1e-12)


def test_scripted_swap_study_rows_and_best():
    rows = baselines.scripted_swap_study(range(2), periods=(1, 12, 144))
    assert [row["swap_every_min"] for row in rows] == [5.0, 60.0, 720.0]
    assert rows[0]["chiller_starts"] == 143 and rows[2]["chiller_starts"] == 0
    assert rows[0]["energy_kwh"] > rows[1]["energy_kwh"] > rows[2]["energy_kwh"]      # starts cost energy
    best = baselines.best_scripted_return(range(2), periods=(1, 12, 144))
    assert best["task_return"] == max(row["task_return"] for row in rows)
    with pytest.raises(ValueError, match="overlap_steps"):
        baselines.FeedbackPolicy(swap_every=2, overlap_steps=2)


# -- the physical limit -------------------------------------------------------------
SEEDS = [0, 1, 2, 3, 4]
TARGETS_F = (51.0, 53.0, 55.0, 57.0, 58.0, 59.0, 59.5)
GAINS = (0.25, 0.5, 1.0, 2.0)


def _qualifying_energies(swap_every, seeds):
    """Energy (kWh) of every FeedbackPolicy of the sweep on each seed, NaN where it violates 50..60 °F."""
    policies = [baselines.FeedbackPolicy(swap_every=swap_every, target_f=target, gain=gain)
                for target in TARGETS_F for gain in GAINS]
    traces = baselines.run_episodes(baselines.StackedBatch(policies, len(seeds)), list(seeds) * len(policies))
    m = baselines.episode_metrics(traces, PLANT, sim.RewardConfig())
    ok = (m["violation_steps"] == 0) & (traces["enabled"].sum(axis=2) == 1).all(axis=1)
    return np.where(ok, m["energy_kwh"], np.nan).reshape(len(policies), len(seeds))


@pytest.fixture(scope="module")
def optimal_episodes():
    """The energy-optimal controller's episodes (run_episode's summary) on SEEDS, with a hand-over."""
    return {seed: run_episode(baselines.EnergyOptimalController(), seed) for seed in SEEDS}


@pytest.mark.parametrize("handover, swap_every", [(True, 72), (False, None)])
def test_no_controller_beats_the_energy_optimal_one_and_the_bound_is_below_it(handover, swap_every,
                                                                               optimal_episodes):
    optimal = []
    for seed in SEEDS:
        if handover:
            result = optimal_episodes[seed]
        else:
            result = run_episode(baselines.EnergyOptimalController(handover=False), seed)
        assert result["violations"] == 0 and result["starts"] == int(handover)
        optimal.append(result["energy_kwh"])
        assert baselines.energy_lower_bound_kwh(seed, handover=handover) <= result["energy_kwh"]
    optimal = np.array(optimal)
    feedback = _qualifying_energies(swap_every, SEEDS)
    assert np.isfinite(feedback).sum(axis=0).min() >= 5                        # the comparison is not empty
    assert (np.nan_to_num(feedback, nan=np.inf) >= optimal - 1e-9).all()


@pytest.mark.parametrize("make", [baselines.HeuristicPolicy, baselines.LookaheadReference])
def test_hbp_and_the_old_reference_do_not_beat_the_energy_optimal_one(make, optimal_episodes):
    qualified = 0
    for seed in SEEDS:
        result = run_episode(make(), seed)
        if result["violations"] == 0 and result["starts"] == 1:        # zero violations, one hand-over
            qualified += 1
            assert result["energy_kwh"] >= optimal_episodes[seed]["energy_kwh"] - 1e-9
    assert qualified >= (0 if make is baselines.HeuristicPolicy else len(SEEDS))   # HBP violates (I7)


def test_energy_optimal_beats_every_setpoint_sequence_on_a_short_horizon():
    """Exhaustive search: every sequence of whole-degree setpoints over 4 steps, one chiller."""
    scenario = sim.ScenarioConfig(episode_steps=4)
    grid = np.arange(38.0, 46.5, 1.0)
    sequences = np.stack(np.meshgrid(*[grid] * 4, indexing="ij"), axis=-1).reshape(-1, 4)
    for seed in (0, 1, 2):
        env = sim.VecChillerPlantEnv(len(sequences), scenario=scenario)
        env.reset(seed=[seed] * len(sequences))
        energy, ok = np.zeros(len(sequences)), np.ones(len(sequences), dtype=bool)
        for t in range(4):
            enabled = np.tile([True, False], (len(sequences), 1))
            info = env.step(sim.encode_action(enabled, sequences[:, t:t + 1], PLANT))[4]
            energy += info["power_kw"] * PLANT.step_s / 3600.0
            ok &= (info["temperature_f"] >= 50.0) & (info["temperature_f"] <= 60.0)
        controller = baselines.EnergyOptimalController(scenario=scenario, handover=False)
        result = run_episode(controller, seed, env=sim.ChillerPlantEnv(scenario=scenario))
        assert result["violations"] == 0
        assert result["energy_kwh"] <= energy[ok].min() + 1e-9


def test_energy_optimal_three_chillers_two_desired_runs_each_equally():
    plant, reward = sim.PlantConfig(n_chillers=3), sim.RewardConfig(n_desired=2)
    for make in (lambda: baselines.EnergyOptimalController(plant, reward=reward),
                 lambda: baselines.LookaheadReference(plant, reward=reward)):
        env, controller = sim.ChillerPlantEnv(plant, reward=reward), make()
        obs, info = env.reset(seed=0)
        controller.reset(0)
        for _ in range(144):
            obs, _, _, _, info = env.step(controller.act(obs, info))
        np.testing.assert_array_equal(info["on_time_steps"], [96, 96, 96])


@pytest.mark.skipif(not hasattr(sim, "plant_preset"), reason="sim.plant_preset not yet there")
def test_energy_optimal_on_the_realistic_plant_holds_the_constraint():
    plant = sim.plant_preset("realistic")
    controller = baselines.EnergyOptimalController(plant)
    result = run_episode(controller, 0, env=sim.ChillerPlantEnv(plant))
    assert controller.feasible and result["violations"] == 0
    assert controller.overlap_steps >= 0 \
        and result["energy_kwh"] == pytest.approx(controller.planned_energy_kwh)
    assert baselines.energy_lower_bound_kwh(0, plant) <= result["energy_kwh"]


def test_energy_optimal_detects_a_different_plant():
    env = sim.ChillerPlantEnv()
    obs, info = env.reset(seed=1)
    controller = baselines.EnergyOptimalController()
    controller.reset(seed=2)
    with pytest.raises(RuntimeError, match="out of sync"):
        controller.act(obs, info)
    with pytest.raises(RuntimeError, match="reset"):
        baselines.EnergyOptimalController().act(obs, info)


def test_controllers_follow_the_protocol():
    for controller in (baselines.HeuristicPolicy(), baselines.FeedbackPolicy(),
                       baselines.LookaheadReference(), baselines.EnergyOptimalController()):
        assert isinstance(controller, baselines.Controller)
    assert isinstance(baselines.FeedbackPolicy(), baselines.BatchController)
    assert not isinstance(baselines.HeuristicPolicy(), baselines.BatchController)


def test_startup_sensitivity_grids_and_best_cells():
    out = baselines.startup_sensitivity(range(2), startup_energies_kwh=(10.0, 200.0), soft_loads_s=(60.0,),
                                        lockouts=(False,), alpha_h_values=(30.0, 0.01))
    assert out["best_swap_min"].shape == (2, 1, 1)
    assert out["best_swap_min"][0, 0, 0] <= out["best_swap_min"][1, 0, 0]        # dearer starts, rarer swaps
    # no balance weight: never swap
    assert out["alpha_best_swap_min"][0] < out["alpha_best_swap_min"][1] == 720.0


def test_feedback_overlap_starts_the_next_group_early_but_not_past_the_episode():
    schedule = np.array([baselines.FeedbackPolicy(swap_every=72, overlap_steps=2).enabled_at(t)
                         for t in range(144)])
    assert np.flatnonzero(schedule.sum(axis=1) == 2).tolist() == [70, 71]    # no restart for a swap at 144
    np.testing.assert_array_equal(schedule.sum(axis=0), [72, 74])


@pytest.mark.skipif(not hasattr(sim, "plant_preset"), reason="sim.plant_preset not yet there")
def test_on_the_realistic_plant_scripted_swaps_overlap_and_the_best_interval_is_longer():
    realistic = sim.plant_preset("realistic")
    assert baselines.handover_overlap_steps(realistic) >= 1 and baselines.handover_overlap_steps(PLANT) == 0
    paper_best = baselines.best_scripted_return(range(2))
    realistic_best = baselines.best_scripted_return(range(2), plant=realistic)
    assert realistic_best["swap_every_min"] > paper_best["swap_every_min"]
    assert realistic_best["task_return"] < paper_best["task_return"]
    hbp = run_episode(baselines.HeuristicPolicy(realistic), 0, env=sim.ChillerPlantEnv(realistic))
    assert np.isfinite(hbp["energy_kwh"])                                     # HBP runs on the preset


def test_searching_the_hand_over_time_never_costs_more_than_equal_run_time():
    for seed in (0, 2):
        searched = baselines.EnergyOptimalController(handover_search=True)
        searched.reset(seed)
        equal = baselines.EnergyOptimalController()
        equal.reset(seed)
        assert searched.feasible and searched.planned_energy_kwh <= equal.planned_energy_kwh + 1e-9
        assert searched.schedule.any(axis=0).all() and (searched.schedule.sum(axis=1) == 1).all()
    with pytest.raises(ValueError, match="handover_search"):
        baselines.EnergyOptimalController(sim.PlantConfig(n_chillers=3), handover_search=True)


def test_the_hand_over_search_keeps_equal_run_time_unless_a_step_saves_more_than_the_resolution():
    """Paper plant: every hand-over step costs the same energy to the DP's resolution, so the searched plan
    is equal run time's, whatever the DP's last digits (seed 10003 once handed over at step 130, 1.7e-4 kWh
    cheaper, and the return's balance term followed); realistic plant: a late hand-over saves kWh and is
    kept."""
    for seed in (10003, 10006):
        searched = baselines.EnergyOptimalController(handover_search=True)
        searched.reset(seed)
        equal = baselines.EnergyOptimalController()
        equal.reset(seed)
        np.testing.assert_array_equal(searched.schedule, equal.schedule)
        assert searched.planned_energy_kwh == pytest.approx(equal.planned_energy_kwh, abs=1e-9)
    searched = baselines.EnergyOptimalController(sim.plant_preset("realistic"), handover_search=True)
    searched.reset(10000)
    equal = baselines.EnergyOptimalController(sim.plant_preset("realistic"))
    equal.reset(10000)
    assert searched.planned_energy_kwh < equal.planned_energy_kwh - baselines.ENERGY_TIE_KWH


def test_energy_optimal_where_the_constraint_binds_is_feasible_and_beats_feedback():
    reward = sim.RewardConfig(constraint_high_f=57.5)          # 46 °F alone would break it at high demand
    seeds = [0, 2]
    policies = [baselines.FeedbackPolicy(swap_every=72, target_f=target, gain=gain)
                for target in (55.0, 56.0, 56.5, 57.0, 57.3) for gain in (0.5, 1.0, 2.0)]
    traces = baselines.run_episodes(baselines.StackedBatch(policies, len(seeds)), seeds * len(policies),
                                    reward=reward)
    m = baselines.episode_metrics(traces, PLANT, reward)
    feedback = np.where(m["violation_steps"] == 0, m["energy_kwh"], np.inf).reshape(len(policies), len(seeds))
    assert np.isfinite(feedback).any(axis=0).all()                          # some qualify on every seed
    for e, seed in enumerate(seeds):
        controller = baselines.EnergyOptimalController(reward=reward)
        controller.reset(seed)
        assert controller.feasible
        assert controller.planned_energy_kwh <= feedback[:, e].min()


# -- the bound without assumptions on the loop, the DP above 46 °F, on the realistic plant too -----------
# (BOUND_SEEDS and the fixtures preset_plans and preset_optimal are in helpers.py and conftest.py:
# test_optimum uses them too)


@pytest.mark.parametrize("preset", ["paper", "realistic"])
def test_the_bound_is_below_the_optimal_energy_on_both_presets(preset, preset_optimal):
    plant = sim.plant_preset(preset)
    for seed in BOUND_SEEDS:
        assert baselines.energy_lower_bound_kwh(seed, plant) <= preset_optimal[preset][seed]


def test_the_bound_holds_when_a_late_hand_over_leaves_the_loop_above_46F():
    """A 3-step episode: the hand-over's pre-start and soft-load warm the loop past 46 °F (the old
    bound assumed it ended at or below 46 °F and was above this controller's energy)."""
    plant, scenario = sim.plant_preset("realistic"), sim.ScenarioConfig(episode_steps=3)
    for seed in (0, 1):
        controller = baselines.EnergyOptimalController(plant, scenario, handover_search=True)
        env = sim.ChillerPlantEnv(plant, scenario)
        obs, info = env.reset(seed=seed)
        controller.reset(seed)
        energy, temperatures = 0.0, []
        for _ in range(3):
            obs, _, _, _, info = env.step(controller.act(obs, info))
            energy += info["power_kw"] * plant.step_s / 3600.0
            temperatures.append(info["temperature_f"])
        assert controller.feasible and 50.0 <= min(temperatures) and max(temperatures) <= 60.0
        assert baselines.energy_lower_bound_kwh(seed, plant, scenario) <= energy
        assert plant.setpoint_max_f < info["chilled_water_f"] \
            <= baselines.loop_temperature_caps(seed, plant, scenario)[-1]


def test_loop_caps_cover_the_loop_of_feasible_controllers():
    plant = sim.plant_preset("realistic")
    for seed in (10000, 10001):
        caps = baselines.loop_temperature_caps(seed, plant)
        env = sim.ChillerPlantEnv(plant)
        obs, info = env.reset(seed=seed)
        controller = baselines.EnergyOptimalController(plant)
        controller.reset(seed)
        water = [info["chilled_water_f"]]
        for _ in range(144):
            obs, _, _, _, info = env.step(controller.act(obs, info))
            water.append(info["chilled_water_f"])
        assert (np.array(water) <= caps + 1e-9).all() and caps.max() > plant.setpoint_max_f


def test_the_dp_lets_the_loop_pass_46F_on_the_realistic_plant(preset_optimal):
    # with the state grid cut at 46 °F the plan took 2036.53 kWh (the soft-load warms the loop to 47.5 °F)
    assert preset_optimal["realistic"][10000] < 2036.3


def test_no_controller_beats_the_energy_optimal_one_on_the_realistic_plant(preset_optimal):
    plant, seeds = sim.plant_preset("realistic"), BOUND_SEEDS[:3]
    reward = sim.RewardConfig()
    no_handover = {}
    for seed in seeds:
        controller = baselines.EnergyOptimalController(plant, handover=False)
        controller.reset(seed)
        assert controller.feasible
        no_handover[seed] = controller.planned_energy_kwh
        assert baselines.energy_lower_bound_kwh(seed, plant, handover=False) <= no_handover[seed]
    compared = 0
    for swap_every, overlap, optimal in ((72, 0, preset_optimal["realistic"]),
                                         (72, 2, preset_optimal["realistic"]), (None, 0, no_handover)):
        policies = [baselines.FeedbackPolicy(plant, swap_every=swap_every, target_f=target, gain=gain,
                                             overlap_steps=overlap)
                    for target in (57.0, 59.0, 59.5) for gain in (0.5, 1.0)]
        traces = baselines.run_episodes(baselines.StackedBatch(policies, len(seeds)), seeds * len(policies),
                                        plant)
        m = baselines.episode_metrics(traces, plant, reward)
        ok = (m["violation_steps"] == 0) & (traces["enabled"].sum(axis=2) == 1).all(axis=1)   # n_e = n_d
        energy = np.where(ok, m["energy_kwh"], np.inf).reshape(len(policies), len(seeds))
        compared += int(np.isfinite(energy).sum())
        assert (energy >= np.array([optimal[s] for s in seeds]) - 1e-9).all()
    assert compared >= 6
    for make in (baselines.HeuristicPolicy, baselines.LookaheadReference):
        for seed in seeds:
            result = run_episode(make(plant), seed, env=sim.ChillerPlantEnv(plant))
            if result["violations"] == 0 and result["starts"] == 1 and result["held_starts"] == 0:
                assert result["energy_kwh"] >= preset_optimal["realistic"][seed] - 1e-9


@pytest.mark.parametrize("preset", ["paper", "realistic"])
def test_the_hand_over_search_works_on_both_presets(preset, preset_optimal):
    plant = sim.plant_preset(preset)
    controller = baselines.EnergyOptimalController(plant, handover_search=True)
    result = run_episode(controller, 10000, env=sim.ChillerPlantEnv(plant))
    assert controller.feasible and result["violations"] == 0 and result["starts"] == 1
    assert result["energy_kwh"] == pytest.approx(controller.planned_energy_kwh)
    assert controller.planned_energy_kwh <= preset_optimal[preset][10000] + 1e-9
    assert baselines.energy_lower_bound_kwh(10000, plant) <= controller.planned_energy_kwh


REALISTIC = sim.plant_preset("realistic")


def test_handover_schedules_takes_one_overlap_per_start():
    enabled = baselines.handover_schedules([2, 6], 9, [0, 2])
    np.testing.assert_array_equal(enabled[:, 1], [0, 0, 1, 1, 1, 1, 1, 1, 0])
    np.testing.assert_array_equal(enabled[:, 0], [1, 1, 0, 0, 0, 0, 1, 1, 1])
    with pytest.raises(ValueError, match="overlap_steps"):
        baselines.handover_schedules([2, 6], 9, [0])


def test_the_pinned_balance_weight_puts_the_scripted_optimum_at_2_to_4_hours_on_the_realistic_plant():
    seeds = range(5)     # scenario seeds 0-4, as in the comment above baselines.LONG_SWAP_ALPHA_H
    at = lambda alpha: max(baselines.scripted_swap_study(seeds, plant=REALISTIC, reward=sim.RewardConfig(
        alpha_h=alpha)), key=lambda row: row["task_return"])
    best = at(baselines.LONG_SWAP_ALPHA_H)
    assert baselines.LONG_SWAP_ALPHA_H == 0.5
    assert 120.0 <= best["swap_every_min"] <= 240.0
    assert best["task_return"] == pytest.approx(456.0, abs=1.0)       # 2 h, every overlap 0..K in the family
    assert at(10.0)["swap_every_min"] == 60.0        # with instant hand-overs alpha_h = 10 is a 1 h optimum
    assert at(30.0)["swap_every_min"] == 60.0                          # the paper's weight: a 1 h swap


# ---------------------------------------------------------------------------
# Evaluation metrics
# ---------------------------------------------------------------------------
def _traces(enabled, temperature=None, initial=(True, False)):
    enabled = np.asarray(enabled, dtype=bool)[None]
    T = enabled.shape[1]
    zeros = np.zeros((1, T))
    traces = {"enabled": enabled, "temperature_f": np.full((1, T), 55.0) if temperature is None else
              np.asarray(temperature, dtype=float)[None],
              "power_kw": np.full((1, T), 100.0), "reward": np.ones((1, T)),
              "initial_enabled": np.array([initial])}
    traces.update({f"reward_{k}": zeros + i for i, k in enumerate(baselines.TERMS)})
    return traces


def test_metrics_of_a_hand_over_at_a_known_step():
    enabled = [[True, False]] * 30 + [[False, True]] * 114
    m = baselines.episode_metrics(_traces(enabled))
    assert m["chiller_starts"][0] == 1 and m["handovers"][0] == 1
    # off periods: chiller 2 for 30 steps (2.5 h), chiller 1 for the last 114 (9.5 h, open at the end)
    assert m["avg_chiller_off_time_h"][0] == pytest.approx((2.5 + 9.5) / 2)
    assert m["short_cycles"][0] == 0 and m["zero_chiller_steps"][0] == 0 and m["wrong_count_steps"][0] == 0
    assert m["energy_kwh"][0] == pytest.approx(144 * 100 / 12) and m["mean_power_kw"][0] == pytest.approx(100)
    assert m["task_return"][0] == 144 and m["return_power"][0] == 2 * 144


def test_metrics_of_a_known_off_period_and_violation():
    enabled = [[True, False]] * 40 + [[False, False]] * 6 + [[True, False]] * 98
    temperature = np.full(144, 55.0)
    temperature[[44, 45, 46]] = [61.0, 62.0, 49.0]
    m = baselines.episode_metrics(_traces(enabled, temperature))
    assert m["violation_steps"][0] == 3
    assert m["violation_degree_hours"][0] == pytest.approx((1 + 2 + 1) * 5 / 60)
    assert m["chiller_starts"][0] == 1 and m["handovers"][0] == 0
    assert m["zero_chiller_steps"][0] == 6 and m["wrong_count_steps"][0] == 6
    # chiller 1 off for 0.5 h (closed); chiller 2 off the whole episode, 12 h
    assert m["avg_chiller_off_time_h"][0] == pytest.approx((0.5 + 12.0) / 2)
    assert m["short_cycles"][0] == 1                               # the 30-minute off period


def test_short_cycles_count_only_periods_between_two_switches():
    # chiller 1 on (from before the episode) 5 steps then off: the on period started before the episode;
    # chiller 2 on for steps 5..9 then off: a 25-minute on period, a short cycle
    enabled = [[True, False]] * 5 + [[False, True]] * 5 + [[True, False]] * 134
    m = baselines.episode_metrics(_traces(enabled))
    # closed periods: chiller 1 off 5..9 (short), chiller 2 on 5..9 (short); the rest are open
    assert m["short_cycles"][0] == 2
    assert m["handovers"][0] == 2 and m["chiller_starts"][0] == 2


def test_evaluate_runs_a_scripted_controller_through_the_real_env():
    class SwapAt30:
        def reset(self, seed=None):
            self.t = 0

        def act(self, obs, info):
            self.t += 1
            return baselines.make_action([self.t <= 30, self.t > 30], 42.0, sim.PlantConfig())
    result = baselines.evaluate(SwapAt30(), seeds=[0, 1])
    assert result["traces"]["temperature_f"].shape == (2, 144)
    np.testing.assert_array_equal(result["episodes"]["chiller_starts"], [1, 1])
    np.testing.assert_array_equal(result["episodes"]["handovers"], [1, 1])
    np.testing.assert_allclose(result["episodes"]["avg_chiller_off_time_h"], [6.0, 6.0])
    assert result["mean"]["energy_kwh"] == pytest.approx(np.mean(result["episodes"]["energy_kwh"]))


def test_heuristic_runs_through_evaluate():
    result = baselines.evaluate(baselines.HeuristicPolicy(), seeds=range(3))
    assert result["mean"]["violation_steps"] > 0 and result["mean"]["chiller_starts"] > 0



@pytest.mark.parametrize("seeds", [[], 1.5, [1.5], "12", ["1"], [True], [-1], 3, [np.float64(2.0)]])
def test_evaluate_takes_a_sequence_of_integer_seeds_only(seeds):
    """seeds=1.5 evaluated seed 1 and seeds="12" seeds 1 and 2: a seed is an integer >= 0, given in a list."""
    with pytest.raises(ValueError, match=r"seeds must be a non-empty sequence \(list, tuple, range\) of "
                                         r"integers >= 0, got"):
        baselines.evaluate(baselines.HeuristicPolicy(), seeds)


def test_evaluate_takes_numpy_integer_seeds_and_ranges():
    a = baselines.evaluate(baselines.HeuristicPolicy(), np.array([3, 4]))
    b = baselines.evaluate(baselines.HeuristicPolicy(), range(3, 5))
    assert a["seeds"] == b["seeds"] == [3, 4]
    np.testing.assert_array_equal(a["episodes"]["energy_kwh"], b["episodes"]["energy_kwh"])



def test_handovers_count_changes_of_the_running_set_for_any_n_desired():
    # 3 chillers, n_d = 2: {0,1} for 20 steps, all three for 4 steps (skipped), {1,2} for 60, {0,2} for 60
    enabled = [[1, 1, 0]] * 20 + [[1, 1, 1]] * 4 + [[0, 1, 1]] * 60 + [[1, 0, 1]] * 60
    traces = _traces(enabled, initial=(True, True, False))
    m = baselines.episode_metrics(traces, sim.PlantConfig(n_chillers=3), sim.RewardConfig(n_desired=2))
    assert m["handovers"][0] == 2 and m["wrong_count_steps"][0] == 4
    # the same episode judged with n_d = 1 has no one-chiller spell, so no hand-over
    assert baselines.episode_metrics(traces, sim.PlantConfig(n_chillers=3))["handovers"][0] == 0

def test_a_scripted_study_row_is_the_mean_of_episode_metrics():
    """The scripted study measures with the one definition: its row equals episode_metrics' means."""
    seeds = [0, 1]
    row = baselines.scripted_swap_study(seeds, periods=(6,))[0]
    traces = baselines.run_episodes(baselines.FeedbackPolicy(swap_every=6), seeds)
    m = baselines.episode_metrics(traces)
    for key in baselines.STUDY_METRICS:
        assert row[key] == pytest.approx(float(np.mean(m[key])), rel=1e-12), key
    assert row["chiller_starts"] == 23 and row["short_cycles"] > 0     # 24 six-step spells, 23 swaps


def test_metrics_of_a_hand_built_rotation_with_exact_counts():
    # chiller 1 from the start for 10 steps, chiller 2 for 20, chiller 1 again for 114 (open at the end)
    enabled = [[True, False]] * 10 + [[False, True]] * 20 + [[True, False]] * 114
    m = baselines.episode_metrics(_traces(enabled))
    assert m["chiller_starts"][0] == 2 and m["handovers"][0] == 2
    assert baselines.starts_per_chiller(_traces(enabled)).tolist() == [[1, 1]]
    # closed periods: chiller 1 off 10..29 (20 steps, not short), chiller 2 on 10..29 (not short);
    # chiller 2's first off period (0..9, 10 steps) is open at the start, so it is no short cycle
    assert m["short_cycles"][0] == 0
    # off periods: chiller 1 20 steps; chiller 2 10 steps (from the start) and 114 (to the end)
    assert m["avg_chiller_off_time_h"][0] == pytest.approx((20 + 10 + 114) / 3 * 5 / 60)


@pytest.mark.parametrize("argv, status, words", [
    (["--seeds", "1", "--seeds", "2"], 2, "--seeds is given twice; give it once"),      # was: the last kept
    (["--plant", "paper", "--plant", "realistic"], 2, "--plant is given twice"),
    (["--seeds", "0"], 2, "--seeds must be in 1..1000"),
    (["--controller", "tiny_controllers:nan_at_once"], 2, "got [nan, nan, nan, nan] on the first step"),
])
def test_the_demo_refuses_a_repeated_flag_and_a_bad_controller_before_any_work(monkeypatch, capsys, argv,
                                                                                status, words):
    monkeypatch.syspath_prepend(os.path.dirname(os.path.abspath(__file__)))
    monkeypatch.setattr(baselines, "evaluate", lambda *a, **k: pytest.fail("evaluated"))
    with pytest.raises(SystemExit) as stop:
        baselines.main(argv)
    assert stop.value.code == status and words in capsys.readouterr().err


def test_the_demo_names_a_controller_that_fails_after_its_first_step(monkeypatch, capsys):
    """A controller whose sixth action is NaN passes the one-step check; the sim's ValueError in its
    evaluation ended the demo in a traceback."""
    monkeypatch.syspath_prepend(os.path.dirname(os.path.abspath(__file__)))
    with pytest.raises(SystemExit) as stop:
        baselines.main(["--seeds", "1", "--controller", "tiny_controllers:late_nan"])
    message = str(stop.value.code)
    assert message.startswith("baselines.py: error: --controller tiny_controllers:late_nan failed during its "
                              "evaluation on the scenario seeds 0..0 after its first step passed")
    assert "action must be finite" in message
    assert "energy-optimal" in capsys.readouterr().out     # the controllers before it were printed


# ---------------------------------------------------------------------------
# A controller cannot change its score, and one that fails is named with the seed and the step
# ---------------------------------------------------------------------------
class Scribbler:
    """``inner``'s actions, after which it writes over everything it was handed, as a controller that wanted a
    better score would: the power to 0, the temperature into the band, the reward terms and the info cleared,
    the observation zeroed (in place, so that arrays it shares with the env would be changed too)."""

    def __init__(self, inner):
        self.inner = inner
        if hasattr(inner, "act_batch"):
            self.reset_batch = inner.reset_batch
            self.act_batch = lambda obs, info: self._scribble(inner.act_batch(obs, info), obs, info)

    def reset(self, seed=None):
        self.inner.reset(seed)

    def act(self, obs, info):
        return self._scribble(self.inner.act(obs, info), obs, info)

    @staticmethod
    def _scribble(action, obs, info):
        for key in ("power_kw", "temperature_f", "startup_kw", "setpoints_f", "enabled"):
            if isinstance(info[key], np.ndarray):
                info[key][...] = 0
        obs[...] = 0.0
        info["reward_terms"].clear()
        info.clear()
        info["power_kw"] = 0.0
        return action


@pytest.mark.parametrize("make", [lambda: baselines.HeuristicPolicy(sim.plant_preset("realistic")),
                                  lambda: baselines.FeedbackPolicy(n_on=1, swap_every=24)])
def test_a_controller_that_writes_over_its_info_gets_the_same_metrics(make):
    """The probe's controller set info["power_kw"] = 0 and scored 16 kWh where it used 2,103 (issue 38). The
    FeedbackPolicy runs batched, where the info's arrays were the vector env's own state."""
    plant = sim.plant_preset("realistic")
    plain, scribbled = (baselines.evaluate(c, [0, 5, 9], plant=plant) for c in (make(), Scribbler(make())))
    assert plain["episodes"].keys() == scribbled["episodes"].keys()
    for key, values in plain["episodes"].items():
        np.testing.assert_array_equal(scribbled["episodes"][key], values, err_msg=key)
    for key, values in plain["traces"].items():
        np.testing.assert_array_equal(scribbled["traces"][key], values, err_msg=key)
    assert plain["mean"]["energy_kwh"] > 1000.0


class FailsAt:
    """Chiller 0 at 42 °F, until step ``step`` of the episode of seed ``seed``, where ``fail()`` is called."""

    def __init__(self, fail, step=100, seed=4, in_reset=False):
        self.fail, self.at, self.seed, self.in_reset = fail, step, seed, in_reset

    def reset(self, seed=None):
        self.t, self.episode = 0, seed
        if self.in_reset and seed == self.seed:
            self.fail()

    def act(self, obs, info):
        self.t += 1
        if self.episode == self.seed and self.t - 1 == self.at:
            return self.fail()
        return baselines.make_action([True, False], 42.0, PLANT)


def _raise(error):
    def fail():
        raise error
    return fail


@pytest.mark.parametrize("fail,cause", [
    (_raise(RuntimeError("boom")), RuntimeError), (_raise(KeyError("power_kw")), KeyError),
    (_raise(MemoryError()), MemoryError), (_raise(RecursionError()), RecursionError),
    (lambda: __import__("sys").exit(0), SystemExit),      # sys.exit() late in an episode: not a clean end
    (lambda: np.full(4, np.nan), ValueError),             # an action the env refuses
    (lambda: np.zeros(3), ValueError),
])
def test_a_controller_that_fails_late_is_named_with_its_seed_and_step(fail, cause):
    with pytest.raises(baselines.ControllerError) as raised:
        baselines.evaluate(FailsAt(fail), [2, 4, 6])
    error = raised.value
    assert (error.controller, error.seed, error.step) == ("FailsAt", 4, 100)
    assert isinstance(error.__cause__, cause) and isinstance(error, RuntimeError)
    assert "controller FailsAt.act, at step 100 (0-based) of the episode of scenario seed 4" in str(error)


def test_a_controller_that_fails_in_reset_is_named_with_its_seed():
    with pytest.raises(baselines.ControllerError, match=r"FailsAt.reset, in reset of the episode of scenario "
                                                        r"seed 6 failed: ZeroDivisionError") as raised:
        baselines.evaluate(FailsAt(lambda: 1 / 0, seed=6, in_reset=True), [2, 4, 6])
    assert (raised.value.seed, raised.value.step) == (6, None)


def test_a_batched_controller_that_fails_names_every_seed_it_acted_for():
    class Batched(baselines.FeedbackPolicy):
        def act_batch(self, obs, info):
            if self.t == 7:
                raise ArithmeticError("overflow")
            return super().act_batch(obs, info)
    match = (r"Batched.act_batch, at step 7 \(0-based\) of the episodes of scenario seeds 3..5 "
             r"\(all 3 at once\)")
    with pytest.raises(baselines.ControllerError, match=match) as raised:
        baselines.evaluate(Batched(), [3, 4, 5])
    assert (raised.value.seed, raised.value.step) == ((3, 4, 5), 7)


def test_ctrl_c_inside_a_controller_stops_the_evaluation_as_ctrl_c_with_a_note_where():
    """A KeyboardInterrupt (Ctrl-C, and SIGTERM as files.Terminated) stops a run everywhere; evaluate does
    not turn it into a controller's failure, but says where it came."""
    with pytest.raises(KeyboardInterrupt) as raised:
        baselines.evaluate(FailsAt(_raise(KeyboardInterrupt())), [4])
    assert not isinstance(raised.value, baselines.ControllerError)
    assert raised.value.__notes__ == ["stopped in controller FailsAt.act, at step 100 (0-based) of the "
                                      "episode of scenario seed 4"]


@pytest.mark.parametrize("info,match", [
    ({}, r"HeuristicPolicy.act needs an info dict .* with info\['temperature_f'\]; it has \[\]"),
    ([], r"info\['temperature_f'\]; got list"),
    ({"temperature_f": "hot"}, r"info\['temperature_f'\] a number, finite, got 'hot'"),
    ({"temperature_f": float("nan")}, r"info\['temperature_f'\] a number, finite, got nan"),
    ({"temperature_f": 55.0}, r"info\['requested'\]; it has \['temperature_f'\]"),
    ({"temperature_f": 55.0, "enabled": [True]},
     r"info\['requested'\] of shape \(2,\), finite, got \[True\]"),
    (_info(55.0, [True, False], [3]), r"info\['on_time_steps'\] of shape \(2,\)"),
])
def test_the_heuristic_policy_names_what_is_wrong_with_its_info(info, match):
    with pytest.raises(ValueError, match=match):
        baselines.HeuristicPolicy().act(np.zeros(23), info)


def test_the_feedback_policy_names_what_is_wrong_with_its_info():
    policy = baselines.FeedbackPolicy()
    with pytest.raises(ValueError, match=r"FeedbackPolicy.act needs .* info\['setpoints_f'\]; it has "
                                         r"\['temperature_f'\]"):
        policy.act(np.zeros(23), {"temperature_f": 55.0})
    policy.reset_batch(2)
    with pytest.raises(ValueError, match=r"FeedbackPolicy.act_batch needs .* info\['temperature_f'\] of "
                                         r"shape \(2,\)"):
        policy.act_batch(np.zeros((2, 23)), {"temperature_f": np.zeros(3), "setpoints_f": np.zeros((2, 2))})
