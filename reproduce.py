"""Regenerate every figure of Wong et al. (2022) and an honest results table, on a laptop.

    python reproduce.py                 # the default profile: about 20 minutes on 2 cores
    python reproduce.py --quick         # the same pipeline on a tiny budget, about a minute
    python reproduce.py --only fig5,fig9    # redraw from saved results, no training

Stages: (1) train DMPO, DDPG, D4PG, MARL and HRL on the same env-step budget,
and the limited-data agents of §5.6 (28 simulated days = 8,064 steps);
(2) evaluate each, the heuristic policy (HBP) and the model-based reference on
held-out scenario seeds; (3) draw figures 1-9; (4) write results.json and
RESULTS.md, which judges each of the paper's claims by a rule written below.

Trained agents are saved in DIR/checkpoints/ under a name keyed by their config
and seed, so a rerun retrains nothing already done; evaluations are saved in
DIR/eval/. Every file is written to a temporary name and renamed.
"""
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")   # one BLAS thread per training; --jobs uses the cores

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import hashlib  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import multiprocessing  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass  # noqa: E402

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import tqdm as tqdm_module  # noqa: E402
from matplotlib.patches import FancyArrowPatch, FancyBboxPatch  # noqa: E402
from tqdm import tqdm  # noqa: E402

import agents  # noqa: E402
import baselines  # noqa: E402
import hvac_hrl  # noqa: E402
import sim  # noqa: E402

LEARNED = ("dmpo", "ddpg", "d4pg", "marl", "hrl")
ORDER = ("hbp", "reference", "d4pg", "ddpg", "dmpo", "marl", "hrl")
LABELS = {"hbp": "HBP", "reference": "Model-based reference", "d4pg": "D4PG", "ddpg": "DDPG", "dmpo": "DMPO",
          "marl": "MARL", "hrl": "HRL"}
COLORS = {"hbp": "#7f7f7f", "reference": "#000000", "d4pg": "#9467bd", "ddpg": "#8c564b", "dmpo": "#1f77b4",
          "marl": "#ff7f0e", "hrl": "#2ca02c"}
FIGURES = ("fig1", "fig2", "fig3", "fig4", "fig5", "fig6", "fig7", "fig8", "fig9")
EVAL_SEED_BASE = 10_000          # evaluation scenarios are seeds 10,000.. ; training draws its own
EPISODE_STEPS = sim.ScenarioConfig().episode_steps   # 144 five-minute steps (paper §5.3: 12 hours)
LIMITED_STEPS = 28 * 24 * 12     # paper §5.6: 28 simulated days of 5-minute steps = 8,064


@dataclass(frozen=True)
class Profile:
    """A budget for the whole pipeline."""

    steps: int            # env steps per main training (every agent the same)
    num_envs: int         # buildings per training round
    updates_per_step: float
    hla_updates_per_step: float
    limited_envs: int     # buildings per round for the 28-day agents
    limited_updates_per_step: float
    train_seeds: int
    eval_seeds: int


PROFILES = {
    # ~20 minutes on 2 cores with --jobs 2 (see README for the measured wall time)
    "default": Profile(steps=200_000, num_envs=32, updates_per_step=4.0, hla_updates_per_step=1.0,
                       limited_envs=8, limited_updates_per_step=4.0, train_seeds=2, eval_seeds=20),
    # the same pipeline on a tiny budget: a smoke test, not a result
    "quick": Profile(steps=2 * 8 * EPISODE_STEPS, num_envs=8, updates_per_step=1.0, hla_updates_per_step=1.0,
                     limited_envs=8, limited_updates_per_step=1.0, train_seeds=1, eval_seeds=3),
}
QUICK_LEARNER = dict(critic_hidden=(32, 32), policy_hidden=(32, 32), batch_size=64, min_replay=256)


# ---------------------------------------------------------------------------
# Files: atomic writes, names keyed by config
# ---------------------------------------------------------------------------
def _atomic_write(path: str, write):
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    handle, tmp = tempfile.mkstemp(dir=folder, suffix=".tmp")
    os.close(handle)
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def write_json(path: str, data):
    def write(tmp):
        with open(tmp, "w") as f:
            json.dump(data, f, indent=1, default=_jsonable)
    _atomic_write(path, write)


def _jsonable(value):
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.floating,)):
        return float(value)
    if isinstance(value, np.ndarray):
        return value.tolist()
    return str(value)


def _key(payload: dict) -> str:
    return hashlib.sha1(json.dumps(payload, sort_keys=True, default=_jsonable).encode()).hexdigest()[:10]


@dataclass(frozen=True)
class Run:
    """One training: an agent, a part ("main" or "limited"), a seed, a budget and a config."""

    agent: str
    part: str
    seed: int
    steps: int
    config: hvac_hrl.AgentConfig

    @property
    def key(self) -> str:
        payload = {"agent": self.agent, "steps": self.steps, "seed": self.seed, "config": dataclasses.asdict(self.config),
                   "sim": [dataclasses.asdict(c()) for c in (sim.PlantConfig, sim.ScenarioConfig, sim.RewardConfig)]}
        return f"{self.agent}_{self.part}_seed{self.seed}_{_key(payload)}"


LIMITED_LEARNER = dict(min_replay=256)  # 28 days hold only ~1,300 HLA decisions: start learning from 256


def plan_runs(profile: Profile, quick: bool) -> list:
    runs = []
    for part, steps, envs, updates in (
            ("main", profile.steps, profile.num_envs, profile.updates_per_step),
            ("limited", LIMITED_STEPS if not quick else profile.steps, profile.limited_envs,
             profile.limited_updates_per_step)):
        learner = QUICK_LEARNER if quick else LIMITED_LEARNER if part == "limited" else {}
        for agent in LEARNED:
            config = hvac_hrl.default_config(agent, num_envs=envs, updates_per_step=updates,
                                             hla_updates_per_step=min(updates, profile.hla_updates_per_step),
                                             learner=learner, hla_learner=learner)
            for seed in range(profile.train_seeds):
                runs.append(Run(agent, part, seed, steps, config))
    return runs


# ---------------------------------------------------------------------------
# Stage 1: training (in parallel processes, resumable)
# ---------------------------------------------------------------------------
_WORKER_QUEUE = None


def _set_worker_queue(queue):
    global _WORKER_QUEUE
    _WORKER_QUEUE = queue


def _train_worker(run: Run, folder: str, progress_queue):
    """Train one run and save it (in a worker process, or inline when --jobs 1)."""
    progress_queue = progress_queue if progress_queue is not None else _WORKER_QUEUE
    agents.use_fast_allocator()
    round_steps = run.config.num_envs * EPISODE_STEPS
    report = (lambda done: progress_queue.put(round_steps)) if progress_queue is not None else None
    controller, log = hvac_hrl.train(run.agent, run.steps, run.seed, run.config, progress=False, on_episode=report)
    stem = os.path.join(folder, run.key)
    write_json(stem + "_log.json", log)
    hvac_hrl.save_controller(controller, stem + ".npz")   # atomic; its presence marks the run done
    return run.key, log["wall_time_s"]


def train_all(runs: list, folder: str, jobs: int) -> dict:
    """Train every run whose checkpoint is missing; returns {key: wall seconds} of those trained."""
    todo = [r for r in runs if not os.path.exists(os.path.join(folder, r.key + ".npz"))]
    print(f"training: {len(runs) - len(todo)} of {len(runs)} agents already in {folder}, {len(todo)} to train")
    if not todo:
        return {}
    round_steps = lambda r: r.config.num_envs * EPISODE_STEPS
    total = sum(math.ceil(r.steps / round_steps(r)) * round_steps(r) for r in todo)
    bar = tqdm(total=total, desc=f"train {len(todo)} agents", unit="step", unit_scale=True, mininterval=1.0)
    times = {}
    if jobs <= 1:
        queue = _InlineQueue(bar)
        for run in todo:
            bar.set_postfix_str(f"{len(times)}/{len(todo)} done, now {run.agent} ({run.part}) seed {run.seed}")
            key, seconds = _train_worker(run, folder, queue)
            times[key] = seconds
    else:
        context = multiprocessing.get_context("spawn")
        queue = context.SimpleQueue()
        pool = context.Pool(jobs, initializer=_set_worker_queue, initargs=(queue,))
        try:
            pending = [pool.apply_async(_train_worker, (run, folder, None)) for run in todo]
            while pending:
                while not queue.empty():
                    bar.update(queue.get())
                for job in [j for j in pending if j.ready()]:
                    key, seconds = job.get()                 # re-raises a worker's error here
                    times[key] = seconds
                    pending.remove(job)
                    bar.set_postfix_str(f"{len(times)}/{len(todo)} done")
                time.sleep(0.2)
            pool.close()
        finally:
            if pending:          # an error: stop the other workers
                pool.terminate()
            pool.join()
        while not queue.empty():
            bar.update(queue.get())
    bar.close()
    return times


class _InlineQueue:
    def __init__(self, bar):
        self.bar = bar

    def put(self, n):
        self.bar.update(n)


# ---------------------------------------------------------------------------
# Stage 2: evaluation
# ---------------------------------------------------------------------------
def evaluate_all(runs: list, checkpoints: str, folder: str, eval_seeds: list, load_only: bool = False) -> dict:
    """Evaluate every trained controller, HBP and the model-based reference; traces saved in ``folder``.

    Evaluations already saved for these seeds are loaded, not rerun; ``load_only`` fails if one is missing.
    """
    items = [(f"{r.key}", r) for r in runs]
    fixed = [("hbp", None), ("reference", None)]
    results = {}
    for name, run in tqdm(items + fixed, desc="evaluate", unit="agent", disable=load_only):
        stem = os.path.join(folder, f"{name}_{_key({'seeds': eval_seeds})}")
        if os.path.exists(stem + ".npz"):
            results[name] = _load_eval(stem + ".npz")
            continue
        if load_only:
            sys.exit(f"--only: the saved evaluation {stem}.npz is missing: run without --only first")
        if run is None:
            controller = baselines.HeuristicPolicy() if name == "hbp" else baselines.ModelPredictiveReference()
        else:
            controller = hvac_hrl.load_controller(os.path.join(checkpoints, run.key + ".npz"))
        result = hvac_hrl.evaluate(controller, eval_seeds)
        arrays = {f"episodes/{k}": v for k, v in result["episodes"].items()}
        arrays.update({f"traces/{k}": v for k, v in result["traces"].items()})
        arrays["seeds"] = np.array(eval_seeds)
        _atomic_write(stem + ".npz", lambda tmp: _savez(tmp, arrays))
        results[name] = _load_eval(stem + ".npz")
    return results


def _savez(path: str, arrays: dict):
    with open(path, "wb") as f:
        np.savez(f, **arrays)


def _load_eval(path: str) -> dict:
    with np.load(path) as data:
        return {"episodes": {k[9:]: data[k] for k in data.files if k.startswith("episodes/")},
                "traces": {k[7:]: data[k] for k in data.files if k.startswith("traces/")},
                "seeds": data["seeds"].tolist()}


SWAP_PERIODS = (1, 2, 3, 6, 12, 24, 48, 72, EPISODE_STEPS)   # steps: 5 min .. 12 h (the last: never swap)


def reward_diagnostic(eval_seeds: list) -> list:
    """What R(t) prefers: a feedback controller with one chiller on, swapping every k steps.

    No learning: the same setpoint controller (baselines.FeedbackPolicy) on every schedule, so the
    returns show how the paper's reward trades balance entropy against start-up energy.
    """
    rows = []
    for period in tqdm(SWAP_PERIODS, desc="reward diagnostic", unit="schedule"):
        m = hvac_hrl.evaluate(baselines.FeedbackPolicy(n_on=1, swap_every=period), eval_seeds)["mean"]
        rows.append({"swap_every_min": period * 5, **{k: m[k] for k in (
            "task_return", "return_balance", "return_power", "return_temperature", "energy_kwh",
            "chiller_starts", "short_cycles", "violation_steps")}})
    return rows


def bootstrap_ci(values: np.ndarray, rng: np.random.Generator, resamples: int = 2000) -> tuple:
    """Mean and 95% percentile bootstrap CI of (training seeds, evaluation episodes) values.

    Two levels: resample the training seeds, then the episodes of each. NaNs
    (an off time where no chiller was ever off) are left out of each mean.
    """
    values = np.atleast_2d(np.asarray(values, dtype=float))
    S, E = values.shape
    if not np.isfinite(values).any():
        return float("nan"), float("nan"), float("nan")
    seeds = rng.integers(0, S, (resamples, S))
    episodes = rng.integers(0, E, (resamples, S, E))
    samples = values[seeds[:, :, None], episodes]
    with np.errstate(all="ignore"):
        means = np.nanmean(samples.reshape(resamples, -1), axis=1)
    low, high = np.nanpercentile(means, [2.5, 97.5])
    return float(np.nanmean(values)), float(low), float(high)


def summarise(evals: dict, runs: list, part: str) -> dict:
    """{agent: {metric: {mean, ci_low, ci_high}}} over evaluation episodes and training seeds."""
    rng = np.random.default_rng(0)
    groups = {"hbp": [evals["hbp"]], "reference": [evals["reference"]]}
    for agent in LEARNED:
        groups[agent] = [evals[r.key] for r in runs if r.agent == agent and r.part == part]
    out = {}
    for agent, members in groups.items():
        metrics = members[0]["episodes"].keys()
        out[agent] = {}
        for metric in metrics:
            values = np.stack([m["episodes"][metric] for m in members])
            mean, low, high = bootstrap_ci(values, rng)
            out[agent][metric] = {"mean": mean, "ci_low": low, "ci_high": high}
    return out


# ---------------------------------------------------------------------------
# Stage 3: figures
# ---------------------------------------------------------------------------
def _save(fig, path: str, layout: bool = True):
    if layout:
        fig.tight_layout()
    _atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=110))
    plt.close(fig)


def _box(ax, xy, text, color, width=0.26, height=0.14):
    x, y = xy
    ax.add_patch(FancyBboxPatch((x - width / 2, y - height / 2), width, height, boxstyle="round,pad=0.02",
                                facecolor=color, edgecolor="black", linewidth=1.2))
    ax.text(x, y, text, ha="center", va="center", fontsize=10, wrap=True)


def _arrow(ax, start, end, text="", offset=(0.0, 0.03), style="-|>", rad=0.0):
    ax.add_patch(FancyArrowPatch(start, end, arrowstyle=style, mutation_scale=14, linewidth=1.4,
                                 connectionstyle=f"arc3,rad={rad}", color="black"))
    if text:
        ax.text((start[0] + end[0]) / 2 + offset[0], (start[1] + end[1]) / 2 + offset[1], text, ha="center",
                va="bottom", fontsize=8.5)


def figure1(path: str):
    """The agent-HVAC loop (paper Fig. 1)."""
    fig, ax = plt.subplots(figsize=(8.5, 5))
    ax.set_axis_off()
    ax.set_xlim(-0.02, 1.02), ax.set_ylim(-0.02, 1.0)
    _box(ax, (0.17, 0.8), "Agent\n(acts every 5 min)", "#d9ead3", width=0.28)
    _box(ax, (0.76, 0.8), "Chillers 1 and 2\n(on/off, setpoint 38-46 °F)", "#cfe2f3", width=0.4)
    _box(ax, (0.76, 0.22), "AHU coil: cold water cools\nthe building air (supply\ntemperature, 50-60 °F)",
         "#fce5cd", width=0.4, height=0.2)
    _box(ax, (0.17, 0.22), "Observation: temperatures,\npower, chiller states,\non-time, time of day",
         "#eeeeee", width=0.32, height=0.2)
    _arrow(ax, (0.32, 0.8), (0.555, 0.8), "action: enable flags\nand setpoints", offset=(0, 0.015))
    _arrow(ax, (0.7, 0.72), (0.7, 0.33), "chilled water", offset=(-0.07, 0.0))
    _arrow(ax, (0.84, 0.33), (0.84, 0.72), "warm water back\n(the building's heat)", offset=(0.085, 0.0))
    _arrow(ax, (0.555, 0.22), (0.34, 0.22), "state", offset=(0, 0.01))
    _arrow(ax, (0.17, 0.33), (0.17, 0.72), "observation,\nreward R(t)", offset=(-0.08, 0.0))
    _arrow(ax, (0.76, -0.01), (0.76, 0.115), "")
    ax.text(0.79, 0.02, "building load: occupants\n(load inlet velocity), weather", fontsize=8.5, va="bottom")
    ax.set_title("Fig. 1: agents set chiller enable states and setpoints; chillers chill the water\n"
                 "that cools the building air", fontsize=11)
    _save(fig, path)


def figure2(path: str):
    """The HRL loop (paper Fig. 2)."""
    fig, ax = plt.subplots(figsize=(8, 4.6))
    ax.set_axis_off()
    ax.set_xlim(0, 1), ax.set_ylim(0, 1)
    _box(ax, (0.2, 0.78), "High-level agent (HLA)\nDMPO, discrete", "#d9ead3", width=0.32, height=0.16)
    _box(ax, (0.2, 0.3), "Low-level agent (LLA)\nDMPO", "#d9ead3", width=0.32, height=0.16)
    _box(ax, (0.78, 0.54), "Chiller plant\n(env, 5-min steps)", "#cfe2f3", width=0.3, height=0.18)
    _arrow(ax, (0.2, 0.69), (0.2, 0.39), "pattern + step goal k\n(k = 5 min .. 4 h)", offset=(0.14, -0.04))
    _arrow(ax, (0.37, 0.8), (0.66, 0.6), "chiller enable pattern", offset=(0.02, 0.02))
    _arrow(ax, (0.37, 0.3), (0.66, 0.48), "setpoints, k steps", offset=(0.04, -0.08))
    _arrow(ax, (0.7, 0.44), (0.36, 0.24), "", rad=-0.2)
    ax.text(0.55, 0.13, "obs + R_LLA = power + temperature terms, every step", fontsize=8.5, ha="center")
    _arrow(ax, (0.7, 0.64), (0.36, 0.86), "", rad=0.2)
    ax.text(0.55, 0.93, "obs + R_HLA = balance + on/off + power terms, summed over the k steps", fontsize=8.5,
            ha="center")
    ax.set_title("Fig. 2: the HLA picks chillers and a step goal, then invokes the LLA for k steps", fontsize=11)
    _save(fig, path)


def figure3(path: str, logs: dict):
    """Episode return against env steps during training, mean and range over training seeds (paper Fig. 3)."""
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    for agent in ("dmpo", "marl", "hrl"):
        curves = logs.get(agent, [])
        if not curves:
            continue
        steps = np.array(curves[0]["env_steps"])
        returns = np.array([c["episode_return"] for c in curves])
        mean = returns.mean(axis=0)
        ax.plot(steps, mean, color=COLORS[agent], label=f"{LABELS[agent]} ({len(curves)} seeds)")
        if len(curves) > 1:
            ax.fill_between(steps, returns.min(axis=0), returns.max(axis=0), color=COLORS[agent], alpha=0.2)
    ax.axvline(100_000, color="grey", linestyle=":", linewidth=1)
    ax.text(100_000, ax.get_ylim()[0], " 100k steps", color="grey", fontsize=8, va="bottom")
    ax.set_xlabel("env steps (5-minute building-steps)")
    ax.set_ylabel("episode return (task reward R, 12 h)")
    ax.set_title("Fig. 3: training episode return (mean; band = range over training seeds)")
    ax.legend()
    ax.grid(alpha=0.3)
    _save(fig, path)


def _episode(evals: dict, agent: str, index: int = 0) -> dict:
    traces = evals[agent]["traces"]
    return {k: v[index] for k, v in traces.items()}


def _hours(T: int) -> np.ndarray:
    return (np.arange(T) + 1) * 5 / 60


def figure4(path: str, evals: dict):
    """Per-step rewards in one evaluation episode (paper Fig. 4)."""
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    panels = (("task reward R(t)", lambda e: e["reward"]),
              ("temperature reward  -alpha_c c^lambda_c", lambda e: e["reward_temperature"]),
              ("power reward  alpha_p p^lambda_p", lambda e: e["reward_power"]),
              ("balance reward  alpha_h h^lambda_h - alpha_o 1(n_e != n_d)",
               lambda e: e["reward_balance"] + e["reward_onoff"]))
    for ax, (title, value) in zip(axes.ravel(), panels):
        for agent in ORDER:
            e = _episode(evals, agent)
            ax.plot(_hours(len(e["reward"])), value(e), color=COLORS[agent], label=LABELS[agent], linewidth=1.1)
        ax.set_title(title, fontsize=10)
        ax.set_ylabel("reward per 5-min step")
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("time in episode (h)")
    axes[0, 1].set_yscale("symlog", linthresh=1.0)
    axes[0, 0].set_yscale("symlog", linthresh=10.0)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(ORDER), fontsize=8.5, frameon=False)
    fig.suptitle(f"Fig. 4: rewards in one evaluation episode (scenario seed {evals['hbp']['seeds'][0]}; "
                 "symlog scales on top)")
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    _save(fig, path, layout=False)


def figure_chiller(path: str, evals: dict, chiller: int):
    """Chiller on/off states over one episode, a panel per agent (paper Figs. 5 and 6)."""
    shown = ("hbp", "d4pg", "ddpg", "dmpo", "marl", "hrl")
    fig, axes = plt.subplots(3, 2, figsize=(11, 7.5), sharex=True, sharey=True)
    for ax, agent in zip(axes.ravel(), shown):
        e = _episode(evals, agent)
        on = e["enabled"][:, chiller].astype(float)
        ax.step(_hours(len(on)), on, where="post", color=COLORS[agent], linewidth=1.3)
        ax.fill_between(_hours(len(on)), on, step="post", color=COLORS[agent], alpha=0.25)
        starts = int(np.sum(np.diff(np.r_[float(e["initial_enabled"][chiller]), on]) > 0))
        ax.set_title(f"{LABELS[agent]}: {starts} start{'s' * (starts != 1)}", fontsize=10)
        ax.set_yticks([0, 1], ["off", "on"])
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("time in episode (h)")
    number = 5 + chiller
    fig.suptitle(f"Fig. {number}: chiller {chiller + 1} on/off states in one evaluation episode")
    _save(fig, path)


def figure7(path: str, evals: dict, reward: sim.RewardConfig):
    fig, ax = plt.subplots(figsize=(10, 4.8))
    for agent in ORDER:
        e = _episode(evals, agent)
        ax.plot(_hours(len(e["temperature_f"])), e["temperature_f"], color=COLORS[agent], label=LABELS[agent],
                linewidth=1.2)
    for bound in (reward.constraint_low_f, reward.constraint_high_f):
        ax.axhline(bound, color="red", linestyle="--", linewidth=1.2)
    ax.axhspan(reward.band_low_f, reward.band_high_f, color="green", alpha=0.08, label="reward band 53-57 °F")
    ax.text(0.1, reward.constraint_high_f + 0.2, "constraint 60 °F", color="red", fontsize=8)
    ax.text(0.1, reward.constraint_low_f - 0.8, "constraint 50 °F", color="red", fontsize=8)
    ax.set_xlabel("time in episode (h)")
    ax.set_ylabel("AHU supply temperature (°F)")
    ax.set_title("Fig. 7: the constrained (AHU supply) temperature in one evaluation episode")
    ax.legend(fontsize=8, ncol=4, loc="upper right")
    ax.grid(alpha=0.3)
    _save(fig, path)


def figure8(path: str, evals: dict):
    fig, ax = plt.subplots(figsize=(10, 4.8))
    for agent in ORDER:
        e = _episode(evals, agent)
        ax.plot(_hours(len(e["power_kw"])), e["power_kw"], color=COLORS[agent], label=LABELS[agent], linewidth=1.1)
    ax.set_xlabel("time in episode (h)")
    ax.set_ylabel("plant electric power (kW, start-ups included)")
    ax.set_title("Fig. 8: plant power in one evaluation episode (spikes are chiller start-ups)")
    ax.legend(fontsize=8, ncol=4)
    ax.grid(alpha=0.3)
    _save(fig, path)


PREFERENCE = {"violations_max": 1.0, "off_time_min_h": 2.0}   # the gold box of Fig. 9 (ours; the paper gives none)


def figure9(path: str, limited: dict):
    """The limited-data trade-off in 3-D (paper Fig. 9): violations, off time, power; the gold box."""
    fig = plt.figure(figsize=(8, 6.5))
    ax = fig.add_subplot(projection="3d")
    hbp_power = limited["hbp"]["mean_power_kw"]["mean"]
    points = {}
    for agent in ORDER:
        m = limited[agent]
        points[agent] = (m["violation_steps"]["mean"], m["avg_chiller_off_time_h"]["mean"], m["mean_power_kw"]["mean"])
    finite = np.array([p for p in points.values() if np.isfinite(p).all()])
    off_max = max(13.0, float(finite[:, 1].max()) * 1.05)
    v_max = max(5.0, float(finite[:, 0].max()) * 1.05)
    p_low, p_high = float(finite[:, 2].min()) * 0.95, float(finite[:, 2].max()) * 1.05
    for agent, (v, off, p) in points.items():
        if not np.isfinite(off):
            off = off_max          # never off: drawn at the axis end
        ax.scatter(v, off, p, color=COLORS[agent], s=60, depthshade=False)
        ax.text(v, off, p, f"  {LABELS[agent]}", fontsize=8)
    box_v, box_off, box_p = (0.0, PREFERENCE["violations_max"]), (PREFERENCE["off_time_min_h"], off_max), \
        (p_low, hbp_power)
    for x in box_v:
        for y in box_off:
            ax.plot([x, x], [y, y], box_p, color="goldenrod", linewidth=1.5)
    for x in box_v:
        for z in box_p:
            ax.plot([x, x], box_off, [z, z], color="goldenrod", linewidth=1.5)
    for y in box_off:
        for z in box_p:
            ax.plot(box_v, [y, y], [z, z], color="goldenrod", linewidth=1.5)
    ax.set_xlim(0, v_max), ax.set_ylim(0, off_max), ax.set_zlim(p_low, p_high)
    ax.set_xlabel("avg temperature violations\n(steps per episode)")
    ax.set_ylabel("avg chiller off time (h)")
    ax.set_zlabel("avg power per 5 min (kW)")
    ax.set_title(f"Fig. 9: agents trained on 28 days ({LIMITED_STEPS:,} steps); gold box: <= "
                 f"{PREFERENCE['violations_max']:g} violations,\n>= {PREFERENCE['off_time_min_h']:g} h off time, "
                 f"power below HBP's ({hbp_power:.0f} kW)", fontsize=10)
    _save(fig, path)


def draw_figures(which: list, folder: str, evals: dict, logs: dict, summary: dict):
    reward = sim.RewardConfig()
    main = {a: evals[a] for a in ORDER}
    draw = {"fig1": lambda p: figure1(p), "fig2": lambda p: figure2(p), "fig3": lambda p: figure3(p, logs),
            "fig4": lambda p: figure4(p, main), "fig5": lambda p: figure_chiller(p, main, 0),
            "fig6": lambda p: figure_chiller(p, main, 1), "fig7": lambda p: figure7(p, main, reward),
            "fig8": lambda p: figure8(p, main), "fig9": lambda p: figure9(p, summary["limited"])}
    names = {"fig1": "agent_hvac_loop", "fig2": "hrl_loop", "fig3": "episode_return", "fig4": "rewards",
             "fig5": "chiller1", "fig6": "chiller2", "fig7": "temperature", "fig8": "power", "fig9": "tradeoff"}
    paths = []
    for fig in tqdm(which, desc="figures", unit="fig"):
        path = os.path.join(folder, f"{fig}_{names[fig]}.png")
        draw[fig](path)
        paths.append(path)
    return paths


# ---------------------------------------------------------------------------
# Stage 4: the paper's claims, each judged by a rule
# ---------------------------------------------------------------------------
def _m(summary, agent, metric):
    return summary[agent][metric]["mean"]


def _return_at(logs: dict, agent: str, steps: int) -> float:
    """Mean over training seeds of the episode return logged last at or before ``steps`` env steps."""
    values = []
    for log in logs.get(agent, []):
        at = [r for s, r in zip(log["env_steps"], log["episode_return"]) if s <= steps]
        if at:
            values.append(at[-1])
    return float(np.mean(values)) if values else float("nan")


def judge_claims(summary: dict, logs: dict) -> list:
    """Each claim: (id, claim, rule, verdict True/False/None, the numbers)."""
    main, limited = summary["main"], summary["limited"]
    m = lambda agent, metric: _m(main, agent, metric)
    claims = []

    early = min(100_000, max(max(log["env_steps"]) for log in logs["hrl"]))
    hrl_r, dmpo_r = _return_at(logs, "hrl", early), _return_at(logs, "dmpo", early)
    claims.append(("C1", "HRL reaches a higher return than DMPO within the first 100k steps (Fig. 3)",
                   f"mean training return at {early:,} steps: HRL > DMPO", hrl_r > dmpo_r,
                   f"HRL {hrl_r:.0f}, DMPO {dmpo_r:.0f}"))

    claims.append(("C2", "DMPO cycles chillers far more often than HRL",
                   "DMPO's chiller starts per episode >= 2x HRL's and DMPO has more short cycles",
                   m("dmpo", "chiller_starts") >= 2 * m("hrl", "chiller_starts")
                   and m("dmpo", "short_cycles") > m("hrl", "short_cycles"),
                   f"starts DMPO {m('dmpo', 'chiller_starts'):.1f}, HRL {m('hrl', 'chiller_starts'):.1f}; "
                   f"short cycles DMPO {m('dmpo', 'short_cycles'):.1f}, HRL {m('hrl', 'short_cycles'):.1f}"))

    claims.append(("C3", "HRL alternates its chillers every few hours with one chiller on and keeps the "
                         "temperature inside the constraints",
                   ">= 1 hand-over and < 0.5 short cycles per episode, n_e != n_d on <= 2% of steps, 0 violations",
                   m("hrl", "handovers") >= 1 and m("hrl", "short_cycles") < 0.5
                   and m("hrl", "wrong_count_steps") <= 0.02 * EPISODE_STEPS and m("hrl", "violation_steps") == 0,
                   f"hand-overs {m('hrl', 'handovers'):.1f}, short cycles {m('hrl', 'short_cycles'):.1f}, "
                   f"wrong-count steps {m('hrl', 'wrong_count_steps'):.1f}, violations {m('hrl', 'violation_steps'):.1f}"))

    vs_dmpo = 1 - m("hrl", "energy_kwh") / m("dmpo", "energy_kwh")
    vs_hbp = 1 - m("hrl", "energy_kwh") / m("hbp", "energy_kwh")
    claims.append(("C4", "HRL uses about 10% less energy than DMPO and 17% less than HBP (§5.5)",
                   "HRL's energy >= 5% below DMPO's and >= 8.5% below HBP's (half the paper's savings)",
                   vs_dmpo >= 0.05 and vs_hbp >= 0.085,
                   f"HRL saves {100 * vs_dmpo:.1f}% vs DMPO, {100 * vs_hbp:.1f}% vs HBP"))

    c5 = all(m(a, "handovers") < 0.5 for a in ("ddpg", "d4pg"))
    claims.append(("C5", "DDPG and D4PG do not alternate: one chiller, or both, all episode",
                   "fewer than 0.5 hand-overs per episode for both", c5,
                   f"hand-overs DDPG {m('ddpg', 'handovers'):.1f}, D4PG {m('d4pg', 'handovers'):.1f}; "
                   f"starts DDPG {m('ddpg', 'chiller_starts'):.1f}, D4PG {m('d4pg', 'chiller_starts'):.1f}"))

    claims.append(("C6", "MARL at times runs zero chillers and violates the constraints",
                   "MARL has zero-chiller steps and violations (episode means > 0)",
                   m("marl", "zero_chiller_steps") > 0 and m("marl", "violation_steps") > 0,
                   f"zero-chiller steps {m('marl', 'zero_chiller_steps'):.1f}, "
                   f"violations {m('marl', 'violation_steps'):.1f}"))

    claims.append(("C7", "HBP violates the constraints and cycles chillers when the temperature drops",
                   "HBP has violations and chiller starts (episode means > 0)",
                   m("hbp", "violation_steps") > 0 and m("hbp", "chiller_starts") > 0,
                   f"violations {m('hbp', 'violation_steps'):.1f}, starts {m('hbp', 'chiller_starts'):.1f}"))

    hbp_power = _m(limited, "hbp", "mean_power_kw")
    inside = [a for a in LEARNED if _m(limited, a, "violation_steps") <= PREFERENCE["violations_max"]
              and _m(limited, a, "avg_chiller_off_time_h") >= PREFERENCE["off_time_min_h"]
              and _m(limited, a, "mean_power_kw") < hbp_power]
    claims.append(("C8", "In Fig. 9 (28 days of training), HRL alone lies in the preference box",
                   f"of the learned agents only HRL has <= {PREFERENCE['violations_max']:g} violations, >= "
                   f"{PREFERENCE['off_time_min_h']:g} h average off time and less power than HBP",
                   inside == ["hrl"], "inside the box: " + (", ".join(LABELS[a] for a in inside) or "none")))
    return claims


# ---------------------------------------------------------------------------
# Stage 5: results.json and RESULTS.md
# ---------------------------------------------------------------------------
TABLE = (("energy_kwh", "energy kWh", "{:.0f}"), ("mean_power_kw", "mean power kW", "{:.0f}"),
         ("violation_steps", "violations", "{:.1f}"), ("violation_degree_hours", "viol. °F·h", "{:.2f}"),
         ("chiller_starts", "starts", "{:.1f}"), ("handovers", "hand-overs", "{:.1f}"),
         ("short_cycles", "short cycles", "{:.1f}"), ("avg_chiller_off_time_h", "off time h", "{:.2f}"),
         ("zero_chiller_steps", "0-chiller steps", "{:.1f}"), ("wrong_count_steps", "n_e≠n_d steps", "{:.1f}"),
         ("task_return", "task return", "{:.0f}"))


def results_markdown(summary: dict, claims: list, meta: dict, diagnostic: list) -> str:
    main = summary["main"]
    reference = main["reference"]["energy_kwh"]["mean"]
    lines = ["# Results", "",
             f"Made by `{meta['command']}` on {meta['machine']}, {meta['date']}; wall time "
             f"{meta['wall_time_s']['total']:.0f} s. Each agent trained on {meta['profile']['steps']:,} env steps "
             f"with {meta['profile']['train_seeds']} training seed(s); evaluated on {meta['profile']['eval_seeds']} "
             f"held-out scenario seeds ({EVAL_SEED_BASE}..). Means over episodes (and training seeds); "
             "95% bootstrap intervals are in results.json.", "",
             "| agent | " + " | ".join(t[1] for t in TABLE) + " | energy / reference |",
             "|---" * (len(TABLE) + 2) + "|"]
    for agent in ORDER:
        cells = [fmt.format(main[agent][k]["mean"]) for k, _, fmt in TABLE]
        lines.append(f"| {LABELS[agent]} | " + " | ".join(cells) + f" | {main[agent]['energy_kwh']['mean'] / reference:.3f} |")
    lines += ["", "## Limited data (28 days of training, paper §5.6, Fig. 9)", "",
              "| agent | violations | off time h | mean power kW | energy / reference |", "|---|---|---|---|---|"]
    limited = summary["limited"]
    for agent in ORDER:
        m = limited[agent]
        lines.append(f"| {LABELS[agent]} | {m['violation_steps']['mean']:.1f} | {m['avg_chiller_off_time_h']['mean']:.2f} "
                     f"| {m['mean_power_kw']['mean']:.0f} | {m['energy_kwh']['mean'] / reference:.3f} |")
    lines += ["", "## The paper's claims", "", "| claim | verdict | rule | measured |", "|---|---|---|---|"]
    for cid, text, rule, verdict, numbers in claims:
        word = "holds" if verdict else "does not hold"
        lines.append(f"| {cid}: {text} | **{word}** | {rule} | {numbers} |")
    lines += ["", "Rules are in `reproduce.py` (`judge_claims`); a claim is judged on this run's numbers only.", "",
              "## What the task reward prefers", "",
              "One chiller on, the same feedback setpoint controller, the running chiller swapped every k "
              "minutes (no learning; `reward_diagnostic`):", "",
              "| swap every | task return | balance | power | temperature | energy kWh | starts | short cycles |",
              "|---|---|---|---|---|---|---|---|"]
    for row in diagnostic:
        period = "never" if row["swap_every_min"] >= 720 else f"{row['swap_every_min']} min"
        lines.append(f"| {period} | {row['task_return']:.0f} | {row['return_balance']:.0f} | {row['return_power']:.0f} "
                     f"| {row['return_temperature']:.0f} | {row['energy_kwh']:.0f} | {row['chiller_starts']:.1f} "
                     f"| {row['short_cycles']:.1f} |")
    best = max(diagnostic, key=lambda row: row["task_return"])
    fast, never = diagnostic[0], diagnostic[-1]
    per_start = (never["return_power"] - fast["return_power"]) / max(fast["chiller_starts"] - never["chiller_starts"], 1)
    lines += ["", f"R(t) is highest when the chillers swap every {best['swap_every_min']} minutes: its balance "
              f"term (up to 30 a step) outweighs the power term lost to start-ups ({per_start:.2f} a start here).", ""]
    return "\n".join(lines)


def _write_text(path: str, text: str):
    with open(path, "w") as f:
        f.write(text)


def _versions() -> dict:
    return {"python": platform.python_version(), "numpy": np.__version__, "matplotlib": matplotlib.__version__,
            "tqdm": tqdm_module.__version__}


def _logs_by_agent(runs: list, checkpoints: str, part: str) -> dict:
    logs = {}
    for run in runs:
        if run.part == part:
            with open(os.path.join(checkpoints, run.key + "_log.json")) as f:
                logs.setdefault(run.agent, []).append(json.load(f))
    return logs


def parse_args(argv=None):
    parser = argparse.ArgumentParser(
        description="Reproduce every figure of Wong et al. (2022), 'Optimizing Industrial HVAC Systems with "
                    "Hierarchical Reinforcement Learning', and a table of its claims, on our simulator.",
        epilog="Default profile: about 20 minutes on 2 cores with --jobs 2. Rerunning with the same --out "
               "retrains nothing already trained.")
    parser.add_argument("--quick", action="store_true",
                        help="the same pipeline on a tiny budget (about a minute): checks that everything runs; "
                             "its numbers mean nothing")
    parser.add_argument("--out", default="results", help="output folder for figures, results.json, RESULTS.md, "
                                                         "checkpoints/ and eval/ (default: results/)")
    parser.add_argument("--eval-seeds", type=int, default=None,
                        help="evaluation episodes per agent, scenario seeds 10,000.. (default 20; --quick 3)")
    parser.add_argument("--steps", type=int, default=None,
                        help="env steps (5-minute building-steps) per main training, the same for every agent "
                             "(default 200,000; --quick 2,304)")
    parser.add_argument("--train-seeds", type=int, default=None,
                        help="training seeds per learned agent, for the bands of Fig. 3 and the spread in the "
                             "table (default 2; --quick 1)")
    parser.add_argument("--jobs", type=int, default=2, help="trainings run in parallel processes (default 2, one "
                                                            "per core)")
    parser.add_argument("--only", default=None,
                        help="comma-separated figures to redraw (fig1..fig9) from the saved results and "
                             "checkpoints in --out, without training or evaluating")
    args = parser.parse_args(argv)
    for name in ("eval_seeds", "steps", "train_seeds"):
        value = getattr(args, name)
        if value is not None and value < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1, got {value}")
    if args.jobs < 1:
        parser.error(f"--jobs must be >= 1, got {args.jobs}")
    if args.only is not None:
        wanted = [f.strip() for f in args.only.split(",") if f.strip()]
        unknown = sorted(set(wanted) - set(FIGURES))
        if unknown or not wanted:
            parser.error(f"--only takes figure names from {', '.join(FIGURES)}, got {args.only!r}")
        args.only = wanted
    return args


def main(argv=None):
    args = parse_args(argv)
    start = time.perf_counter()
    agents.use_fast_allocator()
    base = PROFILES["quick" if args.quick else "default"]
    profile = dataclasses.replace(base, **{k: v for k, v in (("steps", args.steps), ("eval_seeds", args.eval_seeds),
                                                             ("train_seeds", args.train_seeds)) if v is not None})
    out = args.out
    checkpoints, eval_folder = os.path.join(out, "checkpoints"), os.path.join(out, "eval")
    runs = plan_runs(profile, args.quick)
    eval_seeds = list(range(EVAL_SEED_BASE, EVAL_SEED_BASE + profile.eval_seeds))
    results_path = os.path.join(out, "results.json")
    if args.only:
        if not os.path.exists(results_path):
            sys.exit(f"--only redraws from {results_path}, which does not exist yet: run without --only first")
        with open(results_path) as f:
            saved = json.load(f)
        profile = Profile(**saved["profile"])
        runs = plan_runs(profile, saved["quick"])
        eval_seeds = saved["eval_seeds"]
        missing = [r.key for r in runs if not os.path.exists(os.path.join(checkpoints, r.key + "_log.json"))]
        if missing:
            sys.exit(f"--only: saved training logs are missing ({missing[0]}, ...): run without --only first")
        evals = evaluate_all(runs, checkpoints, eval_folder, eval_seeds, load_only=True)
        named = _name_evals(evals, runs)
        paths = draw_figures(args.only, out, named, _logs_by_agent(runs, checkpoints, "main"), saved["summary"])
        print("redrew " + ", ".join(paths))
        return
    wall = {}
    stage = time.perf_counter()
    trained = train_all(runs, checkpoints, args.jobs)
    wall["train"] = time.perf_counter() - stage
    stage = time.perf_counter()
    evals = evaluate_all(runs, checkpoints, eval_folder, eval_seeds)
    diagnostic = reward_diagnostic(eval_seeds)
    wall["evaluate"] = time.perf_counter() - stage
    summary = {"main": summarise(evals, runs, "main"), "limited": summarise(evals, runs, "limited")}
    logs = _logs_by_agent(runs, checkpoints, "main")
    stage = time.perf_counter()
    paths = draw_figures(list(FIGURES), out, _name_evals(evals, runs), logs, summary)
    wall["figures"] = time.perf_counter() - stage
    claims = judge_claims(summary, logs)
    wall["total"] = time.perf_counter() - start
    train_times = {}
    for run in runs:
        with open(os.path.join(checkpoints, run.key + "_log.json")) as f:
            train_times[run.key] = json.load(f)["wall_time_s"]
    meta = {"command": " ".join(["python reproduce.py"] + list(sys.argv[1:] if argv is None else argv)),
            "machine": f"{platform.machine()}, {os.cpu_count()} cores, {platform.system()}",
            "date": time.strftime("%Y-%m-%d"), "wall_time_s": wall, "profile": dataclasses.asdict(profile),
            "quick": args.quick, "eval_seeds": eval_seeds, "versions": _versions(),
            "trained_this_run": trained, "training_wall_time_s": train_times,
            "configs": {r.key: dataclasses.asdict(r.config) for r in runs},
            "sim": {c.__name__: dataclasses.asdict(c()) for c in (sim.PlantConfig, sim.ScenarioConfig, sim.RewardConfig)}}
    write_json(results_path, dict(meta, summary=summary, reward_diagnostic=diagnostic, claims=[
        {"id": c[0], "claim": c[1], "rule": c[2], "holds": bool(c[3]), "measured": c[4]} for c in claims]))
    markdown = results_markdown(summary, claims, meta, diagnostic)
    _atomic_write(os.path.join(out, "RESULTS.md"), lambda tmp: _write_text(tmp, markdown))
    print(f"\ndone in {wall['total']:.0f} s (train {wall['train']:.0f} s, evaluate {wall['evaluate']:.0f} s, "
          f"figures {wall['figures']:.0f} s)")
    print(f"figures: {os.path.dirname(paths[0])}/fig1..fig9_*.png; table and claims: {out}/RESULTS.md; "
          f"numbers: {results_path}")
    for cid, text, rule, verdict, numbers in claims:
        print(f"  {cid} {'holds' if verdict else 'does not hold':<14} {numbers}")


def _name_evals(evals: dict, runs: list) -> dict:
    """Per-agent evaluation of the first training seed's main run (for the per-episode figures)."""
    named = {"hbp": evals["hbp"], "reference": evals["reference"]}
    for agent in LEARNED:
        first = min((r for r in runs if r.agent == agent and r.part == "main"), key=lambda r: r.seed)
        named[agent] = evals[first.key]
    return named


if __name__ == "__main__":
    main()
