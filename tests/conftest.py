"""Make the flat top-level modules (sim, agents, ...) importable from tests/; the fixtures two test modules
share."""
import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

import pytest  # noqa: E402  (after the path: the fixtures below import the project's modules)

import baselines  # noqa: E402
import sim  # noqa: E402
from helpers import BOUND_SEEDS  # noqa: E402


@pytest.fixture(scope="session")
def preset_plans():
    """{preset: {seed: (energy-optimal episode energy (kWh), its actions (T, 2n))}}, a hand-over, on
    BOUND_SEEDS."""
    out = {}
    for preset in ("paper", "realistic"):
        plant, out[preset] = sim.plant_preset(preset), {}
        for seed in BOUND_SEEDS:
            actions, _, energy, _, feasible = baselines.EnergyOptimalController(plant).plan(seed)
            assert feasible
            out[preset][seed] = (energy, actions)
    return out


@pytest.fixture(scope="session")
def preset_optimal(preset_plans):
    """{preset: {seed: energy-optimal episode energy (kWh), a hand-over}} on BOUND_SEEDS, both presets."""
    return {preset: {seed: plan[0] for seed, plan in plans.items()} for preset, plans in preset_plans.items()}
