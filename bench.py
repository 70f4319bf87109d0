"""Speed figures, one JSON object per line: {"name": ..., "value": ..., "unit": ...}.

    python bench.py              # everything
    python bench.py --only env   # the figures whose name contains "env"

Each figure is a median over repeats: these are shared 2-core machines whose
speed varies from minute to minute. Learners run on one BLAS thread, as in
training (reproduce.py runs two trainings side by side, one per core).
Targets: env_single >= 20,000 steps/s, env_batch1024 >= 2,000,000
building-steps/s; one update at batch 256: DMPO <= 8 ms, D4PG <= 4 ms,
DDPG <= 3 ms.
"""
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")   # before NumPy loads its BLAS

import argparse  # noqa: E402
import json  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

import agents  # noqa: E402
import sim  # noqa: E402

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


def update_ms(kind: str) -> float:
    """Median milliseconds of one learner.update() at batch 256 with the default sizes:
    the flat agents' observation (19) and action (4); the high-level agent's 4 x 8 joint actions."""
    obs_dim = sim.ChillerPlantEnv().obs_dim
    action_dim = (4, 8) if kind == "dmpo_discrete" else 4
    learner = agents.make_learner(kind, obs_dim, action_dim, seed=0)
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(2000, obs_dim))
    learner.observe(obs, learner.act(obs, explore=True), rng.normal(size=2000), np.full(2000, 0.99),
                    rng.normal(size=(2000, obs_dim)))
    for _ in range(10):
        learner.update()
    times = []
    for _ in range(300):
        start = time.perf_counter()
        learner.update()
        times.append(time.perf_counter() - start)
    return 1e3 * float(np.median(times))


FIGURES = {
    "env_single_steps_per_s": (env_single_steps_per_s, "steps/s"),
    "env_batch1024_steps_per_s": (env_batch1024_steps_per_s, "building-steps/s"),
    "update_ms_ddpg": (lambda: update_ms("ddpg"), "ms"),
    "update_ms_d4pg": (lambda: update_ms("d4pg"), "ms"),
    "update_ms_dmpo": (lambda: update_ms("dmpo"), "ms"),
    "update_ms_dmpo_discrete": (lambda: update_ms("dmpo_discrete"), "ms"),
}


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--only", default="", help="run only the figures whose name contains this text")
    args = parser.parse_args()
    agents.use_fast_allocator()
    for name, (measure, unit) in FIGURES.items():
        if args.only in name:
            print(json.dumps({"name": name, "value": round(measure(), 3), "unit": unit}), flush=True)


if __name__ == "__main__":
    main()
