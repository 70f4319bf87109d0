"""Controllers from outside the project, for the tests of --controller (reproduce.py, baselines.py)."""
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


NOT_CALLABLE = 3
