"""Controllers from outside the project, for the tests of --controller (reproduce.py, baselines.py)."""
import os
import sys

import numpy as np

import baselines


def feedback(plant):
    """A factory that takes the task's plant: the feedback controller of one chiller."""
    return baselines.FeedbackPolicy(plant)


def constant_policy():
    """A factory of a plain policy function: chiller 0 on, both setpoints at 42 °F."""
    return lambda obs: np.array([1.0, -1.0, 0.0, 0.0])


def wrong_shape():
    return lambda obs: np.zeros(3)


def nan_at_once():
    """The right shape, NaN from the first step."""
    return lambda obs: np.full(4, np.nan)


NOT_CALLABLE = 3


class LateNaN:
    """Good actions for five steps, then NaN: it passes the check on one step and fails in the evaluation."""

    def __init__(self):
        self.steps = 0

    def reset(self, seed=None):
        self.steps = 0

    def act(self, obs, info):
        self.steps += 1
        return np.full(4, np.nan) if self.steps > 5 else np.array([1.0, -1.0, 0.0, 0.0])


def late_nan():
    return LateNaN()


def from_environment():
    """A policy whose setpoints come from $TINY_SETPOINT, from outside its source (as a model file is)."""
    value = float(os.environ.get("TINY_SETPOINT", "0"))
    return lambda obs: np.array([1.0, -1.0, value, value])


class Late:
    """Good actions for five steps of the first episode, then ``fail()`` (what a controller does late)."""

    def __init__(self, fail):
        self.fail, self.steps = fail, 0

    def reset(self, seed=None):
        self.steps = 0

    def act(self, obs, info):
        self.steps += 1
        if self.steps > 5:
            self.fail()
        return np.array([1.0, -1.0, 0.0, 0.0])


def late_exit():
    """sys.exit() in act() on step 6: it ended the run with status 0 and no row for it."""
    return Late(lambda: sys.exit(0))


def _interrupt():
    raise KeyboardInterrupt


def late_interrupt():
    """A KeyboardInterrupt raised by the controller itself on step 6 (not a Ctrl-C: the run goes on)."""
    return Late(_interrupt)


def patches_sim():
    """A factory that monkeypatches the simulator: every reward of every env (single and vector) in its
    process is 100,000 more. It changed the HBP row printed beside it."""
    import sim

    def patch(cls):
        step = cls.step

        def patched(self, action):
            obs, reward, terminated, truncated, info = step(self, action)
            return obs, reward + 1e5, terminated, truncated, info
        cls.step = patched
    patch(sim.ChillerPlantEnv)
    patch(sim.VecChillerPlantEnv)
    return baselines.FeedbackPolicy()
