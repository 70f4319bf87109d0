"""Speed figures, one JSON object per line: {"name": ..., "value": ..., "unit": ..., "min": ..., "max": ...}.

    python bench.py              # everything (about 3 minutes)
    python bench.py --only env   # the figures whose name contains "env"
    python bench.py --only train --repeats 3

Each figure is the median over repeats, with the range ("min", "max"): these are shared
2-core machines whose speed varies from minute to minute. Learners run on one BLAS thread,
as in training (reproduce.py runs two trainings side by side, one per core).

Figures:
    env_single_steps_per_s       one building, random actions, resets included
    env_batch1024_steps_per_s    building-steps/s of 1,024 buildings stepped together
    update_ms_<preset>           one learner.update() at batch 256, the sizes training uses
    update_ms_sac_sb3            one update of the sac_sb3 agent's learner (SAC at SB3's settings: 256 x 256)
    update_ms_<preset>_w256      one update at the best-shot grid's width, two hidden layers of 256 (what a
                                 grid point's update costs against the default's 64 x 64)
    train_steps_per_s_<agent>    env steps/s of hvac_hrl.train at the default profile's settings
                                 (hrl: LLA and HLA; dmpo: the flat agent), with learning running
    train_200k_core_s_<agent>    the core-seconds of a default 200k training of a best-shot grid point or
                                 base, projected from 3 rounds: only when --only names them (--only
                                 train_200k --repeats 1: about 15 minutes), not in the default run

Targets: env_single >= 20,000 steps/s, env_batch1024 >= 2,000,000 building-steps/s; one
update at batch 256: DMPO <= 8 ms, D4PG <= 4 ms, DDPG <= 3 ms (SAC has none: it is not one of the paper's).
"""
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")   # before NumPy loads its BLAS

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

import agents  # noqa: E402
import checks  # noqa: E402
import files  # noqa: E402
import hvac_hrl  # noqa: E402
import registry  # noqa: E402
import sim  # noqa: E402

REPEATS = 5
EPISODE_STEPS = sim.ScenarioConfig().episode_steps   # 144 five-minute steps (paper §5.2: 12 hours)
TRAIN_ROUNDS = 3     # rounds of num_envs episodes per training figure; the first only fills replay


def _rates(run, work: float, repeats: int) -> list:
    """work / seconds of ``repeats`` runs of ``run()``."""
    rates = []
    for _ in range(repeats):
        start = time.perf_counter()
        run()
        rates.append(work / (time.perf_counter() - start))
    return rates


def env_single_steps_per_s(repeats: int) -> list:
    """One building, random actions, resets included."""
    env = sim.ChillerPlantEnv()
    actions = np.random.default_rng(0).uniform(-1, 1, (EPISODE_STEPS, env.action_dim))

    def run():
        for episode in range(20):
            env.reset(seed=episode)
            for a in actions:
                env.step(a)
    return _rates(run, EPISODE_STEPS * 20, repeats)


def env_batch1024_steps_per_s(repeats: int) -> list:
    """Building-steps per second of 1,024 buildings stepped together, random actions, resets included."""
    env = sim.VecChillerPlantEnv(1024)
    actions = np.random.default_rng(0).uniform(-1, 1, (EPISODE_STEPS, 1024, env.action_dim))

    def run():
        env.reset(seed=0)
        for a in actions:
            env.step(a)
    return _rates(run, EPISODE_STEPS * 1024, repeats)


def update_sizes(kind: str) -> tuple:
    """(obs_dim, action_dim) that training uses: the flat agents' observation and action (all presets
    but dmpo_discrete), the high-level agent's observation and its (patterns x step goals) heads."""
    env = sim.ChillerPlantEnv()
    if kind == "dmpo_discrete":
        return env.obs_dim, (len(hvac_hrl.enable_patterns(env.n_chillers)), len(hvac_hrl.STEP_GOALS))
    return env.obs_dim, env.action_dim


def update_ms(kind: str, repeats: int, agent: str | None = None) -> list:
    """Milliseconds of one learner.update() at batch 256 with the default sizes (see update_sizes), or with
    the learner overrides of the registered ``agent`` (its flat learner's or LLA's preset is ``kind``, or
    its HLA's if ``kind`` is dmpo_discrete); each repeat is the median of 60 updates."""
    obs_dim, action_dim = update_sizes(kind)
    overrides = {}
    if agent is not None:
        config = default_training(agent)
        overrides = config.hla_learner_overrides if kind == "dmpo_discrete" else config.learner_overrides
    if kind == "dmpo_discrete":
        overrides = {**hvac_hrl.HLA_LEARNER, **overrides}                                    # as the HLA
    learner = agents.make_learner(kind, obs_dim, action_dim, seed=0, **overrides)
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(2000, obs_dim))
    learner.observe(obs, learner.act(obs, explore=True), rng.normal(size=2000), np.full(2000, 0.99),
                    rng.normal(size=(2000, obs_dim)))
    for _ in range(10):
        learner.update()
    out = []
    for _ in range(repeats):
        times = []
        for _ in range(60):
            start = time.perf_counter()
            learner.update()
            times.append(time.perf_counter() - start)
        out.append(1e3 * float(np.median(times)))
    return out


def default_training(agent: str) -> hvac_hrl.AgentConfig:
    """The default profile's main-part AgentConfig (hvac_hrl.training_config)."""
    return hvac_hrl.training_config(agent, "default", "main")[0]


def train_steps_per_s(agent: str, repeats: int) -> list:
    """Env steps per second of ``hvac_hrl.train`` at the default profile, learning included.

    Each repeat trains TRAIN_ROUNDS rounds of num_envs episodes and times the rounds after the
    first (in the first the replay fills and hardly any update runs; after it every update runs).
    """
    config = default_training(agent)
    out = []
    for seed in range(repeats):
        stamps = []
        hvac_hrl.train(agent, TRAIN_ROUNDS * config.num_envs * EPISODE_STEPS, seed, config, progress=False,
                       on_episode=lambda done, stamps=stamps: stamps.append((done, time.perf_counter())))
        (first_steps, first_time), (last_steps, last_time) = stamps[0], stamps[-1]
        out.append((last_steps - first_steps) / (last_time - first_time))
    return out


def train_200k_core_s(agent: str, repeats: int) -> list:
    """Core-seconds of ``agent``'s default-profile training (main part), projected from TRAIN_ROUNDS rounds
    (each repeat another seed): its first round (the replay fills, few updates) plus the profile's other
    rounds at the mean of the rounds after it."""
    config, steps = hvac_hrl.training_config(agent, "default", "main")
    rounds, out = registry.training_rounds(steps, config.num_envs), []
    for seed in range(repeats):
        stamps = [time.perf_counter()]
        hvac_hrl.train(agent, TRAIN_ROUNDS * config.num_envs * EPISODE_STEPS, seed, config, progress=False,
                       on_episode=lambda done, stamps=stamps: stamps.append(time.perf_counter()))
        times = np.diff(stamps)
        out.append(float(times[0] + (rounds - 1) * np.mean(times[1:])))
    return out


FIGURES = {
    "env_single_steps_per_s": (env_single_steps_per_s, "steps/s"),
    "env_batch1024_steps_per_s": (env_batch1024_steps_per_s, "building-steps/s"),
    "update_ms_ddpg": (lambda r: update_ms("ddpg", r), "ms"),
    "update_ms_d4pg": (lambda r: update_ms("d4pg", r), "ms"),
    "update_ms_dmpo": (lambda r: update_ms("dmpo", r), "ms"),
    "update_ms_dmpo_discrete": (lambda r: update_ms("dmpo_discrete", r), "ms"),
    "update_ms_sac": (lambda r: update_ms("sac", r), "ms"),
    "update_ms_sac_sb3": (lambda r: update_ms("sac", r, agent="sac_sb3"), "ms"),
    "update_ms_d4pg_w256": (lambda r: update_ms("d4pg", r, agent="d4pg_x1_w256"), "ms"),
    "update_ms_dmpo_w256": (lambda r: update_ms("dmpo", r, agent="dmpo_x1_w256"), "ms"),
    "update_ms_dmpo_discrete_w256": (lambda r: update_ms("dmpo_discrete", r, agent="hrl_x1_w256"), "ms"),
    "update_ms_sac_w256": (lambda r: update_ms("sac", r, agent="sac_x1_w256"), "ms"),
    "train_steps_per_s_hrl": (lambda r: train_steps_per_s("hrl", r), "env steps/s"),
    "train_steps_per_s_dmpo": (lambda r: train_steps_per_s("dmpo", r), "env steps/s"),
}


# The grid's figures (--only names them; each a few minutes at --repeats 1): its bases, then its points.
_GRID = registry.learned_agents("grid")
GRID_FIGURES = {f"train_200k_core_s_{agent}": (lambda r, agent=agent: train_200k_core_s(agent, r), "core-s")
                for agent in dict.fromkeys([registry.grid_point(a)[0] for a in _GRID] + list(_GRID))}


MAX_REPEATS = 1000   # --repeats: a typo guard (a repeat of the training figures takes a minute or more)


def main(argv=None):
    files.guard_streams("exit")          # the printed lines are the result: a reader gone early ends the run
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    checks.add_once(parser, "--only", default=None,
                    help="run only the figures whose name contains this text (default: every figure)")
    checks.add_once(parser, "--repeats", type=int, default=REPEATS,
                    help=f"repeats per figure, 1..{MAX_REPEATS} (default {REPEATS})")
    args = parser.parse_args(argv)
    if args.only is not None and not args.only.strip():
        parser.error(f"--only takes part of a figure's name ({', '.join(FIGURES)}), got {args.only!r}")
    every = {**FIGURES, **GRID_FIGURES}
    chosen = list(FIGURES) if args.only is None else [name for name in every if args.only in name]
    if not chosen:
        parser.error(f"--only {args.only!r} matches no figure; the figures are: {', '.join(FIGURES)} and "
                     "train_200k_core_s_<a grid point or its base>")
    if not 1 <= args.repeats <= MAX_REPEATS:
        parser.error(f"--repeats must be in 1..{MAX_REPEATS}, got {args.repeats:,}")
    agents.use_fast_allocator()
    for name in chosen:
        measure, unit = every[name]
        values = measure(args.repeats)
        print(json.dumps({"name": name, "value": round(float(np.median(values)), 3), "unit": unit,
                          "min": round(float(np.min(values)), 3), "max": round(float(np.max(values)), 3)}),
              flush=True)
    return files.exit_status()


if __name__ == "__main__":
    sys.exit(main())
