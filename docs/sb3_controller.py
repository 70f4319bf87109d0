"""A Stable-Baselines3 policy as a controller of this project: train it, then evaluate it as the agents are.

The worked example of docs/USING_WITH_SB3.md. It needs Gymnasium, PyTorch and Stable-Baselines3, which the
project's own files do not (see that page for the install). From the repository's root:

    # saves runs/sb3/sac_realistic_alpha_h10.zip
    python docs/sb3_controller.py train --algo sac --steps 100000
    # seeds 10000-10019, as reproduce.py's agents
    python docs/sb3_controller.py evaluate

:func:`make_controller` is the factory for ``reproduce.py --controller docs.sb3_controller:make_controller``
(that flag is being added): it loads the model named by the environment variable ``HVAC_SB3_MODEL`` (else
:data:`DEFAULT_MODEL`) and returns a :class:`SB3Controller`, which has the interface of
``baselines.Controller``: ``reset(seed=None)`` and ``act(obs, info) -> action``.
"""
from __future__ import annotations

import argparse
import json
import os
import pathlib
import platform
import sys
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:            # plumbing: run as a script from docs/, import the flat modules
    sys.path.insert(0, str(ROOT))

import baselines  # noqa: E402
import hvac_hrl  # noqa: E402
import sim  # noqa: E402

# the environment variable make_controller reads
MODEL_ENV = "HVAC_SB3_MODEL"
# train's default output (not committed)
DEFAULT_MODEL = ROOT / "runs" / "sb3" / "sac_realistic_alpha_h10.zip"
TASK = {"plant": "realistic", "reward": {"alpha_h": 10.0}}          # the task of docs/USING_WITH_SB3.md
# SB3's continuous-action off-policy learners
ALGOS = ("sac", "ddpg")
EVAL_SEEDS = range(hvac_hrl.EVAL_SEED_BASE, hvac_hrl.EVAL_SEED_BASE + 20)   # the project's evaluation seeds
REPORTED = ("task_return", "energy_kwh", "chiller_starts", "violation_steps", "handovers", "short_cycles")


class SB3Controller:
    """A trained SB3 model behind ``baselines.Controller``: the greedy (deterministic) action of its policy.

    Args:
        model: a loaded SB3 model (``SAC.load(...)``), trained on ``plant``, ``scenario``, ``reward``.
        plant, scenario, reward: the sim configs it was trained on; ``baselines.evaluate`` uses them when
            it is not given its own.
    """

    def __init__(self, model, plant: sim.PlantConfig, scenario: sim.ScenarioConfig, reward: sim.RewardConfig):
        self.model, self.plant, self.scenario, self.reward = model, plant, scenario, reward

    def reset(self, seed: int | None = None) -> None:
        """A new episode: nothing to do, the policy has no memory (the observation is Markov)."""

    def act(self, obs: np.ndarray, info: dict) -> np.ndarray:
        """The policy's action for ``obs`` (obs_dim,): shape (2n,), in [-1, 1], float64."""
        action, _ = self.model.predict(obs, deterministic=True)
        return np.asarray(action, dtype=np.float64)


def make_controller(path: str | os.PathLike | None = None) -> SB3Controller:
    """Load a model saved by ``train`` and wrap it: the factory ``reproduce.py --controller`` calls.

    Args:
        path: the model's .zip; None reads ``$HVAC_SB3_MODEL``, else :data:`DEFAULT_MODEL`. The .json that
            ``train`` writes beside it names the algorithm and the task (without it: SAC on :data:`TASK`).
    """
    import gym_env  # here, not at the top: imports Gymnasium
    path = pathlib.Path(path or os.environ.get(MODEL_ENV) or DEFAULT_MODEL)
    if not path.exists():
        raise FileNotFoundError(f"no SB3 model at {path}: train one with "
                                f"`python docs/sb3_controller.py train`, "
                                f"or set {MODEL_ENV} to a model's .zip")
    meta_path = path.with_suffix(".json")
    meta = json.loads(meta_path.read_text()) if meta_path.exists() else {"algo": "sac", "task": TASK}
    model = _algo_class(meta["algo"]).load(str(path), device="cpu")
    return SB3Controller(model, *gym_env.task_configs(**meta["task"]))


def train(algo: str, steps: int, seed: int, out: pathlib.Path) -> dict:
    """Train SB3's ``algo`` with its default settings for ``steps`` env steps on :data:`TASK`; save the model
    to ``out`` and, beside it, a .json of the algorithm, task, versions and wall time (returned)."""
    import gymnasium as gym
    import torch

    import gym_env  # noqa: F401  (registers sim.GYM_ENV_ID)
    # small networks: one thread is as fast and leaves the other core free
    torch.set_num_threads(1)
    env = gym.make(sim.GYM_ENV_ID, **TASK)
    model = _algo_class(algo)("MlpPolicy", env, seed=seed, device="cpu", verbose=0)
    start = time.perf_counter()
    model.learn(total_timesteps=steps)
    seconds = time.perf_counter() - start
    out.parent.mkdir(parents=True, exist_ok=True)
    model.save(str(out))
    meta = {"algo": algo, "task": TASK, "steps": steps, "seed": seed, "train_seconds": round(seconds, 1),
            "versions": _versions()}
    out.with_suffix(".json").write_text(json.dumps(meta, indent=1) + "\n")
    return meta


def evaluate(path: str | os.PathLike | None = None) -> dict:
    """The episode means of :data:`REPORTED` over :data:`EVAL_SEEDS` (``baselines.evaluate``, the one
    definition of every metric), on the task of docs/USING_WITH_SB3.md."""
    controller = make_controller(path)
    result = baselines.evaluate(controller, EVAL_SEEDS, plant=sim.plant_preset("realistic"),
                                reward=sim.RewardConfig(alpha_h=10.0))
    return {key: result["mean"][key] for key in REPORTED}


def _algo_class(algo: str):
    import stable_baselines3
    if algo not in ALGOS:
        raise ValueError(f"algo must be one of {list(ALGOS)}, got {algo!r}")
    return getattr(stable_baselines3, algo.upper())


def _versions() -> dict:
    import gymnasium
    import stable_baselines3
    import torch
    return {"python": platform.python_version(), "numpy": np.__version__, "torch": torch.__version__,
            "stable_baselines3": stable_baselines3.__version__, "gymnasium": gymnasium.__version__}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)
    learn = commands.add_parser("train", help="train an SB3 learner on the task, save the model")
    learn.add_argument("--algo", choices=ALGOS, default="sac", help="SB3 algorithm (default: sac)")
    learn.add_argument("--steps", type=int, default=100_000, help="env steps (default: 100000)")
    learn.add_argument("--seed", type=int, default=0,
                       help="SB3's seed: network, exploration, scenarios (default: 0)")
    learn.add_argument("--out", type=pathlib.Path, default=DEFAULT_MODEL,
                       help=f"model path (default: {DEFAULT_MODEL})")
    judge = commands.add_parser("evaluate", help="evaluate a saved model on seeds 10000-10019")
    judge.add_argument("--model", type=pathlib.Path, default=None, help=f"model path (default: ${MODEL_ENV}, "
                                                                         f"else {DEFAULT_MODEL})")
    args = parser.parse_args(argv)
    if args.command == "train":
        print(json.dumps(train(args.algo, args.steps, args.seed, args.out), indent=1))
    else:
        print(json.dumps(evaluate(args.model), indent=1))


if __name__ == "__main__":
    main()
