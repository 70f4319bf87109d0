"""Speed figures, one JSON object per line: {"name": ..., "value": ..., "unit": ...}.

    python bench.py            # everything
    python bench.py --only env # names containing "env"

Each figure is the median of five repeats (this is a shared 2-core machine whose
speed varies from run to run); targets are in the issues and the README.
"""
import argparse
import json
import time

import numpy as np

import sim

REPEATS = 5


def _median_rate(run, work: float) -> float:
    """work / seconds, the median over REPEATS runs of ``run()``."""
    rates = []
    for _ in range(REPEATS):
        start = time.perf_counter()
        run()
        rates.append(work / (time.perf_counter() - start))
    return float(np.median(rates))


def env_single_steps_per_s() -> float:
    """One building, random actions, resets included."""
    env = sim.ChillerPlantEnv()
    actions = np.random.default_rng(0).uniform(-1, 1, (144, env.action_dim))
    steps = 144 * 20

    def run():
        for episode in range(20):
            env.reset(seed=episode)
            for a in actions:
                env.step(a)
    return _median_rate(run, steps)


def env_batch1024_steps_per_s() -> float:
    """Building-steps per second of 1,024 buildings stepped together, random actions, resets included."""
    env = sim.VecChillerPlantEnv(1024)
    actions = np.random.default_rng(0).uniform(-1, 1, (144, 1024, env.action_dim))

    def run():
        env.reset(seed=0)
        for a in actions:
            env.step(a)
    return _median_rate(run, 144 * 1024)


FIGURES = {
    "env_single_steps_per_s": (env_single_steps_per_s, "steps/s"),
    "env_batch1024_steps_per_s": (env_batch1024_steps_per_s, "building-steps/s"),
}


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--only", default="", help="run only the figures whose name contains this text")
    args = parser.parse_args()
    for name, (measure, unit) in FIGURES.items():
        if args.only in name:
            print(json.dumps({"name": name, "value": round(measure(), 3), "unit": unit}), flush=True)


if __name__ == "__main__":
    main()
