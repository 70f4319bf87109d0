"""The optimum from both sides (optimum.py): the best schedule and setpoints found beat every fixed schedule
and reach a local search; the return bound holds for every controller, every chiller pattern and setpoint of a
short episode, and is not loose; the schedule DP maximises its model by brute force."""
import numpy as np
import pytest

import baselines
import optimum
import sim
from helpers import run_episode

PLANT = sim.PlantConfig()
REALISTIC = sim.plant_preset("realistic")

# every task the README reports: the paper's (and at alpha_h = 10), the realistic plant's, the long-swap one
TASKS = [(PLANT, 30.0), (PLANT, 10.0), (REALISTIC, 30.0), (REALISTIC, 10.0),
         (REALISTIC, baselines.LONG_SWAP_ALPHA_H)]
REFERENCE_SEED = 10001   # where the PI setpoint law fell 306 short of a local search on the realistic plant


@pytest.fixture(scope="module")
def references():
    """task index -> (best_schedule_return, scripted_swap_study rows) on REFERENCE_SEED, each task computed
    once for the tests that share it."""
    cache = {}

    def get(task):
        if task not in cache:
            plant, alpha_h = TASKS[task]
            reward, seeds = sim.RewardConfig(alpha_h=alpha_h), [REFERENCE_SEED]
            cache[task] = (optimum.best_schedule_return(seeds, plant=plant, reward=reward),
                           baselines.scripted_swap_study(seeds, plant=plant, reward=reward))
        return cache[task]
    return get


@pytest.mark.parametrize("task", range(len(TASKS)))
def test_the_best_schedule_beats_every_periodic_schedule_of_every_overlap_on_the_simulator(task, references):
    (plant, alpha_h), (best, rows) = TASKS[task], references(task)
    reward = sim.RewardConfig(alpha_h=alpha_h)
    K = baselines.handover_overlap_steps(plant)
    # every overlap 0..K is in the family
    assert {row["overlap_steps"] for row in rows} == set(range(K + 1))
    assert best["task_return"] >= max(row["task_return"] for row in rows) - 1e-9
    # never: its setpoints
    assert best["task_return"] > best["never_swap_return"] >= rows[-1]["task_return"] - 1e-9
    assert best["held_steps"] == 0                             # no start the DP chose was held by a lockout
    assert best["dp_model_error"] < 1.0                        # the spaced DP's model is the simulator's here
    # The returned numbers are the simulator's: the returned schedule and setpoints, replayed, give them back.
    schedules = np.stack([baselines.handover_schedules(s, 144, ks)
                          for s, ks in zip(best["starts"], best["overlaps"])])
    replay = optimum.ScheduledSetpoints(plant, schedules, best["setpoints_f"])
    result = baselines.evaluate(replay, [REFERENCE_SEED], plant, None, reward)
    np.testing.assert_array_equal(result["episodes"]["task_return"], best["returns"])
    assert result["mean"]["chiller_starts"] == best["chiller_starts"]


class _Replay:
    """One episode's env actions (T, 2n), replayed (a :class:`baselines.Controller`)."""

    def __init__(self, actions):
        self.actions = actions

    def reset(self, seed=None):
        self.t = 0

    def act(self, obs, info):
        self.t += 1
        return self.actions[self.t - 1]


@pytest.mark.parametrize("task", range(len(TASKS)))
def test_no_controller_beats_the_return_bound(task, references, preset_plans):
    """HBP, the energy-optimal controller and every periodic schedule on two seeds, the best found on one."""
    (plant, alpha_h), (best, reference_rows) = TASKS[task], references(task)
    reward, seeds = sim.RewardConfig(alpha_h=alpha_h), [10000, REFERENCE_SEED]
    bounds = optimum.return_upper_bound(seeds, plant, reward=reward)["returns"]
    for seed, bound in zip(seeds, bounds):
        energy_optimal = _Replay(preset_plans["paper" if plant == PLANT else "realistic"][seed][1])
        returns = [baselines.evaluate(controller, [seed], plant, None, reward)["mean"]["task_return"]
                   for controller in (baselines.HeuristicPolicy(plant, reward), energy_optimal)]
        rows = (reference_rows if seed == REFERENCE_SEED
                else baselines.scripted_swap_study([seed], plant=plant, reward=reward))
        # every periodic schedule of every overlap
        returns += [row["task_return"] for row in rows]
        returns += best["returns"] if seed == REFERENCE_SEED else []      # the best found
        assert max(returns) <= bound
    assert bounds[1] - best["returns"][0] < 0.015 * bounds[1] + 50.0     # and the bound is not loose


# A batched local search on the simulator (per-step setpoint moves of 1, 0.3, 0.1 and 0.03 °F, hand-over
# starts moved by a step or deleted; 120 rounds), started from the previous reference's schedules and PI
# setpoints (4297.3 and 1678.9 there), found these returns on REFERENCE_SEED of the realistic plant,
# alpha_h = 30 and 10.
LOCAL_SEARCH = {30.0: 4602.99, 10.0: 1792.42}


@pytest.mark.parametrize("task", [2, 3])
def test_the_best_schedule_reaches_a_local_search_from_the_previous_reference(task, references):
    assert references(task)[0]["returns"][0] >= 0.998 * LOCAL_SEARCH[TASKS[task][1]]


def test_the_best_schedule_is_deterministic():
    # 3 hours: the same code, a quarter of the time
    scenario = sim.ScenarioConfig(episode_steps=36)
    first, again = (optimum.best_schedule_return([REFERENCE_SEED], REALISTIC, scenario) for _ in range(2))
    for key in ("returns", "starts", "overlaps", "setpoints_f", "kinds", "never_swap_return", "dp_return"):
        assert again[key] == first[key]


@pytest.mark.parametrize("plant", [PLANT, REALISTIC])
def test_the_return_bound_holds_for_every_chiller_pattern_and_setpoint_on_a_short_episode(plant):
    """Brute force on a 4-step episode: every sequence of request patterns (none, 0, 1, both) at 38, 42
    or 46 °F."""
    import itertools
    scenario, reward = sim.ScenarioConfig(episode_steps=4), sim.RewardConfig()
    patterns = np.array(list(itertools.product([False, True], repeat=8)), dtype=bool).reshape(-1, 4, 2)
    setpoints = np.tile([38.0, 42.0, 46.0], len(patterns))[:, None]
    cases = np.repeat(patterns, 3, axis=0)
    for seed in (0, REFERENCE_SEED):
        env = sim.VecChillerPlantEnv(len(cases), plant, scenario, reward)
        env.reset(seed=[seed] * len(cases))
        total = sum(env.step(sim.encode_action(cases[:, t], setpoints, plant))[1] for t in range(4))
        bound = optimum.return_upper_bound([seed], plant, scenario, reward)["returns"][0]
        assert total.max() <= bound <= total.max() + 5.0


def test_the_compressor_floor_is_below_every_running_compressor():
    condenser = np.array([55.0, 85.0, 115.0])
    setpoints = np.linspace(38.0, 46.0, 801)
    for plant in (PLANT, REALISTIC):
        floor = optimum.compressor_floor_kw(condenser, plant)
        capacity, full_load = sim.chiller_curves(setpoints[None, :], condenser[:, None], plant)
        # any duty draws at least this
        least = sim.compressor_power_kw(0.0, capacity, full_load, plant).min(axis=1)
        assert (floor <= least).all() and (floor >= 0.999 * least).all()


def test_the_return_bound_and_the_replay_validate():
    with pytest.raises(ValueError, match="PlantConfig.n_chillers = 2"):
        optimum.return_upper_bound([0], sim.PlantConfig(n_chillers=3))
    with pytest.raises(ValueError, match="setpoints_f"):
        optimum.ScheduledSetpoints(PLANT, np.zeros((144, 2), dtype=bool), np.zeros(143))
    # one schedule replays alike on a single env (act) and a vector env (act_batch)
    schedule = baselines.handover_schedules([40, 90], 144, 0)
    replay = optimum.ScheduledSetpoints(REALISTIC, schedule, np.linspace(40.0, 46.0, 144))
    single = run_episode(replay, 7, env=sim.ChillerPlantEnv(REALISTIC))["return"]
    batch = baselines.run_episodes(replay, [7, 7], REALISTIC)["reward"].sum(axis=1)
    assert batch[0] == batch[1] and single == pytest.approx(batch[0], rel=1e-12)


@pytest.mark.parametrize("plant", [PLANT, REALISTIC])
def test_the_schedule_dp_maximises_its_model_over_every_schedule_and_overlap_the_plant_runs(plant):
    """Brute force on a 7-step episode: every start list and every overlap per start (0..K) that the plant
    runs as asked (no start held)."""
    import itertools
    scenario, reward = sim.ScenarioConfig(episode_steps=7), sim.RewardConfig(alpha_h=300.0)
    T, K = scenario.episode_steps, baselines.handover_overlap_steps(plant)
    plans = [(s, list(ks)) for mask in range(2 ** T) for s in [[u for u in range(T) if mask >> u & 1]]
             for ks in itertools.product(range(K + 1), repeat=len(s))]
    schedules = np.stack([baselines.handover_schedules(s, T, ks) for s, ks in plans])
    traces = baselines.run_episodes(baselines.ScheduledFeedback(plant, schedules), [3] * len(plans), plant,
                                    scenario, reward)
    initial = np.array([[True, False]])
    real_starts = lambda s, asked: all(not np.concatenate([initial, asked])[u, (j + 1) % 2]
                                       for j, u in enumerate(s))
    # as the plant was asked, and every start a start of an idle chiller
    runnable = [p for p, ran, asked in zip(plans, traces["enabled"], schedules) if (ran == asked).all()
                and real_starts(p[0], asked)]
    base_nb, start_cost, _ = optimum.schedule_model([3], plant, scenario, reward)
    values = [optimum.schedule_model_return(s, base_nb[0], start_cost[0], reward, ks) for s, ks in runnable]
    locks = [sim._steps_to_cover(getattr(plant, f), plant.step_s) for f in ("min_start_to_start_s",
                                                                            "min_stop_to_start_s")]
    starts, overlaps, value = optimum._schedule_dp(base_nb[0], start_cost[0], reward, *locks)
    assert (starts, overlaps) in runnable
    assert value == pytest.approx(max(values), abs=1e-9)
    assert value == pytest.approx(optimum.schedule_model_return(starts, base_nb[0], start_cost[0], reward,
                                                                overlaps))
    # With a spacing rule (here 3, 2, 1 steps after a hand-over of overlap 0, 1, 2): the best spaced plan.
    spacing = [3, 2, 1][:K + 1]
    spaced = [i for i, (s, ks) in enumerate(runnable)
              if all(u2 - u1 >= spacing[k1] for u1, u2, k1 in zip(s, s[1:], ks))]
    starts, overlaps, value = optimum._schedule_dp(base_nb[0], start_cost[0], reward, *locks, spacing=spacing)
    assert (starts, overlaps) in [runnable[i] for i in spaced]
    assert value == pytest.approx(max(values[i] for i in spaced), abs=1e-9)


def test_the_best_schedule_validates_its_plant():
    with pytest.raises(ValueError, match="n_chillers = 2"):
        optimum.best_schedule_return([0], plant=sim.PlantConfig(n_chillers=3))


