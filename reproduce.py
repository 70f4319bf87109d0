"""Regenerate every figure of Wong et al. (2022) and a results table whose verdicts survive noise.

    python reproduce.py                           # the default profile: 19-26 minutes on 2 cores (measured)
    python reproduce.py --quick                   # = --profile quick: the same pipeline in about a minute
    python reproduce.py --plant realistic         # the whole reproduction on the realistic start-up plant
    python reproduce.py --plant realistic --reward alpha_h=0.5  # ... the task closest to a 2 h swap optimum (baselines.LONG_SWAP_ALPHA_H)
    python reproduce.py --profile paper --agents hrl,dmpo   # the paper's 1M-step budget, two agents
    python reproduce.py --print-jobs              # one shell line per training, for a cluster scheduler
    python reproduce.py --only fig5,fig9          # redraw from saved results, no training

What main() does, in the order this file defines it:
    (1) plan and train: every learned agent (DMPO, DDPG, D4PG, MARL, HRL) on the same env-step budget, and
        the limited-data agents of §5.5 (28 simulated days), each for several training seeds; in parallel
        processes, resumable;
    (2) evaluate each, the heuristic policy (HBP) and the energy-optimal controller on held-out scenario
        seeds; the energy lower bound of each seed;
    (3) reward studies, no learning: scripted swap schedules, the best chiller schedule (a dynamic
        programme; the return reference) and the sensitivity of the scripted optimum to start-up physics
        and to the balance weight (Fig. 10);
    (4) statistics: means, interquartile means and stratified bootstrap intervals over training seeds and
        evaluation episodes; probabilities of improvement;
    (5) figures 1-10, and Fig. 11 (ours) across the tasks run in sibling folders (results*/);
    (6) the paper's claims, each judged by a rule on an interval ("holds", "does not hold", "inconclusive"),
        results.json (results only: the same command gives the same bytes; strict JSON, an undefined number
        is null, read back as NaN by read_json), timings.json, RESULTS.md and TASKS.md (the cross-task table
        of Fig. 11).

Which agents there are, their labels, colours and display order: ``hvac_hrl.REGISTRY`` (a new agent is one
``hvac_hrl.register`` call); the claims: ``CLAIMS`` (one table, thresholds written once); the figures: ``FIGURES``.

Trained agents are saved in OUT/checkpoints/ under a name keyed by their config, seed, task and the code of
sim.py, agents.py and hvac_hrl.py, so a rerun retrains nothing already done and a code change retrains;
evaluations, the energy bounds and the reward studies are saved in OUT/eval/ (keyed by the task, the
evaluation seeds and the code: baselines.py too, and this file for the last two), so that a rerun that adds
an agent computes only what is new. Every file is written to a temporary name and renamed.
"""
from __future__ import annotations

import argparse
import dataclasses
import gc
import glob
import hashlib
import json
import math
import multiprocessing
import multiprocessing.managers
import multiprocessing.resource_tracker
import os
import platform
import shlex
import signal
import sys
import threading
import time
import warnings
import zipfile
from dataclasses import dataclass

import matplotlib
import numpy as np
import tqdm as tqdm_module
from matplotlib.figure import Figure
from matplotlib.patches import FancyArrowPatch, FancyBboxPatch, Rectangle
from tqdm import tqdm

import agents
import baselines
import hvac_hrl
import sim

PARTS = ("main", "limited")                  # limited: the 28-day agents of paper §5.5
EVAL_SEED_BASE = hvac_hrl.EVAL_SEED_BASE     # evaluation scenarios are seeds 10,000.. ; training draws its own
EPISODE_STEPS = sim.ScenarioConfig().episode_steps           # 144 five-minute steps (paper §5.2: 12 hours)
STEP_MIN = sim.PlantConfig().step_s / 60.0                   # 5 minutes a step (paper §3.2)
LIMITED_STEPS = hvac_hrl.LIMITED_STEPS                       # paper §5.5: 28 simulated days = 8,064 steps
SENSITIVITY_SEEDS = 5        # scenario seeds per cell of the start-up sensitivity study (Fig. 10)
BOOTSTRAP_RESAMPLES = 2000
TRAINING_CODE = ("sim.py", "agents.py", "hvac_hrl.py")       # what determines a training
EVALUATION_CODE = TRAINING_CODE + ("baselines.py",)          # ... and an evaluation
STUDIES_CODE = EVALUATION_CODE + ("reproduce.py",)            # ... and the bounds and reward studies (stage 3)
STALE_TMP_S = 60.0           # a *.tmp file older than this is debris of an interrupted run
MAX_STEPS = hvac_hrl.MAX_STEPS                               # --steps: at most 100 x the paper's 1M steps


def _label(agent: str) -> str:
    """How tables and figures name an agent (hvac_hrl.REGISTRY)."""
    return hvac_hrl.spec(agent).label


def _color(agent: str) -> str:
    """The colour figures draw an agent in (hvac_hrl.REGISTRY)."""
    return hvac_hrl.spec(agent).color


# ---------------------------------------------------------------------------
# The task, the trainings, and the names they are saved under
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Task:
    """The plant and task every agent trains and is evaluated on (--plant, --chillers, --n-desired, --reward)."""

    plant_name: str = "paper"    # a sim.plant_preset name
    chillers: int = 2            # paper §5.2: two chillers
    n_desired: int = 1           # paper §5.2: n_d = 1
    reward_changes: tuple = ()   # ((RewardConfig field, value), ...) from --reward; () is the paper's reward (§5.3)

    def __post_init__(self):     # canonical order and floats, so that equal rewards give equal tasks and names
        changes = dict(tuple(pair) for pair in self.reward_changes)
        text = lambda v: repr(float(v)) if isinstance(v, (int, float, np.number)) else repr(v)   # NumPy 2 reprs
        hvac_hrl.reward_overrides([f"{k}={text(v)}" for k, v in changes.items()], self.n_desired)  # ValueError if bad
        ordered = tuple((k, float(changes[k])) for k in hvac_hrl.REWARD_FIELDS if k in changes
                        and float(changes[k]) != getattr(sim.RewardConfig, k))
        object.__setattr__(self, "reward_changes", ordered)

    @property
    def plant(self) -> sim.PlantConfig:
        return dataclasses.replace(sim.plant_preset(self.plant_name), n_chillers=self.chillers)

    @property
    def scenario(self) -> sim.ScenarioConfig:
        return sim.ScenarioConfig()

    @property
    def reward(self) -> sim.RewardConfig:
        return sim.RewardConfig(n_desired=self.n_desired, **dict(self.reward_changes))

    def configs(self) -> dict:
        return {"plant": self.plant, "scenario": self.scenario, "reward": self.reward}

    def flags(self) -> list:
        """The command-line flags that select this task (none for the paper's)."""
        out = [] if self.plant_name == "paper" else ["--plant", self.plant_name]
        out += [] if self.chillers == Task.chillers else ["--chillers", str(self.chillers)]
        out += [] if self.n_desired == Task.n_desired else ["--n-desired", str(self.n_desired)]
        return out + [x for k, v in self.reward_changes for x in ("--reward", f"{k}={float(v)!r}")]

    def reward_label(self) -> str:
        """The reward's changed fields, compactly (``alpha_h10``, ``alpha_h10_lambda_h3``; "" for the paper's)."""
        return "_".join(f"{k}{hvac_hrl.number_label(v)}" for k, v in self.reward_changes)

    def default_out(self) -> str:
        """results/ for the paper's task, results_<plant>[_<n>ch_nd<k>][_<reward changes>]/ for the others
        (e.g. results_realistic_alpha_h10/), so they never mix."""
        suffix = [] if self.plant_name == "paper" else [self.plant_name]
        if (self.chillers, self.n_desired) != (Task.chillers, Task.n_desired):
            suffix.append(f"{self.chillers}ch_nd{self.n_desired}")
        suffix += [self.reward_label()] if self.reward_changes else []
        return "_".join(["results"] + suffix)


def _jsonable(value):
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.floating):
        return float(value)
    if isinstance(value, np.ndarray):
        return value.tolist()
    if dataclasses.is_dataclass(value):
        return dataclasses.asdict(value)
    return str(value)


def _key(payload) -> str:
    return hashlib.sha1(json.dumps(payload, sort_keys=True, default=_jsonable).encode()).hexdigest()[:10]


def code_hash(files=TRAINING_CODE, folder: str | None = None) -> str:
    """A hash of source files (by default the ones next to this file): changing any of them changes the
    names keyed by it, so a code change retrains (and re-evaluates) rather than reusing stale results."""
    folder = folder or os.path.dirname(os.path.abspath(__file__))
    digest = hashlib.sha1()
    for name in files:
        with open(os.path.join(folder, name), "rb") as f:
            digest.update(name.encode() + b"\0" + f.read())
    return digest.hexdigest()[:10]


# The code this process runs, hashed once when it is imported (with the project modules it imports): a file
# edited while a run goes on must not lend its hash to results the old code computed.
LOADED_CODE = {"training": code_hash(TRAINING_CODE), "evaluation": code_hash(EVALUATION_CODE),
               "studies": code_hash(STUDIES_CODE)}


@dataclass(frozen=True)
class Run:
    """One training: an agent, a part ("main" or "limited"), a seed, its budget, config and task, and the
    hash of the training code it was planned with (carried along, so every process names it alike)."""

    agent: str
    part: str
    seed: int
    steps: int
    config: hvac_hrl.AgentConfig
    task: Task
    code: str
    spec: hvac_hrl.AgentSpec | None = None   # the agent's registry entry, for a worker process that lacks it

    @property
    def key(self) -> str:
        payload = {"agent": self.agent, "steps": self.steps, "seed": self.seed, "config": self.config,
                   "sim": self.task.configs(), "code": self.code}
        return f"{self.agent}_{self.part}_seed{self.seed}_{_key(payload)}"


def plan_runs(profile: hvac_hrl.Profile, task: Task = Task(), learned=None) -> list:
    """Every training of a profile: each learned agent (default: every one registered), part and training seed."""
    runs, code = [], LOADED_CODE["training"]
    learned = hvac_hrl.learned_agents() if learned is None else learned
    for part in PARTS:
        for agent in learned:
            config, steps = hvac_hrl.training_config(agent, profile, part)
            runs += [Run(agent, part, seed, steps, config, task, code, hvac_hrl.spec(agent))
                     for seed in range(profile.train_seeds)]
    return runs


# ---------------------------------------------------------------------------
# Files: atomic writes, temp debris, corrupt caches
# ---------------------------------------------------------------------------
def write_json(path: str, data):
    """Strict JSON, written atomically: a NaN or infinite number is written as null (hvac_hrl.strict_json)."""
    def write(tmp):
        with open(tmp, "w") as f:
            json.dump(hvac_hrl.strict_json(data), f, indent=1, default=_jsonable, allow_nan=False)
            f.write("\n")
    agents.atomic_write(path, write)


# Fields whose null means "none", not a number that is undefined: a profile's limited_steps (None: the main
# part's steps), the interval of a claim that was not judged and the reward studies' best_schedule (None: the
# DP does not apply to the task). Every other null is read back as NaN.
NULL_MEANS_NONE = ("limited_steps", "interval", "best_schedule")


def nan_for_null(value, key=None):
    """What ``write_json`` wrote, with NaN back where it wrote null for a number (see NULL_MEANS_NONE)."""
    if isinstance(value, dict):
        return {k: nan_for_null(v, k) for k, v in value.items()}
    if isinstance(value, list):
        return [float("nan") if v is None else nan_for_null(v) for v in value]
    return float("nan") if value is None and key not in NULL_MEANS_NONE else value


def read_json(path: str):
    """A file ``write_json`` (or hvac_hrl's command line) wrote: results, timings or a training log."""
    with open(path) as f:
        return nan_for_null(json.load(f))


def write_text(path: str, text: str):
    def write(tmp):
        with open(tmp, "w") as f:
            f.write(text)
    agents.atomic_write(path, write)


UNREADABLE = (OSError, EOFError, KeyError, ValueError, zipfile.BadZipFile, json.JSONDecodeError)


def _discard(path: str, error: Exception, what: str):
    """Report an unreadable cached file and remove it, so that it is recomputed."""
    print(f"warning: {what} {path} is unreadable ({type(error).__name__}: {error}); recomputing it")
    for stale in (path, path.replace(".npz", "_log.json")):
        if os.path.exists(stale):
            os.remove(stale)


def cached_json(folder: str, name: str, payload: dict, compute):
    """``compute()``, saved in ``folder`` as strict JSON under a name keyed by ``payload`` and read back, so
    that a rerun reads the saved value (an unreadable one is reported and recomputed) and gets the same
    value, in the same form, as the run that computed it."""
    path = os.path.join(folder, f"{name}_{_key(payload)}.json")
    if os.path.exists(path):
        try:
            return read_json(path)
        except UNREADABLE as error:
            _discard(path, error, "saved study")
    write_json(path, compute())
    return read_json(path)


def remove_stale_tmp(*folders) -> int:
    """Delete the *.tmp files an interrupted run left (older than STALE_TMP_S, so live writes are spared)."""
    removed = 0
    for folder in folders:
        for path in glob.glob(os.path.join(folder, "*.tmp")):
            if time.time() - os.path.getmtime(path) > STALE_TMP_S:
                os.remove(path)
                removed += 1
    return removed


def check_out(out: str):
    """Fail at once, before any work, if ``out`` or its two subfolders cannot hold the results."""
    for folder in (out, os.path.join(out, "checkpoints"), os.path.join(out, "eval")):
        problem = hvac_hrl.check_out_folder(folder)
        if problem:
            sys.exit(f"error: {problem}: choose another folder")


# ---------------------------------------------------------------------------
# Stage 1: training (in parallel processes, resumable)
# ---------------------------------------------------------------------------
def _ignore_sigint():
    """The manager process leaves Ctrl-C to the main process, which stops everything and prints one line."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class _sigint_held:
    """Hold Ctrl-C while child processes are spawned; one pressed meanwhile is raised when they are all up.

    A terminal's Ctrl-C goes to the whole process group. A child still importing its modules (before its
    initializer ignores SIGINT) would die with a KeyboardInterrupt traceback, and a parent interrupted halfway
    through spawning leaves a child without its start-up data, or a pool half built. So while spawning, this
    thread blocks SIGINT (a blocked signal stays blocked across fork and exec: the children are born deaf to
    it, and they never need it, the main process stops them), and a Python handler only notes a SIGINT that
    another thread (OpenBLAS's) received. On exit the old handler is back, and a noted Ctrl-C is raised.
    """

    def __enter__(self):
        self.pressed = False
        self.active = threading.current_thread() is threading.main_thread()   # signals are the main thread's
        if self.active:
            self.previous = signal.signal(signal.SIGINT, self._note)
            if hasattr(signal, "pthread_sigmask"):            # POSIX
                signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})

    def _note(self, signum, frame):
        self.pressed = True

    def __exit__(self, *exc):
        if not self.active:
            return
        if hasattr(signal, "pthread_sigmask"):
            signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})   # a pending Ctrl-C is noted now
        signal.signal(signal.SIGINT, self.previous)
        if self.pressed and exc[0] is None:
            raise KeyboardInterrupt


def _init_worker():
    """A training process: Ctrl-C is the main process's to handle, and tqdm gets a thread lock.

    Training makes a (disabled) tqdm bar, and tqdm's default lock is a multiprocessing semaphore; a worker
    stopped by Ctrl-C could not release it, and Python would warn of a "leaked semaphore" at exit.
    """
    _ignore_sigint()
    tqdm.set_lock(threading.RLock())


def _train_worker(run: Run, folder: str, progress) -> tuple:
    """Train one run in a worker process and save it; ``progress.put(n)`` after every round of episodes."""
    agents.use_fast_allocator()
    hvac_hrl.REGISTRY.setdefault(run.agent, run.spec)   # a spawned process knows only the agents registered on import
    round_steps = run.config.num_envs * EPISODE_STEPS
    controller, log = hvac_hrl.train(run.agent, run.steps, run.seed, run.config, progress=False,
                                     on_episode=lambda done: progress.put(round_steps), **run.task.configs())
    stem = os.path.join(folder, run.key)
    write_json(stem + "_log.json", log)
    hvac_hrl.save_controller(controller, stem + ".npz")   # atomic; its presence marks the run done
    return run.key, log["wall_time_s"]


def is_trained(run: Run, folder: str) -> bool:
    """The run's checkpoint and log exist and load; an unreadable one is reported and removed."""
    stem = os.path.join(folder, run.key)
    if not os.path.exists(stem + ".npz"):
        return False
    try:
        hvac_hrl.load_controller(stem + ".npz")
        read_json(stem + "_log.json")
        return True
    except UNREADABLE as error:
        _discard(stem + ".npz", error, "checkpoint")
        return False


def _stale(runs: list, folder: str) -> int:
    """Checkpoints of these agents, parts and seeds trained by other code or configs (kept, not used)."""
    keys = {r.key for r in runs}
    prefixes = {f"{r.agent}_{r.part}_seed{r.seed}_" for r in runs}
    found = {os.path.basename(p)[:-4] for p in glob.glob(os.path.join(folder, "*.npz"))}
    return sum(1 for k in found - keys if any(k.startswith(p) for p in prefixes))


# Measured wall time of one training on one core (s), the mean over its training seeds: this project's
# 2-core x86_64 machine at df231f3, the "Mean wall time of one training" of docs/RESULTS_default_run.md
# (5 seeds) and docs/RESULTS_paper_budget.md (2 seeds, DMPO and HRL only); quick: README's "under 2 s".
# Another 2-core machine took 1.34x as long (1,546 s against 1,154 s for the default run, the same numbers).
MEASURED_TRAINING_S = {
    ("default", "main"): {"dmpo": 95, "ddpg": 34, "d4pg": 46, "marl": 106, "hrl": 115},
    ("default", "limited"): {"dmpo": 14, "ddpg": 5, "d4pg": 6, "marl": 15, "hrl": 15},
    ("paper", "main"): {"dmpo": 488, "hrl": 614},
    ("paper", "limited"): {"dmpo": 15, "hrl": 18},
    ("quick", "main"): {"*": 2},           # "*": any agent
    ("quick", "limited"): {"*": 2},
}


def _trained_steps(steps: int, config: hvac_hrl.AgentConfig) -> int:
    """Env steps a training really runs: whole rounds of num_envs buildings x one episode."""
    round_steps = config.num_envs * EPISODE_STEPS
    return -(-steps // round_steps) * round_steps


def estimated_core_s(run: Run):
    """One core's seconds for ``run``: the measured training of the same agent, part and config (any plant),
    scaled by env steps (--steps); the measurement nearest in steps if several fit; None if none fits."""
    fits = []
    for (profile, part), seconds in MEASURED_TRAINING_S.items():
        measured = seconds.get(run.agent, seconds.get("*"))
        if part == run.part and measured is not None and profile in hvac_hrl.PROFILES:
            config, steps = hvac_hrl.training_config(run.agent, profile, part)
            if config == run.config:
                fits.append((abs(math.log(_trained_steps(run.steps, config) / _trained_steps(steps, config))),
                             measured * _trained_steps(run.steps, config) / _trained_steps(steps, config)))
    return min(fits)[1] if fits else None


def training_estimate(runs: list, jobs: int) -> str:
    """The line printed before training: how long ``runs`` should take on ``jobs`` cores, from the measurements."""
    known = [t for t in (estimated_core_s(r) for r in runs) if t is not None]
    if not known:
        return "estimate: no measured time fits these trainings' configs"
    wall = max(sum(known) / min(jobs, len(runs)), max(known))
    unknown = f" ({len(runs) - len(known)} trainings with no measured time left out)" if len(known) < len(runs) else ""
    return (f"estimate: {sum(known):,.0f} core-seconds, about {wall / 60:,.1f} min of wall time with --jobs {jobs} "
            f"on this project's 2-core machine (another measured 1.34x slower){unknown}")


def train_all(runs: list, folder: str, jobs: int) -> dict:
    """Train every run not yet in ``folder``, ``jobs`` at a time; returns {key: wall seconds} of those trained.

    Trainings always run in worker processes started with one BLAS thread each (OPENBLAS_NUM_THREADS is
    read when a process imports NumPy), so ``jobs`` trainings use ``jobs`` cores.
    """
    todo = [r for r in runs if not is_trained(r, folder)]
    stale = _stale(runs, folder)
    note = f" ({stale} older checkpoints of other code or configs are not used)" if stale else ""
    print(f"training: {len(runs) - len(todo)} of {len(runs)} agents already in {folder}, {len(todo)} to train{note}")
    if not todo:
        return {}
    print(training_estimate(todo, jobs))
    total = sum(-(-r.steps // (r.config.num_envs * EPISODE_STEPS)) * r.config.num_envs * EPISODE_STEPS for r in todo)
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")   # inherited by the workers
    context = multiprocessing.get_context("spawn")
    manager = pool = bar = None
    times = {}
    try:
        multiprocessing.resource_tracker.ensure_running()   # first: starting it unblocks SIGINT again
        with _sigint_held():        # the manager and the workers start with Ctrl-C blocked (see _sigint_held)
            starting = multiprocessing.managers.SyncManager(ctx=context)
            starting.start(_ignore_sigint)
            manager = starting
            pool = context.Pool(min(jobs, len(todo)), initializer=_init_worker)
        bar = tqdm(total=total, desc=f"train {len(todo)} agents", unit="step", unit_scale=True, mininterval=1.0)
        progress = manager.Queue()
        pending = [pool.apply_async(_train_worker, (run, folder, progress)) for run in todo]
        while pending:
            for job in [j for j in pending if j.ready()]:
                key, seconds = job.get()                 # re-raises a worker's error here
                times[key] = seconds
                pending.remove(job)
                bar.set_postfix_str(f"{len(times)}/{len(todo)} done")
            time.sleep(0.2)
            while not progress.empty():
                bar.update(progress.get())
        pool.close()
    finally:
        if pool is not None:
            pool.terminate()
            pool.join()
        if manager is not None:
            manager.shutdown()
        if bar is not None:
            bar.close()
    return times


class _BarProgress:
    """``put(n)`` advances a tqdm bar: the progress channel of a training run in this process."""

    def __init__(self, bar):
        self.bar = bar

    def put(self, n):
        self.bar.update(n)


def train_one(run: Run, folder: str) -> dict:
    """Train one run here, in this process (the --train-run of a printed job line)."""
    if is_trained(run, folder):
        print(f"{run.key} is already trained in {folder}")
        return {}
    with tqdm(total=-(-run.steps // (run.config.num_envs * EPISODE_STEPS)) * run.config.num_envs * EPISODE_STEPS,
              desc=f"train {run.agent} ({run.part}) seed {run.seed}", unit="step", unit_scale=True) as bar:
        key, seconds = _train_worker(run, folder, _BarProgress(bar))
    print(f"trained {key} in {seconds:.0f} s")
    return {key: seconds}


# ---------------------------------------------------------------------------
# Stage 2: evaluation
# ---------------------------------------------------------------------------
def _fixed_controller(name: str, task: Task):
    """A reference controller of the registry (HBP, the energy-optimal controller) for this task."""
    return hvac_hrl.spec(name).make(task.plant, task.scenario, task.reward)


def _load_eval(path: str) -> dict:
    with np.load(path) as data:
        return {"episodes": {k[9:]: data[k] for k in data.files if k.startswith("episodes/")},
                "traces": {k[7:]: data[k] for k in data.files if k.startswith("traces/")},
                "seeds": data["seeds"].tolist()}


def evaluate_all(runs: list, task: Task, checkpoints: str, folder: str, eval_seeds: list,
                 load_only: bool = False) -> dict:
    """Evaluate every trained controller, HBP and the energy-optimal controller; traces saved in ``folder``.

    Evaluations already saved for these seeds, task and code are loaded, not rerun (an unreadable one is
    reported and recomputed); ``load_only`` fails if one is missing.
    """
    items = [(r.key, r) for r in runs] + [(name, None) for name in hvac_hrl.fixed_agents()]
    results, code = {}, LOADED_CODE["evaluation"]
    for name, run in tqdm(items, desc="evaluate", unit="agent", disable=load_only):
        payload = {"name": name, "seeds": eval_seeds, "sim": task.configs(), "code": code}
        path = os.path.join(folder, f"{name}_{_key(payload)}.npz")
        if os.path.exists(path):
            try:
                results[name] = _load_eval(path)
                continue
            except UNREADABLE as error:
                _discard(path, error, "cached evaluation")
        if load_only:
            sys.exit(f"--only: the saved evaluation {path} is missing: run without --only first")
        if run is None:
            controller = _fixed_controller(name, task)
        else:
            controller = hvac_hrl.load_controller(os.path.join(checkpoints, run.key + ".npz"))
        result = baselines.evaluate(controller, eval_seeds, **task.configs())
        arrays = {f"episodes/{k}": v for k, v in result["episodes"].items()}
        arrays.update({f"traces/{k}": v for k, v in result["traces"].items()})
        arrays["seeds"] = np.array(eval_seeds)
        agents.save_npz(path, arrays)
        results[name] = _load_eval(path)
    return results


def energy_bounds(eval_seeds: list, task: Task) -> list:
    """The relaxation's lower bound on each evaluation episode's energy, kWh (baselines.energy_lower_bound_kwh)."""
    return [float(baselines.energy_lower_bound_kwh(seed, handover=True, **task.configs())) for seed in eval_seeds]


# ---------------------------------------------------------------------------
# Stage 3: reward studies (no learning)
# ---------------------------------------------------------------------------
# The start-up sensitivity grids (Fig. 10): start-up energy (kWh; ours is 50), soft-load duration (s; the
# paper preset's 60, Trane's default soft-load of 600, docs/startup_sources.md) and the balance weight
# alpha_h (the paper's 30 down to 0.01). The quick profile's smaller grids only check that the study runs.
SENSITIVITY_GRIDS = {
    "full": dict(startup_energies_kwh=(5.0, 25.0, 50.0, 100.0, 200.0), soft_loads_s=(60.0, 300.0, 600.0, 900.0),
                 alpha_h_values=(30.0, 10.0, 3.0, 1.0, 0.3, 0.1, 0.03, 0.01)),
    "quick": dict(startup_energies_kwh=(10.0, 50.0), soft_loads_s=(60.0, 600.0), alpha_h_values=(30.0, 0.3)),
}


def reward_studies(eval_seeds: list, task: Task, grid: str = "full") -> dict:
    """Scripted swap schedules on the task (the best one is the return reference) and the start-up study.

    ``swap``: one chiller on, the same feedback setpoint controller, swapped every k steps
    (baselines.scripted_swap_study). ``best_schedule``: the best chiller schedule, per seed the better
    on the simulator of a dynamic programme over hand-over times and overlaps and of every periodic
    schedule (baselines.best_schedule_return; None unless two chillers and n_d = 1), the return reference. ``sensitivity``: the best swap interval over start-up energy x
    soft-load duration, lockouts off and on, and over the balance weight alpha_h
    (baselines.startup_sensitivity), on the first SENSITIVITY_SEEDS evaluation seeds.
    """
    with tqdm(total=3, desc="reward studies", unit="study") as bar:
        swap = baselines.scripted_swap_study(eval_seeds, **task.configs())
        bar.update()
        schedule = None     # the DP needs two chillers, n_d = 1 (baselines.best_schedule_return)
        if (task.chillers, task.n_desired) == (2, 1):
            schedule = baselines.best_schedule_return(eval_seeds, **task.configs())
            schedule.pop("seconds", None)       # a timing: timings.json has the stage's wall time
        bar.update()
        sensitivity = baselines.startup_sensitivity(eval_seeds[:SENSITIVITY_SEEDS], base_plant=task.plant,
                                                    scenario=task.scenario, reward=task.reward,
                                                    **SENSITIVITY_GRIDS[grid])
        sensitivity.pop("seconds", None)        # a timing: timings.json has the stage's wall time
        bar.update()
    return {"swap": swap, "best_schedule": schedule, "sensitivity": sensitivity}


# ---------------------------------------------------------------------------
# Stage 4: statistics over training seeds and evaluation episodes
# ---------------------------------------------------------------------------
# Agarwal et al. (2021), "Deep RL at the Edge of the Statistical Precipice" (the rliable library): report
# interquartile means and bootstrap intervals stratified so that every resample keeps each agent's number of
# runs. A score matrix here is (S training seeds, E evaluation episodes). rliable resamples the runs of each
# task independently, which assumes a separate training run per task; here one trained agent plays every
# scenario, so its scores are correlated across episodes. A resample therefore draws S training seeds with
# replacement as whole rows (within each agent: the stratum) and E episodes with replacement as whole columns
# (the same draw for every agent, so that comparisons stay paired on the scenario). HBP and the optimal
# controller do not learn: their matrices have one row, and only the episodes vary.
def iqm(values) -> float:
    """Interquartile mean: the mean of the middle 50% of the finite values (rliable's IQM, trim 25% a side)."""
    v = np.sort(np.asarray(values, dtype=float)[np.isfinite(values)])
    if v.size == 0:
        return float("nan")
    cut = int(np.floor(0.25 * v.size))
    return float(v[cut:v.size - cut].mean())


class Bootstrap:
    """Bootstrap resamples of (S, E) score matrices: whole seeds and whole episodes, paired on episodes.

    Statistics take batched matrices, (..., S, E) -> (...), so that all resamples are one array operation.
    """

    def __init__(self, episodes: int, rng: np.random.Generator, resamples: int = BOOTSTRAP_RESAMPLES):
        self.rng, self.resamples = rng, resamples
        self.episodes = rng.integers(0, episodes, (resamples, 1, episodes))

    def resample(self, matrix) -> np.ndarray:
        """(resamples, S, E): S training seeds (rows) and the drawn episodes (columns), with replacement."""
        matrix = np.atleast_2d(np.asarray(matrix, dtype=float))
        seeds = self.rng.integers(0, matrix.shape[0], (self.resamples, matrix.shape[0], 1))
        return matrix[seeds, self.episodes]

    def interval(self, statistic, *matrices) -> tuple:
        """(estimate, 2.5th, 97.5th percentile) of ``statistic(*matrices)``, each matrix (S_i, E)."""
        matrices = [np.atleast_2d(np.asarray(m, dtype=float)) for m in matrices]
        with np.errstate(all="ignore"):
            estimate = float(statistic(*[m[None] for m in matrices])[0])
            samples = statistic(*[self.resample(m) for m in matrices])
        finite = samples[np.isfinite(samples)]
        if not np.isfinite(estimate) or finite.size == 0:
            return estimate, float("nan"), float("nan")
        low, high = np.percentile(finite, [2.5, 97.5])
        return estimate, float(low), float(high)


def _mean(m) -> np.ndarray:
    """Mean over training seeds and episodes, (..., S, E) -> (...); NaNs (no off period) left out."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)     # "mean of empty slice": all NaN gives NaN
        return np.nanmean(m, axis=(-2, -1))


def bootstrap_ci(values, rng: np.random.Generator, resamples: int = BOOTSTRAP_RESAMPLES) -> tuple:
    """Mean and 95% bootstrap interval of one (training seeds, evaluation episodes) matrix (see Bootstrap)."""
    values = np.atleast_2d(np.asarray(values, dtype=float))
    return Bootstrap(values.shape[1], rng, resamples).interval(_mean, values)


def probability_of_improvement(x, y) -> np.ndarray:
    """P(X < Y): per evaluation episode, the chance a training seed of X scores below one of Y (ties 1/2),
    averaged over episodes. x: (..., S_x, E), y: (..., S_y, E) -> (...).

    rliable's probability of improvement (a Mann-Whitney U statistic per task, averaged over tasks), with
    "improvement" meaning a lower score (energy, starts, violations).
    """
    less = (x[..., :, None, :] < y[..., None, :, :]).mean(axis=(-3, -2))
    ties = (x[..., :, None, :] == y[..., None, :, :]).mean(axis=(-3, -2))
    return (less + 0.5 * ties).mean(axis=-1)


def score_matrices(evals: dict, runs: list, part: str) -> dict:
    """{agent: {metric: (S, E) array}}, rows in training-seed order; HBP and the optimal controller one row."""
    groups = {name: [evals[name]] for name in hvac_hrl.fixed_agents()}
    for agent in hvac_hrl.learned_agents():
        members = sorted((r for r in runs if r.agent == agent and r.part == part), key=lambda r: r.seed)
        if members:
            groups[agent] = [evals[r.key] for r in members]
    return {agent: {metric: np.stack([m["episodes"][metric] for m in members]).astype(float)
                    for metric in members[0]["episodes"]} for agent, members in groups.items()}


def summarise(matrices: dict, seed: int = 0) -> dict:
    """{agent: {metric: {mean, iqm, ci_low, ci_high}, "per_seed": [{metric: mean over episodes}]}}."""
    out = {}
    for agent, metrics in matrices.items():
        boot = Bootstrap(next(iter(metrics.values())).shape[1], np.random.default_rng(seed))
        out[agent] = {}
        for metric, m in metrics.items():
            mean, low, high = boot.interval(_mean, m)
            out[agent][metric] = {"mean": mean, "iqm": iqm(m), "ci_low": low, "ci_high": high}
        out[agent]["per_seed"] = [{metric: float(_mean(m[s:s + 1])) for metric, m in metrics.items()}
                                  for s in range(next(iter(metrics.values())).shape[0])]
    return out


IMPROVEMENTS = (("hrl", "hbp", "energy_kwh"), ("hrl", "dmpo", "energy_kwh"), ("hrl", "marl", "energy_kwh"),
                ("hrl", "dmpo", "chiller_starts"), ("hrl", "hbp", "violation_steps"))


def improvement_table(matrices: dict, seed: int = 0) -> list:
    """P(X < Y) in a metric, with its 95% stratified bootstrap interval, for the pairs of IMPROVEMENTS."""
    rows = []
    for x, y, metric in IMPROVEMENTS:
        if x in matrices and y in matrices:
            boot = Bootstrap(matrices[x][metric].shape[1], np.random.default_rng(seed))
            p, low, high = boot.interval(probability_of_improvement, matrices[x][metric], matrices[y][metric])
            rows.append({"x": x, "y": y, "metric": metric, "p": p, "ci_low": low, "ci_high": high})
    return rows


# ---------------------------------------------------------------------------
# Stage 5: figures
# ---------------------------------------------------------------------------
def _save(fig: Figure, path: str, layout: bool = True):
    if layout:
        fig.tight_layout()
    agents.atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=110))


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


def figure1(path: str, task: Task):
    """The agent-HVAC loop (paper Fig. 1)."""
    plant, reward = task.plant, task.reward
    fig = Figure(figsize=(8.5, 5))
    ax = fig.subplots()
    ax.set_axis_off()
    ax.set_xlim(-0.02, 1.02), ax.set_ylim(-0.02, 1.0)
    _box(ax, (0.17, 0.8), f"Agent\n(acts every {STEP_MIN:g} min)", "#d9ead3", width=0.28)
    _box(ax, (0.76, 0.8), f"Chillers 1..{plant.n_chillers}\n(on/off, setpoint "
         f"{plant.setpoint_min_f:g}-{plant.setpoint_max_f:g} °F)", "#cfe2f3", width=0.4)
    _box(ax, (0.76, 0.22), "AHU coil: cold water cools\nthe building air (supply\ntemperature, "
         f"{reward.constraint_low_f:g}-{reward.constraint_high_f:g} °F)", "#fce5cd", width=0.4, height=0.2)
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
    goals = hvac_hrl.STEP_GOALS
    fig = Figure(figsize=(8, 4.6))
    ax = fig.subplots()
    ax.set_axis_off()
    ax.set_xlim(0, 1), ax.set_ylim(0, 1)
    _box(ax, (0.2, 0.78), "High-level agent (HLA)\nDMPO, discrete", "#d9ead3", width=0.32, height=0.16)
    _box(ax, (0.2, 0.3), "Low-level agent (LLA)\nDMPO", "#d9ead3", width=0.32, height=0.16)
    _box(ax, (0.78, 0.54), f"Chiller plant\n(env, {STEP_MIN:g}-min steps)", "#cfe2f3", width=0.3, height=0.18)
    _arrow(ax, (0.2, 0.69), (0.2, 0.39), f"pattern + step goal k\n(k = {min(goals) * STEP_MIN:g} min .. "
           f"{max(goals) * STEP_MIN / 60:g} h)", offset=(0.14, -0.04))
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
    fig = Figure(figsize=(7.5, 4.5))
    ax = fig.subplots()
    for agent in (a for a in hvac_hrl.display_order() if logs.get(a)):     # every learned agent trained
        curves = logs[agent]
        steps = np.array(curves[0]["env_steps"])
        returns = np.array([c["episode_return"] for c in curves])
        ax.plot(steps, returns.mean(axis=0), color=_color(agent), label=f"{_label(agent)} ({len(curves)} seeds)")
        if len(curves) > 1:
            ax.fill_between(steps, returns.min(axis=0), returns.max(axis=0), color=_color(agent), alpha=0.2)
    ax.axvline(EARLY_STEPS, color="grey", linestyle=":", linewidth=1)
    ax.text(EARLY_STEPS, ax.get_ylim()[0], f" {EARLY_STEPS // 1000}k steps", color="grey", fontsize=8, va="bottom")
    ax.set_xlabel(f"env steps ({STEP_MIN:g}-minute building-steps)")
    ax.set_ylabel("episode return (task reward R, 12 h)")
    ax.set_title("Fig. 3: training episode return (mean; band = range over training seeds)")
    ax.legend()
    ax.grid(alpha=0.3)
    _save(fig, path)


def _episode(evals: dict, agent: str, index: int = 0) -> dict:
    return {k: v[index] for k, v in evals[agent]["traces"].items()}


def _hours(T: int) -> np.ndarray:
    """The end of each step of an episode, in hours."""
    return (np.arange(T) + 1) * STEP_MIN / 60.0


def _shown(evals: dict) -> list:
    """The agents of ``evals`` in display order (hvac_hrl.REGISTRY)."""
    return [a for a in hvac_hrl.display_order() if a in evals]


def figure4(path: str, evals: dict):
    """Per-step rewards in one evaluation episode (paper Fig. 4)."""
    fig = Figure(figsize=(11, 7))
    axes = fig.subplots(2, 2, sharex=True)
    panels = (("task reward R(t)", lambda e: e["reward"]),
              ("temperature reward  -alpha_c c^lambda_c", lambda e: e["reward_temperature"]),
              ("power reward  alpha_p p^lambda_p", lambda e: e["reward_power"]),
              ("balance reward  alpha_h h^lambda_h - alpha_o 1(n_e != n_d)",
               lambda e: e["reward_balance"] + e["reward_onoff"]))
    for ax, (title, value) in zip(axes.ravel(), panels):
        for agent in _shown(evals):
            e = _episode(evals, agent)
            ax.plot(_hours(len(e["reward"])), value(e), color=_color(agent), label=_label(agent), linewidth=1.1)
        ax.set_title(title, fontsize=10)
        ax.set_ylabel("reward per 5-min step")
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("time in episode (h)")
    axes[0, 1].set_yscale("symlog", linthresh=1.0)
    axes[0, 0].set_yscale("symlog", linthresh=10.0)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(handles), fontsize=8.5, frameon=False)
    fig.suptitle(f"Fig. 4: rewards in one evaluation episode (scenario seed {evals['hbp']['seeds'][0]}; "
                 "symlog scales on top)")
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    _save(fig, path, layout=False)


def figure_chiller(path: str, evals: dict, chiller: int):
    """Chiller on/off states over one episode, a panel per agent (paper Figs. 5 and 6)."""
    shown = _shown(evals)
    rows = -(-len(shown) // 2)                              # two panels a row, as many rows as agents need
    fig = Figure(figsize=(11, 2.5 * rows))
    axes = fig.subplots(rows, 2, sharex=True, sharey=True, squeeze=False)
    for ax in axes.ravel()[len(shown):]:
        ax.set_axis_off()
    for ax, agent in zip(axes.ravel(), shown):
        e = _episode(evals, agent)
        on = e["enabled"][:, chiller].astype(float)
        ax.step(_hours(len(on)), on, where="post", color=_color(agent), linewidth=1.3)
        ax.fill_between(_hours(len(on)), on, step="post", color=_color(agent), alpha=0.25)
        starts = int(baselines.starts_per_chiller(evals[agent]["traces"])[0, chiller])
        ax.set_title(f"{_label(agent)}: {starts} start{'s' * (starts != 1)}", fontsize=10)
        ax.set_yticks([0, 1], ["off", "on"])
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("time in episode (h)")
    fig.suptitle(f"Fig. {5 + chiller}: chiller {chiller + 1} on/off states in one evaluation episode")
    _save(fig, path)


def figure7(path: str, evals: dict, reward: sim.RewardConfig):
    """The constrained temperature in one evaluation episode (paper Fig. 7)."""
    fig = Figure(figsize=(10, 4.8))
    ax = fig.subplots()
    for agent in _shown(evals):
        e = _episode(evals, agent)
        ax.plot(_hours(len(e["temperature_f"])), e["temperature_f"], color=_color(agent), label=_label(agent),
                linewidth=1.2)
    for bound in (reward.constraint_low_f, reward.constraint_high_f):
        ax.axhline(bound, color="red", linestyle="--", linewidth=1.2)
    ax.axhspan(reward.band_low_f, reward.band_high_f, color="green", alpha=0.08,
               label=f"reward band {reward.band_low_f:g}-{reward.band_high_f:g} °F")
    ax.text(0.1, reward.constraint_high_f + 0.2, f"constraint {reward.constraint_high_f:g} °F", color="red", fontsize=8)
    ax.text(0.1, reward.constraint_low_f - 0.8, f"constraint {reward.constraint_low_f:g} °F", color="red", fontsize=8)
    ax.set_xlabel("time in episode (h)")
    ax.set_ylabel("AHU supply temperature (°F)")
    ax.set_title("Fig. 7: the constrained (AHU supply) temperature in one evaluation episode")
    ax.legend(fontsize=8, ncol=4, loc="upper right")
    ax.grid(alpha=0.3)
    _save(fig, path)


def figure8(path: str, evals: dict):
    """Plant power in one evaluation episode (paper Fig. 8)."""
    fig = Figure(figsize=(10, 4.8))
    ax = fig.subplots()
    for agent in _shown(evals):
        e = _episode(evals, agent)
        ax.plot(_hours(len(e["power_kw"])), e["power_kw"], color=_color(agent), label=_label(agent), linewidth=1.1)
    ax.set_xlabel("time in episode (h)")
    ax.set_ylabel("plant electric power (kW, start-ups included)")
    ax.set_title("Fig. 8: plant power in one evaluation episode (spikes are chiller start-ups)")
    ax.legend(fontsize=8, ncol=4)
    ax.grid(alpha=0.3)
    _save(fig, path)


PREFERENCE = {"violations_max": 1.0, "off_time_min_h": 2.0}   # the gold box of Fig. 9 (ours; the paper gives none)


def figure9(path: str, limited: dict):
    """The limited-data trade-off in 3-D (paper Fig. 9): violations, off time, power; the gold box."""
    fig = Figure(figsize=(8, 6.5))
    ax = fig.add_subplot(projection="3d")
    hbp_power = limited["hbp"]["mean_power_kw"]["mean"]
    points = {agent: (limited[agent]["violation_steps"]["mean"], limited[agent]["avg_chiller_off_time_h"]["mean"],
                      limited[agent]["mean_power_kw"]["mean"]) for agent in _shown(limited)}
    finite = np.array([p for p in points.values() if np.isfinite(p).all()])
    off_max = max(13.0, float(finite[:, 1].max()) * 1.05)
    v_max = max(5.0, float(finite[:, 0].max()) * 1.05)
    p_low, p_high = float(finite[:, 2].min()) * 0.95, float(finite[:, 2].max()) * 1.05
    for agent, (v, off, p) in points.items():
        off = off if np.isfinite(off) else off_max          # never off: drawn at the axis end
        ax.scatter(v, off, p, color=_color(agent), s=60, depthshade=False)
        ax.text(v, off, p, f"  {_label(agent)}", fontsize=8)
    box_v, box_off, box_p = (0.0, PREFERENCE["violations_max"]), (PREFERENCE["off_time_min_h"], off_max), \
        (p_low, hbp_power)
    for x in box_v:
        for y in box_off:
            ax.plot([x, x], [y, y], box_p, color="goldenrod", linewidth=1.5)
        for z in box_p:
            ax.plot([x, x], box_off, [z, z], color="goldenrod", linewidth=1.5)
    for y in box_off:
        for z in box_p:
            ax.plot(box_v, [y, y], [z, z], color="goldenrod", linewidth=1.5)
    ax.set_xlim(0, v_max), ax.set_ylim(0, off_max), ax.set_zlim(p_low, p_high)
    ax.set_xlabel("avg temperature violations\n(steps per episode)")
    ax.set_ylabel("avg chiller off time (h)")
    ax.set_zlabel(f"avg power per {STEP_MIN:g} min (kW)")
    ax.set_title(f"Fig. 9: agents trained on 28 days ({LIMITED_STEPS:,} steps); gold box: <= "
                 f"{PREFERENCE['violations_max']:g} violations,\n>= {PREFERENCE['off_time_min_h']:g} h off time, "
                 f"power below HBP's ({hbp_power:.0f} kW)", fontsize=10)
    _save(fig, path)


FEW_HOURS_MIN = (120.0, 360.0)   # "switches between chillers every few hours" (paper §5.3): 2-6 h, ours


def figure10(path: str, sensitivity: dict, alpha_h: float | None = None):
    """The reward's optimum against start-up physics and the balance weight (ours; no learning).

    Heat maps: the swap interval that maximises R(t) for a scripted one-chiller schedule, over start-up
    energy x soft-load duration, lockouts off and on; gold frames mark cells whose optimum lies in the
    paper's "every few hours". Right: the optimum against alpha_h, the few-hours band shaded.
    """
    fig = Figure(figsize=(15, 5.2), layout="constrained")
    axes = fig.subplots(1, 3, gridspec_kw={"width_ratios": [1, 1, 1.1]})
    energies, soft = sensitivity["startup_energies_kwh"], sensitivity["soft_loads_s"]
    periods = np.asarray(sensitivity["periods_min"], dtype=float)
    norm = matplotlib.colors.LogNorm(vmin=periods.min(), vmax=periods.max())
    grids = np.asarray(sensitivity["best_swap_min"], dtype=float)      # (energies, soft loads, lockouts)
    for ax, k, lockout in zip(axes[:2], range(grids.shape[2]), sensitivity["lockouts"]):
        best = grids[:, :, k]
        image = ax.imshow(best, origin="lower", cmap="viridis", norm=norm, aspect="auto")
        for i in range(best.shape[0]):
            for j in range(best.shape[1]):
                never = best[i, j] >= EPISODE_STEPS * STEP_MIN
                label = "n/a" if not np.isfinite(best[i, j]) else "never" if never else f"{best[i, j]:g}"
                ax.text(j, i, label, ha="center", va="center", fontsize=8,
                        color="white" if best[i, j] < np.sqrt(periods.min() * periods.max()) else "black")
                if FEW_HOURS_MIN[0] <= best[i, j] <= FEW_HOURS_MIN[1]:
                    ax.add_patch(Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, edgecolor="gold", linewidth=2.5))
        ax.set_xticks(range(len(soft)), [f"{s / 60:g}" for s in soft])
        ax.set_yticks(range(len(energies)), [f"{e:g}" for e in energies])
        ax.set_xlabel("soft-load duration (min)")
        lock = sensitivity["lockout_s"]
        ax.set_title(f"best swap interval (min), lockouts {'on' if lockout else 'off'}" + (
            f"\n(start-to-start {lock['min_start_to_start_s'] / 60:g} min, stop-to-start "
            f"{lock['min_stop_to_start_s'] / 60:g} min)" if lockout else "\n(no anti-recycle timers)"), fontsize=10)
    axes[0].set_ylabel("start-up energy (kWh per start)")
    fig.colorbar(image, ax=axes[:2].tolist(), label="best swap interval (min)", shrink=0.9)
    ax = axes[2]
    alphas = np.asarray(sensitivity["alpha_h_values"], dtype=float)
    ax.plot(alphas, sensitivity["alpha_best_swap_min"], "o-", color="black")
    ax.axhspan(*FEW_HOURS_MIN, color="gold", alpha=0.3, label="paper: every few hours (2-6 h)")
    ax.axvline(sim.RewardConfig().alpha_h, color="grey", linestyle=":", label="paper's alpha_h = 30")
    if alpha_h is not None and alpha_h != sim.RewardConfig().alpha_h:      # the task's own weight
        ax.axvline(alpha_h, color="tab:red", linestyle="--", label=f"this task's alpha_h = {alpha_h:g}")
    ax.set_xscale("log"), ax.set_yscale("log")
    ax.set_xlabel("balance weight alpha_h")
    ax.set_title("best swap interval (min, log) against alpha_h\n(the run's plant)", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which="both")
    few = int(np.sum((grids >= FEW_HOURS_MIN[0]) & (grids <= FEW_HOURS_MIN[1])))
    fig.suptitle("Fig. 10 (ours): the swap interval that maximises R(t) for a scripted one-chiller schedule; what "
                 "start-up physics or balance weight would make 'every few hours' (2-6 h) the optimum?\n"
                 f"Heat maps: gold frames mark cells whose optimum is every few hours ({few} of {grids.size} cells). "
                 "Right: the gold band is every few hours.", fontsize=10.5)
    _save(fig, path, layout=False)


# ---------------------------------------------------------------------------
# Across tasks: Fig. 11 (ours) and TASKS.md, from the runs in sibling output folders (README, "Where the hierarchy helps")
# ---------------------------------------------------------------------------
RETURN_PAIRS = (("hrl", "dmpo"), ("hrl", "marl"))   # P(HRL > X in task return), in TASKS.md
CROSS_TASK_METRICS = (("chiller_starts", "starts", "{:.1f}"), ("handovers", "hand-overs", "{:.1f}"),
                      ("short_cycles", "short cycles", "{:.1f}"), ("violation_steps", "violations", "{:.1f}"))


def return_improvements(matrices: dict, seed: int = 0) -> list:
    """P(X > Y in task return) with its 95% stratified bootstrap interval, for the pairs of RETURN_PAIRS.

    The probability of improvement of :func:`probability_of_improvement` with the roles swapped
    (higher is better for a return): P(X > Y) = P(Y < X).
    """
    rows = []
    for x, y in RETURN_PAIRS:
        if x in matrices and y in matrices:
            boot = Bootstrap(matrices[x]["task_return"].shape[1], np.random.default_rng(seed))
            p, low, high = boot.interval(probability_of_improvement, matrices[y]["task_return"],
                                         matrices[x]["task_return"])
            rows.append({"x": x, "y": y, "metric": "task_return", "p_x_higher": p, "ci_low": low, "ci_high": high})
    return rows


def _task_name(results: dict) -> str:
    """A task's short name: "paper" for the paper's, else its default folder's suffix (realistic_alpha_h10)."""
    task = Task(**results["task"])
    return "paper" if task == Task() else task.default_out()[len("results_"):]


def sibling_tasks(out: str, results: dict, quiet: bool = False) -> list:
    """This run's results and those of every sibling folder of ``out`` (results/, results_*/) that holds a
    results.json comparable with it, sorted by the task's scripted-optimal swap interval. Each entry:
    {"folder", "name", "results"}.

    Comparable: the same profile (its name and every field: steps, seeds, networks), the same evaluation
    seeds and the same evaluation code hash, and the fields Fig. 11 needs. A folder that differs, or whose
    task name is already taken (a copy of a task's folder), is skipped with a printed line naming it and why;
    the folders used are printed too (``quiet``: print nothing)."""
    say = (lambda text: None) if quiet else print
    out = os.path.abspath(out)
    entries = [{"folder": out, "name": _task_name(results), "results": results}]
    parent = os.path.dirname(out)
    same = ("profile_name", "profile", "eval_seeds")
    for folder in sorted(glob.glob(os.path.join(parent, "results")) + glob.glob(os.path.join(parent, "results_*"))):
        path = os.path.join(folder, "results.json")
        if os.path.abspath(folder) == out or not os.path.isfile(path):
            continue
        try:
            other = read_json(path)
            for needed in (other["limits"]["best_schedule_return"], other["best_scripted_swap_min"],
                           other["return_improvements"], other["summary"]["main"], other["task"]):
                if needed is None:
                    raise ValueError("a field Fig. 11 needs is null")
            name = _task_name(other)
        except (OSError, ValueError, KeyError, TypeError) as error:
            say(f"Fig. 11: skipping {folder}: no comparable results.json ({type(error).__name__}: {error})")
            continue
        as_read = lambda v: nan_for_null(json.loads(json.dumps(hvac_hrl.strict_json(v), default=_jsonable)))
        differs = [k for k in same if json.dumps(as_read(other.get(k))) != json.dumps(as_read(results.get(k)))]
        if (other.get("code") or {}).get("evaluation") != (results.get("code") or {}).get("evaluation"):
            differs.append("evaluation code hash")
        if differs:
            say(f"Fig. 11: skipping {folder}: its {', '.join(differs)} differ from this run's")
        elif name in {e["name"] for e in entries}:
            say(f"Fig. 11: skipping {folder}: task {name} is already drawn from another folder")
        else:
            entries.append({"folder": os.path.abspath(folder), "name": name, "results": other})
    say("Fig. 11 / TASKS.md use: " + ", ".join(f"{e['name']} ({e['folder']})" for e in entries))
    return sorted(entries, key=lambda e: (e["results"]["best_scripted_swap_min"], e["name"]))


def _ratio(stats: dict, reference: float) -> tuple:
    """(mean, ci_low, ci_high) of a metric's interval divided by a reference (a constant of the task)."""
    values = [stats["mean"] / reference, stats["ci_low"] / reference, stats["ci_high"] / reference]
    return values[0], min(values[1:]), max(values[1:])


def figure11(path: str, tasks: list):
    """Fig. 11 (ours): each learner's task return as a fraction of the best schedule's, and its starts,
    against the task's scripted-optimal swap interval, one point per task and agent (95% intervals)."""
    fig = Figure(figsize=(11, 4.8))
    ax_return, ax_starts = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    shown = [a for a in hvac_hrl.learned_agents() if any(a in t["results"]["summary"]["main"] for t in tasks)]
    for j, agent in enumerate(shown):
        nudge = 1.0 + 0.06 * (j - (len(shown) - 1) / 2)          # side by side on the log axis
        xs, ratios, starts = [], [], []
        for t in tasks:
            main = t["results"]["summary"]["main"]
            if agent in main:
                xs.append(t["results"]["best_scripted_swap_min"] / 60.0 * nudge)   # h
                ratios.append(_ratio(main[agent]["task_return"], t["results"]["limits"]["best_schedule_return"]))
                s = main[agent]["chiller_starts"]
                starts.append((s["mean"], s["ci_low"], s["ci_high"]))
        for ax, rows in ((ax_return, ratios), (ax_starts, starts)):
            rows = np.array(rows, dtype=float).reshape(-1, 3)
            ax.errorbar(xs, rows[:, 0], yerr=[rows[:, 0] - rows[:, 1], rows[:, 2] - rows[:, 0]], fmt="o-",
                        color=_color(agent), label=_label(agent), capsize=3, markersize=5, linewidth=1)
    x_task = [t["results"]["best_scripted_swap_min"] / 60.0 for t in tasks]
    kinds = ", ".join(sorted({SCHEDULE_LABELS.get(k, k) for k in
                              (t["results"]["limits"].get("best_schedule_kind", "dp") for t in tasks)}))
    ax_return.axhline(1.0, color="black", linestyle="--", linewidth=1, label=f"best schedule ({kinds})")
    ax_starts.plot(x_task, [t["results"]["limits"]["best_schedule_starts"] for t in tasks], "k*--", markersize=10,
                   label=f"best schedule ({kinds})")
    for ax in (ax_return, ax_starts):
        ax.set_xscale("log")
        ax.set_xlabel("the task's scripted-optimal swap interval (log scale)")
        ticks = sorted(set(x_task))
        ax.set_xticks(ticks)
        ax.set_xticklabels([_swap_label(x * 60.0) + "\n" + "\n".join(t["name"] for t, xt in zip(tasks, x_task)
                                                                    if xt == x) for x in ticks], fontsize=7)
        ax.minorticks_off()
        ax.grid(alpha=0.3)
    ax_return.set_ylabel("task return / best schedule's (1 = the optimum)")
    ax_starts.set_ylabel("chiller starts per episode (12 h)")
    ax_return.legend(fontsize=8, loc="best")
    ax_starts.legend(fontsize=8, loc="best")
    fig.suptitle(f"Fig. 11 (ours): where does the hierarchy help? {len(tasks)} task(s); means with 95% bootstrap "
                 "intervals over training seeds and evaluation episodes", fontsize=10)
    _save(fig, path)


def _cell(fmt: str, stats) -> str:
    mean, low, high = stats
    return f"{_fmt(fmt, mean)} [{_fmt(fmt, low)}, {_fmt(fmt, high)}]"


def tasks_markdown(tasks: list) -> str:
    """TASKS.md: per task and agent, return / best schedule, starts, hand-overs, short cycles, energy / optimal
    and violations with their intervals, and P(HRL > DMPO), P(HRL > MARL) in task return."""
    lines = ["# Across tasks", "",
             "One row per task and learned agent, from the runs in sibling folders (Fig. 11, ours). Means "
             "[95% bootstrap intervals over training seeds and evaluation episodes]. Return / best schedule: the "
             "task return over the best chiller schedule's (`baselines.best_schedule_return`); energy / optimal: "
             "the energy over the energy-optimal controller's.", "",
             "| task | scripted optimum | agent | return / best schedule | "
             + " | ".join(t[1] for t in CROSS_TASK_METRICS) + " | energy / optimal |",
             "|---" * (len(CROSS_TASK_METRICS) + 5) + "|"]
    pairs = []
    for t in tasks:
        r = t["results"]
        limits, main = r["limits"], r["summary"]["main"]
        head = f"| {t['name']} | {_swap_label(r['best_scripted_swap_min'])} |"
        kind = SCHEDULE_LABELS.get(limits.get("best_schedule_kind", "dp"), limits.get("best_schedule_kind"))
        lines.append(f"{head} best schedule ({kind}) | 1 | {limits['best_schedule_starts']:.1f} | | | | |")
        for agent in (a for a in hvac_hrl.learned_agents() if a in main):
            m = main[agent]
            cells = [_cell("{:.3f}", _ratio(m["task_return"], limits["best_schedule_return"]))]
            cells += [_cell(fmt, (m[k]["mean"], m[k]["ci_low"], m[k]["ci_high"])) for k, _, fmt in CROSS_TASK_METRICS]
            cells.append(_cell("{:.3f}", _ratio(m["energy_kwh"], limits["optimal_energy_kwh"])))
            lines.append(f"{head} {_label(agent)} | " + " | ".join(cells) + " |")
        for row in r["return_improvements"]:
            pairs.append(f"| {t['name']} | P({_label(row['x'])} > {_label(row['y'])}) | {row['p_x_higher']:.2f} "
                         f"[{row['ci_low']:.2f}, {row['ci_high']:.2f}] |")
    lines += ["", "Probability of improvement in task return (rliable's, `reproduce.probability_of_improvement`):", "",
              "| task | pair | P [95% interval] |", "|---|---|---|"] + pairs
    lines += ["", "Runs: " + "; ".join(f"{t['name']}: `{t['results']['command']}`" for t in tasks)]
    return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class FigureInputs:
    """Everything a figure may draw from, one object handed to every figure.

    task        the plant and task of the run
    results     results.json's content (summaries per part, reward studies, claims)
    logs        {agent: [training log of each main-part seed]}
    evals       {run key or fixed agent: evaluation} for every evaluated controller and seed
    runs        the trainings of the run (hvac_hrl agent, part, seed, key)
    out         the run's output folder (Fig. 11 reads the sibling folders beside it)
    """

    task: Task
    results: dict
    logs: dict
    evals: dict
    runs: tuple
    out: str

    @property
    def first_seed(self) -> dict:
        """Per agent, the evaluation of its first training seed's main run (the per-episode figures)."""
        return _first_seed_evals(self.evals, list(self.runs))


@dataclass(frozen=True)
class FigureSpec:
    """One figure: its name (``--only``), the file it is saved as, and how it is drawn from a FigureInputs."""

    name: str
    file: str
    draw: object          # callable(path, FigureInputs)
    needs: str            # what it draws from, in words


FIGURES = {spec.name: spec for spec in (
    FigureSpec("fig1", "agent_hvac_loop", lambda p, d: figure1(p, d.task), "the task"),
    FigureSpec("fig2", "hrl_loop", lambda p, d: figure2(p), "nothing (a diagram)"),
    FigureSpec("fig3", "episode_return", lambda p, d: figure3(p, d.logs), "training logs"),
    FigureSpec("fig4", "rewards", lambda p, d: figure4(p, d.first_seed), "first-seed evaluations"),
    FigureSpec("fig5", "chiller1", lambda p, d: figure_chiller(p, d.first_seed, 0), "first-seed evaluations"),
    FigureSpec("fig6", "chiller2", lambda p, d: figure_chiller(p, d.first_seed, 1), "first-seed evaluations"),
    FigureSpec("fig7", "temperature", lambda p, d: figure7(p, d.first_seed, d.task.reward),
               "first-seed evaluations, the reward's constraint"),
    FigureSpec("fig8", "power", lambda p, d: figure8(p, d.first_seed), "first-seed evaluations"),
    FigureSpec("fig9", "tradeoff", lambda p, d: figure9(p, d.results["summary"]["limited"]),
               "the limited part's summary"),
    FigureSpec("fig10", "startup_sensitivity", lambda p, d: figure10(p, d.results["reward_studies"]["sensitivity"],
                                                                  d.task.reward.alpha_h),
               "the start-up sensitivity study"),
    FigureSpec("fig11", "across_tasks", lambda p, d: figure11(p, sibling_tasks(d.out, d.results)),
               "this run's results and those of the sibling output folders"),
)}


def draw_figures(which: list, folder: str, inputs: FigureInputs) -> list:
    """Draw the named figures of FIGURES into ``folder``; returns their paths."""
    paths = []
    for name in tqdm(which, desc="figures", unit="fig"):
        path = os.path.join(folder, f"{name}_{FIGURES[name].file}.png")
        FIGURES[name].draw(path, inputs)
        paths.append(path)
    return paths


# ---------------------------------------------------------------------------
# Stage 6: the paper's claims, each judged by a rule on an interval
# ---------------------------------------------------------------------------
HOLDS, FAILS, UNSURE, NOT_JUDGED = "holds", "does not hold", "inconclusive", "not judged"
EARLY_STEPS = 100_000        # paper Fig. 3: "within the first 100,000 steps"
OPS = {">": lambda x, t: x > t, ">=": lambda x, t: x >= t, "<": lambda x, t: x < t, "<=": lambda x, t: x <= t}


@dataclass(frozen=True)
class Condition:
    """One inequality of a claim's rule, judged on the 95% interval of its quantity.

    It holds if the whole interval satisfies it, does not hold if the whole interval violates it, and is
    inconclusive if the interval straddles the threshold.
    """

    quantity: str
    estimate: float
    low: float
    high: float
    op: str
    threshold: float

    @property
    def verdict(self) -> str:
        test = OPS[self.op]
        if not np.isfinite([self.estimate, self.low, self.high]).all():
            return UNSURE
        if test(self.low, self.threshold) and test(self.high, self.threshold):
            return HOLDS
        if not test(self.low, self.threshold) and not test(self.high, self.threshold):
            return FAILS
        return UNSURE

    def as_dict(self) -> dict:
        return {"quantity": self.quantity, "estimate": self.estimate, "interval": [self.low, self.high],
                "op": self.op, "threshold": self.threshold, "verdict": self.verdict}


def all_of(verdicts) -> str:
    """Kleene's three-valued AND: fails if any fails, holds if all hold, else inconclusive."""
    verdicts = list(verdicts)
    if FAILS in verdicts:
        return FAILS
    return HOLDS if all(v == HOLDS for v in verdicts) else UNSURE


def negate(verdict: str) -> str:
    return {HOLDS: FAILS, FAILS: HOLDS}.get(verdict, verdict)


@dataclass(frozen=True)
class Claim:
    id: str
    text: str
    rule: str
    verdict: str
    conditions: tuple = ()
    note: str = ""

    def as_dict(self) -> dict:
        judged = next((c for c in self.conditions if c.verdict != HOLDS), self.conditions[0]) \
            if self.conditions else None
        return {"id": self.id, "claim": self.text, "rule": self.rule, "verdict": self.verdict,
                "interval": [judged.low, judged.high] if judged else None,
                "conditions": [c.as_dict() for c in self.conditions], "note": self.note}


def _difference_over_seeds(a, b, seed: int = 0) -> tuple:
    """mean(a) - mean(b) and its 95% bootstrap interval, each list's training seeds resampled on their own."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    rng = np.random.default_rng(seed)
    draws = a[rng.integers(0, a.size, (BOOTSTRAP_RESAMPLES, a.size))].mean(axis=1) \
        - b[rng.integers(0, b.size, (BOOTSTRAP_RESAMPLES, b.size))].mean(axis=1)
    low, high = np.percentile(draws, [2.5, 97.5])
    return float(a.mean() - b.mean()), float(low), float(high)


def returns_at(logs: dict, agent: str, steps: int) -> list:
    """Per training seed, the episode return logged last at or before ``steps`` env steps."""
    out = []
    for log in logs.get(agent, []):
        at = [r for s, r in zip(log["env_steps"], log["episode_return"]) if s <= steps]
        out.append(at[-1] if at else float("nan"))
    return out


class Judge:
    """The statistics a claim's conditions are judged on: means, differences and savings with 95% intervals.

    ``matrices`` are a part's score matrices (see score_matrices), ``logs`` the training logs (for C1).
    """

    def __init__(self, matrices: dict, logs: dict | None = None, seed: int = 0):
        self.m, self.logs, self.seed = matrices, logs or {}, seed

    def _interval(self, statistic, *matrices) -> tuple:
        episodes = np.atleast_2d(matrices[0]).shape[1]
        return Bootstrap(episodes, np.random.default_rng(self.seed)).interval(statistic, *matrices)

    def mean(self, agent, metric) -> tuple:
        return self._interval(_mean, self.m[agent][metric])

    def difference(self, a, b, metric, times: float = 1.0) -> tuple:
        """mean(a) - times * mean(b) (a difference, not a ratio, so that mean(b) = 0 is no division by zero)."""
        return self._interval(lambda x, y: _mean(x) - times * _mean(y), self.m[a][metric], self.m[b][metric])

    def in_every_seed(self, agent, metric) -> tuple:
        """An "at times" claim: the event happens in every training seed's episodes.

        The interval is the range of the per-seed episode means (no resampling: an event seen once has
        happened), so it holds if every seed shows the event, does not hold if none does, and is
        inconclusive if it depends on the training seed.
        """
        per_seed = np.array([_mean(row[None]) for row in self.m[agent][metric]])
        return float(per_seed.mean()), float(per_seed.min()), float(per_seed.max())

    def saving(self, a, b, metric="energy_kwh") -> tuple:
        return self._interval(lambda x, y: 1.0 - _mean(x) / _mean(y), self.m[a][metric], self.m[b][metric])

    def training_return(self, a, b, metric=None) -> tuple:
        """Training return at EARLY_STEPS, a - b over training seeds (paper Fig. 3)."""
        return _difference_over_seeds(returns_at(self.logs, a, EARLY_STEPS), returns_at(self.logs, b, EARLY_STEPS))


@dataclass(frozen=True)
class Check:
    """One condition of a claim's rule, as data: what is measured, the inequality and its threshold.

    kind: a statistic of :class:`Judge` -- "mean" (of ``agent``'s ``metric``), "difference" (``agent`` -
    ``times`` x ``other``), "saving" (1 - energy of ``agent`` / energy of ``other``), "in_every_seed"
    (the range over training seeds of ``agent``'s ``metric``) or "training_return" (``agent`` - ``other``
    at EARLY_STEPS). The threshold is written here once; the rule text of RESULTS.md is built from it.
    """

    kind: str
    agent: str
    metric: str | None
    op: str
    threshold: float
    other: str | None = None
    times: float = 1.0

    def quantity(self) -> str:
        a, b = _label(self.agent), _label(self.other) if self.other else ""
        scaled = f"{self.times:g} x " if self.times != 1.0 else ""
        return {"mean": f"{a} {self.metric}",
                "difference": f"{self.metric} {a} - {scaled}{b}",
                "saving": f"energy saving of {a} vs {b}",
                "in_every_seed": f"{a} {self.metric} (range over training seeds)",
                "training_return": f"training return at {EARLY_STEPS:,} steps, {a} - {b}"}[self.kind]

    def rule(self) -> str:
        return f"{self.quantity()} {self.op} {self.threshold:g}"

    def judge(self, judge: Judge) -> Condition:
        args = (self.agent, self.other, self.metric) if self.other else (self.agent, self.metric)
        if self.kind == "difference":
            args = (self.agent, self.other, self.metric, self.times)
        return Condition(self.quantity(), *getattr(judge, self.kind)(*args), self.op, self.threshold)

    def of(self, agent: str) -> "Check":
        return dataclasses.replace(self, agent=agent)


@dataclass(frozen=True)
class ClaimSpec:
    """One claim of the paper: its id, its words, the part whose runs judge it, the agents it needs,
    and its conditions. ``alone``: the conditions describe a region that ``agents[0]`` must lie in
    and every other learned agent of the run outside (C8); otherwise every condition must hold."""

    id: str
    text: str
    part: str
    agents: tuple
    checks: tuple
    alone: bool = False
    words: str = ""          # a few words after the generated rule (where a threshold comes from)

    def rule(self, others: tuple = ()) -> str:
        rule = " and ".join(c.rule() for c in self.checks)
        if self.alone:
            rule = (f"{_label(self.agents[0])} inside ({rule}), "
                    f"{', '.join(_label(a) for a in others) or 'every other learned agent'} outside")
        return f"{rule} ({self.words})" if self.words else rule


BOX = (Check("mean", "hrl", "violation_steps", "<=", PREFERENCE["violations_max"]),
       Check("mean", "hrl", "avg_chiller_off_time_h", ">=", PREFERENCE["off_time_min_h"]),
       Check("difference", "hrl", "mean_power_kw", "<", 0.0, other="hbp"))
CLAIMS = (
    ClaimSpec("C1", f"HRL reaches a higher return than DMPO within the first {EARLY_STEPS // 1000}k steps (Fig. 3)",
              "main", ("hrl", "dmpo"), (Check("training_return", "hrl", None, ">", 0.0, other="dmpo"),),
              words="mean over training seeds"),
    ClaimSpec("C2", "DMPO cycles chillers far more often than HRL", "main", ("hrl", "dmpo"),
              (Check("difference", "dmpo", "chiller_starts", ">=", 0.0, other="hrl", times=2.0),
               Check("difference", "dmpo", "short_cycles", ">", 0.0, other="hrl"))),
    ClaimSpec("C3", "HRL alternates its chillers every few hours with n_d chillers on and keeps the temperature "
                    "inside the constraints", "main", ("hrl",),
              (Check("mean", "hrl", "handovers", ">=", 1.0), Check("mean", "hrl", "short_cycles", "<", 0.5),
               Check("mean", "hrl", "wrong_count_steps", "<=", 0.02 * EPISODE_STEPS),
               Check("mean", "hrl", "violation_steps", "<=", 0.0)),
              words="n_e != n_d on at most 2% of the steps"),
    ClaimSpec("C4", "HRL uses about 10% less energy than DMPO and 17% less than HBP (§5.4)", "main", ("hrl", "dmpo"),
              (Check("saving", "hrl", "energy_kwh", ">=", 0.05, other="dmpo"),
               Check("saving", "hrl", "energy_kwh", ">=", 0.085, other="hbp")), words="half the paper's"),
    ClaimSpec("C5", "DDPG and D4PG do not alternate: one chiller, or both, all episode", "main", ("ddpg", "d4pg"),
              tuple(Check("mean", a, "handovers", "<", 0.5) for a in ("ddpg", "d4pg"))),
    ClaimSpec("C6", "MARL at times runs zero chillers and violates the constraints", "main", ("marl",),
              tuple(Check("in_every_seed", "marl", m, ">", 0.0) for m in ("zero_chiller_steps", "violation_steps"))),
    ClaimSpec("C7", "HBP violates the constraints and cycles chillers when the temperature drops", "main", (),
              tuple(Check("in_every_seed", "hbp", m, ">", 0.0) for m in ("violation_steps", "chiller_starts"))),
    ClaimSpec("C8", "In Fig. 9 (28 days of training), HRL alone lies in the preference box", "limited", ("hrl",),
              BOX, alone=True),
)


def _where(verdict: str) -> str:
    return "inside" if verdict == HOLDS else "outside" if verdict == FAILS else "on the edge"


def judge_claim(spec: ClaimSpec, judge: Judge) -> Claim:
    """One claim on this run: "not judged" without its agents, else the three-valued verdict of its rule."""
    have = set(judge.m)
    missing = [a for a in spec.agents if a not in have]
    if not spec.alone:
        if missing:
            return Claim(spec.id, spec.text, spec.rule(), NOT_JUDGED,
                         note="not trained in this run: " + ", ".join(_label(a) for a in missing))
        conditions = [c.judge(judge) for c in spec.checks]
        note = ""
        if any(c.kind == "training_return" for c in spec.checks):
            note = ", ".join(f"{_label(a)} {np.mean(returns_at(judge.logs, a, EARLY_STEPS)):.0f}" for a in spec.agents)
        return Claim(spec.id, spec.text, spec.rule(), all_of(c.verdict for c in conditions), tuple(conditions), note)
    alone = spec.agents[0]                # C8: compared with every other learned agent trained in this run
    others = tuple(a for a in hvac_hrl.learned_agents() if a in have and a not in spec.agents)
    text = f"{spec.text} (compared with {', '.join(_label(a) for a in others) or 'no other learned agent'})"
    if missing or not others:
        why = ("not trained in this run: " + ", ".join(_label(a) for a in missing)) if missing else \
            "no other learned agent trained in this run"
        return Claim(spec.id, text, spec.rule(others), NOT_JUDGED, note=why)
    conditions, inside = [], {}
    for agent in (a for a in hvac_hrl.learned_agents() if a == alone or a in others):
        cs = [c.of(agent).judge(judge) for c in spec.checks]
        inside[agent] = all_of(c.verdict for c in cs)
        conditions += cs
    verdict = all_of([inside[alone]] + [negate(inside[a]) for a in others])
    note = "; ".join(f"{_label(a)}: {_where(v)}" for a, v in inside.items())
    return Claim(spec.id, text, spec.rule(others), verdict, tuple(conditions), note)


def judge_claims(main: dict, limited: dict, logs: dict) -> list:
    """The paper's claims (CLAIMS) on this run; ``main``/``limited`` are score matrices (see score_matrices)."""
    judges = {"main": Judge(main, logs), "limited": Judge(limited, logs)}
    return [judge_claim(spec, judges[spec.part]) for spec in CLAIMS]


# ---------------------------------------------------------------------------
# Stage 6: results.json (results only), timings.json, RESULTS.md
# ---------------------------------------------------------------------------
TABLE = (("energy_kwh", "energy kWh", "{:.0f}"), ("mean_power_kw", "mean power kW", "{:.0f}"),
         ("violation_steps", "violations", "{:.1f}"), ("violation_degree_hours", "viol. °F·h", "{:.2f}"),
         ("chiller_starts", "starts", "{:.1f}"), ("handovers", "hand-overs", "{:.1f}"),
         ("short_cycles", "short cycles", "{:.1f}"), ("avg_chiller_off_time_h", "off time h", "{:.2f}"),
         ("zero_chiller_steps", "0-chiller steps", "{:.1f}"), ("wrong_count_steps", "n_e≠n_d steps", "{:.1f}"),
         ("task_return", "task return", "{:.0f}"))
INTERVALS = (("energy_kwh", "energy kWh", "{:.0f}"), ("chiller_starts", "starts", "{:.1f}"),
             ("handovers", "hand-overs", "{:.1f}"), ("violation_steps", "violations", "{:.1f}"),
             ("task_return", "task return", "{:.0f}"))
METRIC_WORDS = {"energy_kwh": "energy", "chiller_starts": "starts", "violation_steps": "violations"}


def physical_limits(summary: dict, bounds: list, studies: dict) -> dict:
    """The references every agent is measured against: optimal energy, its lower bound, the best return."""
    best = max(studies["swap"], key=lambda row: row["task_return"])
    optimal = summary["optimal"]["energy_kwh"]["mean"]
    bound = float(np.mean(bounds))
    return {"optimal_energy_kwh": optimal, "lower_bound_kwh": bound, "bound_per_seed_kwh": bounds,
            "optimal_violation_steps": summary["optimal"]["violation_steps"]["mean"],
            "optimal_wrong_count_steps": summary["optimal"]["wrong_count_steps"]["mean"],
            "optimal_over_bound": optimal / bound, "best_scripted_return": best["task_return"],
            "best_scripted_swap_min": best["swap_every_min"], **_schedule_reference(studies, best)}


# limits["best_schedule_kind"] in words, and its short label in Fig. 11 and the cross-task table
SCHEDULE_KINDS = {"dp": "per seed the best on the simulator of a dynamic programme over hand-over times and overlaps "
                        "and of every periodic schedule of every overlap",
                  "periodic": "periodic (the DP needs two chillers and n_d = 1)"}
SCHEDULE_LABELS = {"dp": "DP", "periodic": "periodic"}


def _schedule_reference(studies: dict, best: dict) -> dict:
    """The return reference: the best schedule (DP), or the best periodic one where the DP does not apply."""
    schedule = studies.get("best_schedule")
    if schedule is None:
        return {"best_schedule_return": best["task_return"], "best_schedule_starts": best["chiller_starts"],
                "best_schedule_kind": "periodic"}
    return {"best_schedule_return": schedule["task_return"], "best_schedule_starts": schedule["chiller_starts"],
            "best_schedule_kind": "dp"}


def _fmt(fmt: str, value: float) -> str:
    return fmt.format(value) if np.isfinite(value) else "n/a"


def _row(agent: str, m: dict, limits: dict) -> str:
    cells = [_fmt(fmt, m[k]["mean"]) for k, _, fmt in TABLE]
    cells.append(f"{m['energy_kwh']['mean'] / limits['optimal_energy_kwh']:.3f}")
    cells.append(f"{m['task_return']['mean'] / limits['best_schedule_return']:.3f}")
    return f"| {_label(agent)} | " + " | ".join(cells) + " |"


def _swap_label(minutes: float) -> str:
    return "never" if minutes >= EPISODE_STEPS * STEP_MIN else f"{minutes:g} min"


def _limits_and_intervals_markdown(results: dict) -> list:
    """The physical limit, the interval table, per-seed rows and the probabilities of improvement."""
    main, limits = results["summary"]["main"], results["limits"]
    lines = ["", f"The physical limit: the energy-optimal controller uses {limits['optimal_energy_kwh']:.0f} kWh an "
              f"episode; no controller can use less than the relaxation's bound, {limits['lower_bound_kwh']:.0f} kWh "
              f"(optimal / bound = {limits['optimal_over_bound']:.3f}). The best scripted schedule (swap every "
              f"{_swap_label(limits['best_scripted_swap_min'])}) reaches a task return of "
              f"{limits['best_scripted_return']:.0f}; the best schedule (`baselines.best_schedule_return`, "
              f"{SCHEDULE_KINDS.get(limits['best_schedule_kind'], limits['best_schedule_kind'])}) reaches {limits['best_schedule_return']:.0f} with "
              f"{limits['best_schedule_starts']:.1f} starts an episode. The optimal controller's episodes have "
              f"{limits['optimal_violation_steps']:g} violation steps and {limits['optimal_wrong_count_steps']:g} "
              "steps with n_e != n_d on average (both 0 when its plan is feasible).", "",
              "## Intervals", "",
              "Mean [95% bootstrap interval over training seeds and evaluation episodes] and interquartile mean "
              "(IQM) of the seed x episode scores (Agarwal et al., 2021; `reproduce.Bootstrap` says how seeds and "
              "episodes are resampled):", "",
              "| agent | " + " | ".join(t[1] for t in INTERVALS) + " |", "|---" * (len(INTERVALS) + 1) + "|"]
    for agent in (a for a in hvac_hrl.display_order() if a in main):
        cells = [f"{fmt.format(main[agent][k]['mean'])} [{fmt.format(main[agent][k]['ci_low'])}, "
                 f"{fmt.format(main[agent][k]['ci_high'])}] · IQM {fmt.format(main[agent][k]['iqm'])}"
                 for k, _, fmt in INTERVALS]
        lines.append(f"| {_label(agent)} | " + " | ".join(cells) + " |")
    lines += ["", "Per training seed (means over the evaluation episodes):", "",
              "| agent | seed | energy kWh | starts | hand-overs | violations | task return |", "|---|---|---|---|---|---|---|"]
    for agent in (a for a in hvac_hrl.learned_agents() if a in main):
        for seed, row in enumerate(main[agent]["per_seed"]):
            lines.append(f"| {_label(agent)} | {seed} | {row['energy_kwh']:.0f} | {row['chiller_starts']:.1f} | "
                         f"{row['handovers']:.1f} | {row['violation_steps']:.1f} | {row['task_return']:.0f} |")
    lines += ["", "## Probability of improvement", "",
              "P(X < Y): the chance that a training seed of X scores lower than one of Y on the same scenario "
              "(rliable's probability of improvement; lower is better for each metric here):", "",
              "| comparison | P | 95% interval |", "|---|---|---|"]
    for row in results["improvements"]:
        lines.append(f"| P({_label(row['x'])} < {_label(row['y'])} in {METRIC_WORDS[row['metric']]}) | "
                     f"{row['p']:.2f} | [{row['ci_low']:.2f}, {row['ci_high']:.2f}] |")
    return lines


# Profiles whose budget can support a verdict; on any other (quick), or with --steps below the default
# profile's, the verdicts are a smoke test. Fewer seeds only widen or thin the intervals (the claims table
# says how to read those), so --train-seeds and --eval-seeds leave the mark alone.
RESULT_PROFILES = ("default", "paper")
SMOKE_TEST_MARK = "(smoke-test budget: this verdict means nothing)"


def smoke_test_reason(profile_name: str, profile: hvac_hrl.Profile | None = None) -> str:
    """Why a run's verdicts are a smoke test, or "" if they are not: its profile is outside RESULT_PROFILES,
    or ``profile`` (the budget it ran on) trains on fewer env steps than the default profile."""
    if profile_name not in RESULT_PROFILES:
        return f"the `{profile_name}` profile is a smoke test"
    floor = hvac_hrl.PROFILES["default"].steps
    if profile is not None and profile.steps < floor:
        return (f"this run trains on {profile.steps:,} env steps per main training, fewer than the default "
                f"profile's {floor:,}")
    return ""


def smoke_test_mark(profile_name: str, profile: hvac_hrl.Profile | None = None) -> str:
    """SMOKE_TEST_MARK, set next to every verdict of a run that smoke_test_reason gives a reason for, else ""."""
    return SMOKE_TEST_MARK if smoke_test_reason(profile_name, profile) else ""


def _claims_markdown(claims: list, profile_name: str = "default", profile: hvac_hrl.Profile | None = None) -> list:
    """The claims table: verdict, rule, and each condition's estimate with its interval.

    On a smoke-test budget (smoke_test_reason) every verdict carries SMOKE_TEST_MARK and the table a line
    that says why.
    """
    mark, reason = smoke_test_mark(profile_name, profile), smoke_test_reason(profile_name, profile)
    lines = ["", "## The paper's claims", ""]
    if mark:
        lines += [f"**{reason[0].upper() + reason[1:]}, a budget too small for any claim: every verdict below "
                  "only shows that the pipeline runs and means nothing about the paper.**", ""]
    lines += [
              "Each rule is judged on 95% intervals: **holds** if every interval clears its threshold, **does not "
              "hold** if one lies wholly on the wrong side, **inconclusive** if one straddles it "
              "(`reproduce.judge_claims`). \"At times\" claims (C6, C7) are judged on the range over training "
              "seeds: they hold if the event happens for every seed. With few training seeds a resample of the seeds "
              "takes few distinct values, so an interval is close to the range of the seed means: read a verdict "
              "that rests on the seed spread with that in mind.", "",
              "| claim | verdict | rule | measured: estimate [95% interval] |", "|---|---|---|---|"]
    for claim in claims:
        shown = claim["conditions"]
        spec = next(s for s in CLAIMS if s.id == claim["id"])
        if spec.alone:          # C8: the conditions of the agent it is about; the note says where the others lie
            own = {check.of(spec.agents[0]).quantity() for check in spec.checks}
            shown = [c for c in shown if c["quantity"] in own]
        measured = "; ".join(f"{c['quantity']} {c['estimate']:.3g} [{c['interval'][0]:.3g}, {c['interval'][1]:.3g}]"
                             for c in shown)
        measured = "; ".join(x for x in (measured, claim["note"]) if x)
        verdict = f"**{claim['verdict']}** {mark}".rstrip()
        lines.append(f"| {claim['id']}: {claim['claim']} | {verdict} | {claim['rule']} | {measured} |")
    return lines


def _reward_words(results: dict) -> str:
    """The task's reward in words: the paper's, or the fields --reward changed."""
    changes = dict(tuple(pair) for pair in results["task"].get("reward_changes", ()))
    if not changes:
        return "the paper's reward (§5.3)"
    return "reward: the paper's (§5.3) but " + ", ".join(f"{k} = {v:g}" for k, v in changes.items())


def results_markdown(results: dict, timings: dict) -> str:
    """RESULTS.md: every table of a run, from results.json and timings.json."""
    summary, limits, profile = results["summary"], results["limits"], results["profile"]
    main, limited = summary["main"], summary["limited"]
    lines = ["# Results", "",
             f"Made by `{results['command']}` on {timings['machine']}, {timings['date']}; wall time "
             f"{timings['wall_time_s']['total']:.0f} s. Plant `{results['task']['plant_name']}`, "
             f"{results['task']['chillers']} chillers, n_d = {results['task']['n_desired']}, "
             f"{_reward_words(results)}. Each learned agent "
             f"trained on {profile['steps']:,} env steps with {profile['train_seeds']} training seed(s); evaluated "
             f"on {profile['eval_seeds']} held-out scenario seeds ({EVAL_SEED_BASE}..). Means over episodes and "
             "training seeds. Energy / optimal: the energy as a multiple of the energy-optimal controller's "
             "(perfect knowledge, one hand-over); return / best schedule: the task return as a fraction of the "
             "best chiller schedule's (a dynamic programme over hand-over times and overlaps, or a periodic "
             "schedule where that is better on the simulator; `baselines.best_schedule_return`).", "",
             "| agent | " + " | ".join(t[1] for t in TABLE) + " | energy / optimal | return / best schedule |",
             "|---" * (len(TABLE) + 3) + "|"]
    lines += [_row(agent, main[agent], limits) for agent in hvac_hrl.display_order() if agent in main]
    lines += _limits_and_intervals_markdown(results)
    lines += ["", "## Limited data (28 days of training, paper §5.5, Fig. 9)", "",
              "| agent | violations | off time h | mean power kW | energy / optimal |", "|---|---|---|---|---|"]
    for agent in (a for a in hvac_hrl.display_order() if a in limited):
        m = limited[agent]
        lines.append(f"| {_label(agent)} | {m['violation_steps']['mean']:.1f} | {_fmt('{:.2f}', m['avg_chiller_off_time_h']['mean'])} "
                     f"| {m['mean_power_kw']['mean']:.0f} | {m['energy_kwh']['mean'] / limits['optimal_energy_kwh']:.3f} |")
    lines += _claims_markdown(results["claims"], results.get("profile_name", "default"),
                              hvac_hrl.Profile(**results["profile"]))
    lines += _studies_markdown(results["reward_studies"], Task(**results["task"]).reward)
    lines += ["", "## Timings", "", "Stages (s): " + ", ".join(f"{k} {v:.0f}" for k, v in timings["wall_time_s"].items()),
              "", "Mean wall time of one training, by agent and part (s, one core each):", ""]
    per = {}
    for key, seconds in timings["training_wall_time_s"].items():
        agent, part = key.rsplit("_seed", 1)[0].rsplit("_", 1)     # Run.key: <agent>_<part>_seed<S>_<hash>
        per.setdefault((agent, part), []).append(seconds)
    lines += [f"- {_label(a)} ({p}): {np.mean(v):.0f}" for (a, p), v in
              sorted(per.items(), key=lambda item: (PARTS.index(item[0][1]), hvac_hrl.learned_agents().index(item[0][0])))]
    return "\n".join(lines) + "\n"


def _studies_markdown(studies: dict, reward: sim.RewardConfig) -> list:
    """The reward studies' sections of RESULTS.md; ``reward`` is the task's (its alpha_h, its other weights)."""
    rows = studies["swap"]
    lines = ["", "## What the task reward prefers", "",
             "One chiller on, the same feedback setpoint controller, the running chiller swapped every k minutes "
             "(no learning; `baselines.scripted_swap_study`; overlap: steps both run at a swap, 0 an instant "
             "hand-over):", "",
             "| overlap | swap every | task return | balance | power | temperature | energy kWh | starts | short cycles |",
             "|---|---|---|---|---|---|---|---|---|"]
    for row in rows:
        lines.append(f"| {row.get('overlap_steps', '')} | {_swap_label(row['swap_every_min'])} | {row['task_return']:.0f} "
                     f"| {row['return_balance']:.0f} "
                     f"| {row['return_power']:.0f} | {row['return_temperature']:.0f} | {row['energy_kwh']:.0f} "
                     f"| {row['chiller_starts']:.1f} | {row['short_cycles']:.1f} |")
    best = max(rows, key=lambda row: row["task_return"])
    fast, never = rows[0], rows[-1]
    per_start = (never["return_power"] - fast["return_power"]) / max(fast["chiller_starts"] - never["chiller_starts"], 1)
    lines += ["", f"R(t) is highest when the chillers swap every {_swap_label(best['swap_every_min'])}: its balance "
              f"term (up to alpha_h = {reward.alpha_h:g} a step) outweighs the power term lost to "
              f"start-ups ({per_start:.2f} a start here)."]
    s = studies["sensitivity"]
    lines += ["", "## The reward's optimum against start-up physics and the balance weight (Fig. 10)", "",
              "The swap interval that maximises R(t) (no learning; `baselines.startup_sensitivity`, "
              f"{SENSITIVITY_SEEDS} scenario seeds):"]
    best_swap, best_return = np.asarray(s["best_swap_min"], dtype=float), np.asarray(s["best_return"], dtype=float)
    for k, lockout in enumerate(s["lockouts"]):
        best_grid, return_grid = best_swap[:, :, k], best_return[:, :, k]
        timers = (f" (start-to-start {s['lockout_s']['min_start_to_start_s'] / 60:g} min, stop-to-start "
                  f"{s['lockout_s']['min_stop_to_start_s'] / 60:g} min: shorter than a step, so it never binds)"
                  if lockout else "")
        lines += ["", f"Lockouts {'on' if lockout else 'off'}{timers}: best swap interval (return), rows start-up "
                  "energy, columns soft-load duration:", "",
                  "| start-up kWh | " + " | ".join(f"soft-load {x / 60:g} min" for x in s["soft_loads_s"]) + " |",
                  "|---" * (len(s["soft_loads_s"]) + 1) + "|"]
        for energy, bests, returns in zip(s["startup_energies_kwh"], best_grid, return_grid):
            lines.append(f"| {energy:g} | " + " | ".join(f"{_swap_label(b)} ({r:.0f})" if np.isfinite(b) else "n/a"
                                                        for b, r in zip(bests, returns)) + " |")
    lines += ["", "Balance weight alpha_h (other weights the task's), base plant:", "",
              "| alpha_h | best swap interval | return |", "|---|---|---|"]
    lines += [f"| {a:g} | {_swap_label(b)} | {r:.0f} |" for a, b, r in
              zip(s["alpha_h_values"], s["alpha_best_swap_min"], s["alpha_best_return"])]
    few = [a for a, b in zip(s["alpha_h_values"], s["alpha_best_swap_min"]) if FEW_HOURS_MIN[0] <= b <= FEW_HOURS_MIN[1]]
    lines += ["", "alpha_h values whose optimum is 'every few hours' (2-6 h): " + (", ".join(f"{a:g}" for a in few) or "none")
              + "."]
    return lines


def _versions() -> dict:
    return {"python": platform.python_version(), "numpy": np.__version__, "matplotlib": matplotlib.__version__,
            "tqdm": tqdm_module.__version__}


def _logs(runs: list, checkpoints: str, part: str = "main") -> dict:
    logs = {}
    for run in runs:
        if run.part == part:
            logs.setdefault(run.agent, []).append(read_json(os.path.join(checkpoints, run.key + "_log.json")))
    return logs


def _first_seed_evals(evals: dict, runs: list) -> dict:
    """Per agent, the evaluation of its first training seed's main run (for the per-episode figures)."""
    named = {name: evals[name] for name in hvac_hrl.fixed_agents()}
    for run in sorted((r for r in runs if r.part == "main"), key=lambda r: -r.seed):
        named[run.agent] = evals[run.key]
    return named


# ---------------------------------------------------------------------------
# The command line
# ---------------------------------------------------------------------------
def _parser() -> argparse.ArgumentParser:
    profiles = ", ".join(f"{name} ({p.steps:,} steps, {p.train_seeds} training seeds)"
                         for name, p in hvac_hrl.PROFILES.items())
    parser = argparse.ArgumentParser(
        description="Reproduce every figure of Wong et al. (2022), 'Optimizing Industrial HVAC Systems with "
                    "Hierarchical Reinforcement Learning', and a table of its claims judged on intervals, on our "
                    "simulator.",
        epilog="Default profile: 19-26 minutes on 2 cores as measured on two machines (1,154-1,546 s), about 450 "
               "core-seconds per training seed of every agent and part; before training the run prints how many "
               "trainings it will run and its estimate of the time. Rerunning with the same --out retrains nothing "
               "already trained; Ctrl-C stops cleanly and the same command resumes.")
    parser.add_argument("--profile", choices=sorted(hvac_hrl.PROFILES), default=None,
                        help=f"the budget: {profiles} (default: default; the configs are hvac_hrl.PROFILES)")
    parser.add_argument("--quick", action="store_true",
                        help="short for --profile quick: the same pipeline on a tiny budget (about a minute); "
                             "checks that everything runs, its numbers mean nothing")
    parser.add_argument("--plant", choices=sim.PLANT_PRESETS, default="paper",
                        help="the plant's start-up physics, a sim.plant_preset: paper (today's calibration, rapid "
                             "cycling possible as in the paper's Fig. 5) or realistic (pre-start, soft-loading and "
                             "anti-recycle timers from manufacturers' manuals) (default: paper)")
    parser.add_argument("--chillers", type=int, default=Task.chillers,
                        help=f"chillers in the plant, 1..6 (default {Task.chillers}, paper §5.2)")
    parser.add_argument("--n-desired", type=int, default=Task.n_desired,
                        help=f"n_d, chillers that should run at all times, 0..--chillers (default {Task.n_desired})")
    parser.add_argument("--reward", action="append", default=[], metavar="KEY=VALUE",
                        help="change a weight or constant of the task reward, a sim.RewardConfig field "
                             f"({', '.join(hvac_hrl.REWARD_FIELDS)}), e.g. --reward alpha_h=10; repeatable. The reward "
                             "is part of the task: in every cache key, results.json, RESULTS.md and the default "
                             "--out (default: the paper's, §5.3)")
    parser.add_argument("--out", default=None,
                        help="output folder for figures, results.json, timings.json, RESULTS.md, checkpoints/ and "
                             "eval/ (default: results/ for the paper's plant and task, results_<plant>[_<n>ch_nd<k>]/ "
                             "otherwise)")
    parser.add_argument("--agents", default=",".join(hvac_hrl.learned_agents()),
                        help=f"comma-separated learned agents to train and evaluate, from {', '.join(hvac_hrl.learned_agents())} "
                             "(default: all); claims about missing agents are 'not judged'")
    parser.add_argument("--eval-seeds", type=int, default=None,
                        help=f"evaluation episodes per agent, scenario seeds {EVAL_SEED_BASE:,}.. (default: the profile's)")
    parser.add_argument("--steps", type=int, default=None,
                        help="env steps (5-minute building-steps) per main training, the same for every agent, "
                             f"at most {MAX_STEPS:,} (100 x the paper's 1M-step budget, ~14 h of one core per "
                             "training: more is a typo, not a plan) (default: the profile's); below the default "
                             "profile's, every verdict is marked as a smoke test")
    parser.add_argument("--train-seeds", type=int, default=None,
                        help="training seeds per learned agent, for the intervals and Fig. 3's bands "
                             "(default: the profile's)")
    parser.add_argument("--jobs", type=int, default=2,
                        help="trainings run in parallel processes, one core each (default 2)")
    parser.add_argument("--only", default=None,
                        help=f"comma-separated figures to redraw ({', '.join(FIGURES)}) from the saved results and "
                             "checkpoints in --out, without training or evaluating; takes no other flag but --out")
    parser.add_argument("--print-jobs", action="store_true",
                        help="print one shell command per training of this profile and task, and exit: run the "
                             "lines anywhere that shares --out (a SLURM array, GNU parallel), then run this command "
                             "without --print-jobs to evaluate and plot")
    parser.add_argument("--train-run", default=None, metavar="NAME",
                        help="train only the training of this name (a line of --print-jobs) into --out, and exit")
    return parser


def _refuse_with_only(parser, args):
    """--only redraws what results.json describes: any flag that would change that is an error."""
    given = [flag for flag, value in (("--profile", args.profile), ("--quick", args.quick or None),
                                      ("--plant", None if args.plant == "paper" else args.plant),
                                      ("--chillers", None if args.chillers == Task.chillers else 1),
                                      ("--n-desired", None if args.n_desired == Task.n_desired else 1),
                                      ("--agents", None if args.agents == hvac_hrl.learned_agents() else 1),
                                      ("--reward", args.reward or None),
                                      ("--eval-seeds", args.eval_seeds), ("--steps", args.steps),
                                      ("--train-seeds", args.train_seeds), ("--print-jobs", args.print_jobs or None),
                                      ("--train-run", args.train_run)) if value is not None]
    if given:
        parser.error(f"--only redraws from the saved results in --out and takes no {', '.join(given)}")
    wanted = [f.strip() for f in args.only.split(",") if f.strip()]
    if not wanted or set(wanted) - set(FIGURES):
        parser.error(f"--only takes figure names from {', '.join(FIGURES)}, got {args.only!r}")
    return wanted


def parse_args(argv=None):
    """The command line, checked: every bad value is refused with the flag's name and allowed range."""
    parser = _parser()
    args = parser.parse_args(argv)
    for name in ("eval_seeds", "steps", "train_seeds", "jobs"):
        value = getattr(args, name)
        if value is not None and value < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1, got {value}")
    if args.quick and args.profile not in (None, "quick"):
        parser.error(f"--quick is --profile quick; it cannot be combined with --profile {args.profile}")
    if not 1 <= args.chillers <= 6:
        parser.error(f"--chillers must be in 1..6, got {args.chillers}")
    if not 0 <= args.n_desired <= args.chillers:
        parser.error(f"--n-desired must be in 0..{args.chillers} (--chillers), got {args.n_desired}")
    agents_ = [a.strip() for a in args.agents.split(",")]
    if not all(agents_) or set(agents_) - set(hvac_hrl.learned_agents()):
        parser.error(f"--agents takes names from {', '.join(hvac_hrl.learned_agents())}, got {args.agents!r}")
    args.agents = tuple(a for a in hvac_hrl.learned_agents() if a in agents_)
    if args.steps is not None and args.steps > MAX_STEPS:
        parser.error(f"--steps must be <= {MAX_STEPS:,} (100 x the paper's 1M-step budget), got {args.steps:,}")
    if args.print_jobs and args.train_run is not None:
        parser.error("--print-jobs lists the trainings and --train-run runs one of them: give one, not both")
    if args.only is not None:
        args.only = _refuse_with_only(parser, args)
    args.profile = "quick" if args.quick else args.profile or "default"
    try:
        changes = hvac_hrl.reward_overrides(args.reward, args.n_desired)
    except ValueError as error:
        parser.error(str(error))
    args.task = Task(args.plant, args.chillers, args.n_desired, tuple(changes.items()))
    args.out = args.out if args.out is not None else args.task.default_out()
    return args


def profile_of(args) -> hvac_hrl.Profile:
    """The named profile with the budget flags (--steps, --train-seeds, --eval-seeds) applied."""
    overrides = {k: getattr(args, k) for k in ("steps", "train_seeds", "eval_seeds") if getattr(args, k) is not None}
    return dataclasses.replace(hvac_hrl.PROFILES[args.profile], **overrides)


def _eval_seeds(profile: hvac_hrl.Profile) -> list:
    return list(range(EVAL_SEED_BASE, EVAL_SEED_BASE + profile.eval_seeds))


def print_jobs(args):
    """One shell line per training: each trains exactly the run this profile and task would key."""
    out = os.path.abspath(args.out)
    # this interpreter's absolute path, not "python": a batch node or ssh shell has no virtual env activated
    command = ["OPENBLAS_NUM_THREADS=1", os.path.abspath(sys.executable), os.path.abspath(__file__),
               "--profile", args.profile]
    command += [x for k in ("steps", "train_seeds") if getattr(args, k) is not None
                for x in (f"--{k.replace('_', '-')}", str(getattr(args, k)))]
    command += args.task.flags() + ["--out", out]
    for run in plan_runs(profile_of(args), args.task, args.agents):
        print(" ".join(shlex.quote(x) for x in command + ["--train-run", run.key]))


def _print_to_a_pipe(printer, args):
    """``printer(args)``, quiet if the reader of stdout stops early (``--print-jobs | head -1``).

    As the Python docs advise (signal module, "Note on SIGPIPE"): on BrokenPipeError point stdout at
    devnull, so that the interpreter's last flush cannot fail again, and exit with 1 without a traceback.
    """
    try:
        printer(args)
        sys.stdout.flush()           # inside the try: a pipe closed early fails here, not at exit
    except BrokenPipeError:
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        sys.exit(1)


def train_named_run(args):
    runs = {r.key: r for r in plan_runs(profile_of(args), args.task, args.agents)}
    if args.train_run not in runs:
        sys.exit(f"error: --train-run: no training of this profile and task is named {args.train_run!r}; "
                 f"--print-jobs with the same flags lists them")
    train_one(runs[args.train_run], os.path.join(args.out, "checkpoints"))


def redraw(args):
    """--only: redraw figures from the saved results.json, evaluations and logs in --out."""
    path = os.path.join(args.out, "results.json")
    if not os.path.exists(path):
        sys.exit(f"--only redraws from {path}, which does not exist yet: run without --only first")
    results = read_json(path)
    task, profile = Task(**results["task"]), hvac_hrl.Profile(**results["profile"])
    runs = plan_runs(profile, task, tuple(results["agents"]))
    checkpoints = os.path.join(args.out, "checkpoints")
    missing = [r.key for r in runs if not os.path.exists(os.path.join(checkpoints, r.key + "_log.json"))]
    if missing:
        sys.exit(f"--only: saved training logs are missing ({missing[0]}, ...): run without --only first")
    evals = evaluate_all(runs, task, checkpoints, os.path.join(args.out, "eval"), results["eval_seeds"], load_only=True)
    paths = draw_figures(args.only, args.out, FigureInputs(task, results, _logs(runs, checkpoints), evals, tuple(runs), args.out))
    print("redrew " + ", ".join(paths))


def build_results(args, argv, profile, runs, eval_seeds, evals, bounds, studies, logs) -> dict:
    """Everything results.json holds: results only, so the same command gives the same bytes."""
    matrices = {part: score_matrices(evals, runs, part) for part in PARTS}
    summary = {part: summarise(matrices[part]) for part in PARTS}
    claims = judge_claims(matrices["main"], matrices["limited"], logs)
    return {"command": " ".join(["python reproduce.py"] + list(sys.argv[1:] if argv is None else argv)),
            "profile_name": args.profile, "profile": dataclasses.asdict(profile),
            "task": dataclasses.asdict(args.task), "agents": list(args.agents), "eval_seeds": eval_seeds,
            "code": dict(LOADED_CODE),
            "sim": args.task.configs(), "configs": {r.key: r.config for r in runs},
            "reward": dataclasses.asdict(args.task.reward), "reward_changes": dict(args.task.reward_changes),
            "best_scripted_swap_min": max(studies["swap"], key=lambda row: row["task_return"])["swap_every_min"],
            "summary": summary, "limits": physical_limits(summary["main"], bounds, studies),
            "improvements": improvement_table(matrices["main"]), "return_improvements":
                return_improvements(matrices["main"]), "reward_studies": studies,
            "claims": [c.as_dict() for c in claims]}


def run_pipeline(args, argv):
    """Stages 1-6 (see the module docstring)."""
    start = time.perf_counter()
    out, profile = args.out, profile_of(args)
    checkpoints, eval_folder = os.path.join(out, "checkpoints"), os.path.join(out, "eval")
    removed = remove_stale_tmp(out, checkpoints, eval_folder)
    if removed:
        print(f"removed {removed} temporary file(s) an interrupted run left in {out}")
    runs, eval_seeds, wall = plan_runs(profile, args.task, args.agents), _eval_seeds(profile), {}

    def stage(name, work):
        begin = time.perf_counter()
        value = work()
        wall[name] = time.perf_counter() - begin
        return value
    trained = stage("train", lambda: train_all(runs, checkpoints, args.jobs))
    evals = stage("evaluate", lambda: evaluate_all(runs, args.task, checkpoints, eval_folder, eval_seeds))
    grid = "quick" if args.profile == "quick" else "full"
    saved = {"seeds": eval_seeds, "sim": args.task.configs(), "code": LOADED_CODE["studies"]}   # stage 3's key
    bounds = stage("bounds", lambda: cached_json(eval_folder, "bounds", saved,
                                                 lambda: energy_bounds(eval_seeds, args.task)))
    studies = stage("reward studies", lambda: cached_json(eval_folder, "reward_studies", dict(saved, grid=grid),
                                                          lambda: reward_studies(eval_seeds, args.task, grid)))
    logs = _logs(runs, checkpoints)
    results = stage("statistics", lambda: build_results(args, argv, profile, runs, eval_seeds, evals, bounds,
                                                         studies, logs))
    paths = stage("figures", lambda: draw_figures(list(FIGURES), out, FigureInputs(args.task, results, logs, evals,
                                                                                  tuple(runs), out)))
    wall["total"] = time.perf_counter() - start
    timings = {"date": time.strftime("%Y-%m-%d"), "machine": f"{platform.machine()}, {os.cpu_count()} cores, "
               f"{platform.system()}", "versions": _versions(), "wall_time_s": wall, "trained_this_run": trained,
               "training_wall_time_s": {r.key: read_json(os.path.join(checkpoints, r.key + "_log.json"))[
                   "wall_time_s"] for r in runs}}
    write_json(os.path.join(out, "results.json"), results)
    write_json(os.path.join(out, "timings.json"), timings)
    write_text(os.path.join(out, "RESULTS.md"), results_markdown(results, timings))
    write_text(os.path.join(out, "TASKS.md"), tasks_markdown(sibling_tasks(out, results)))
    print(f"\ndone in {wall['total']:.0f} s (" + ", ".join(f"{k} {v:.0f} s" for k, v in wall.items() if k != "total")
          + ")")
    print(f"figures: {os.path.dirname(paths[0])}/fig1..fig11_*.png; tables and claims: {out}/RESULTS.md "
          f"(across tasks: {out}/TASKS.md); "
          f"numbers: {out}/results.json")
    mark, reason = smoke_test_mark(args.profile, profile), smoke_test_reason(args.profile, profile)
    if mark:
        print(f"{reason.replace('`', '')}, a smoke-test budget: the verdicts show that the pipeline runs, nothing more")
    for claim in results["claims"]:
        print(f"  {claim['id']} {claim['verdict']:<14} " + (f"{mark} " if mark else "") + claim["note"])


def main(argv=None):
    args = parse_args(argv)
    interrupted = False
    try:
        if args.only:
            return redraw(args)
        if args.print_jobs:
            return _print_to_a_pipe(print_jobs, args)
        check_out(args.out)
        if args.train_run:
            return train_named_run(args)
        return run_pipeline(args, argv)
    except KeyboardInterrupt:
        interrupted = True
    if interrupted:
        # Outside the except block the traceback is gone, so the stopped pool and its queues are collected
        # now and release their semaphores (otherwise multiprocessing warns of "leaked semaphore objects").
        gc.collect()
        print("\ninterrupted; rerun the same command to resume", file=sys.stderr)
        sys.exit(130)


if __name__ == "__main__":
    main()
