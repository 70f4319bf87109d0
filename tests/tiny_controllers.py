"""Controllers from outside the project, for the tests of --controller (reproduce.py, baselines.py)."""
import os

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
