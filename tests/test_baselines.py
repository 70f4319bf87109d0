"""The heuristic policy's rules on scripted traces, the feedback controller and the model-based reference."""
import numpy as np
import pytest

import baselines
import sim
from helpers import run_episode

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
    np.testing.assert_allclose(setpoints, [41.0, 41.0])              # paper §5.3: fixed 41 °F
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
def test_model_reference_holds_the_band_hands_over_once_and_beats_feedback(seed):
    reference = run_episode(baselines.ModelPredictiveReference(), seed)
    assert reference["violations"] == 0
    assert reference["in_band"] >= 0.97
    assert reference["starts"] == 1                                 # one hand-over at mid-episode
    same_schedule = run_episode(baselines.FeedbackPolicy(n_on=1, swap_every=72), seed)
    assert reference["energy_kwh"] < same_schedule["energy_kwh"]


def test_model_reference_detects_a_different_plant():
    env = sim.ChillerPlantEnv()
    obs, info = env.reset(seed=1)
    reference = baselines.ModelPredictiveReference()
    reference.reset(seed=2)                                          # not the env's seed
    with pytest.raises(RuntimeError, match="out of sync"):
        reference.act(obs, info)
    with pytest.raises(RuntimeError, match="reset"):
        baselines.ModelPredictiveReference().act(obs, info)
