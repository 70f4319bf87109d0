"""Regenerate every figure of Wong et al. (2022, arXiv:2209.08112) and a results table whose verdicts
survive noise.

    python reproduce.py                           # the default profile (README: how long, on which machine)
    python reproduce.py --quick                   # = --profile quick: the same pipeline in about a minute
    python reproduce.py --plant realistic         # the whole reproduction on the realistic start-up plant
    python reproduce.py --plant realistic --reward alpha_h=10   # ... with another balance weight
    python reproduce.py --profile paper --agents hrl,dmpo   # the paper's 1M-step budget, two agents, each
                                                  # saved at 100k..700k on its way: budget curves, Figs. 14-15
    python reproduce.py --validation              # evaluate on the validation scenarios (choosing settings)
    python reproduce.py --agents ablation         # the variants of the HRL diagnosis (registry.py)
    python reproduce.py --controller mymodule:make   # your own controller beside ours, same seeds and claims
    python reproduce.py --print-jobs              # one shell line per training, for a cluster scheduler
    python reproduce.py --only fig5,fig9          # redraw from saved results, no training

This file is the pipeline; what it runs lives beside it: the agents, their budgets and the names of
their trainings (registry.py: REGISTRY, the diagnosis's variants included), their training (hvac_hrl.py),
the controllers that do not learn and every metric
(baselines.py), the statistics and the claims (claims.py: CLAIMS), the figures (figures.py: FIGURES),
the reports (reports.py: RESULTS.md, TASKS.md) and the shape of results.json, every field once
(results_json.py: Results, which the figures and reports read). What main() does, in the order this file
defines it:
    (1) plan and train: every learned agent of the registry's main group (or those --agents names) on the
        same env-step budget, and the limited-data agents of §5.5 (28 simulated days), each for several
        training seeds; in parallel processes, resumable; a profile's snapshot steps (Profile.snapshots)
        saved by each main training on its way, each the training of that many steps;
    (2) evaluate each (the snapshots too: the budget curve), the fixed agents (HBP, the energy-optimal
        controller) and any --controller on held-out scenario seeds (with --validation, the validation
        seeds, not for reporting); the energy lower bound of each seed;
    (3) reward studies, no learning: scripted swap schedules, the best chiller schedule and the upper bound
        on any controller's return (optimum.best_schedule_return, return_upper_bound), and the sensitivity
        of the scripted optimum to start-up physics and to the balance weight (Fig. 10);
    (4) statistics (claims.py): means, interquartile means and stratified bootstrap intervals over training
        seeds and evaluation episodes; probabilities of improvement;
    (5) the paper's claims, each judged by a rule on an interval; results.json (results only: the same
        command gives the same bytes; strict JSON), timings.json, RESULTS.md and TASKS.md (reports.py);
    (6) every figure of figures.FIGURES, Fig. 11 across the tasks run in sibling folders (results*/).

Every file a run reads back carries the key it was written for and a checksum (files.py): trainings in
OUT/checkpoints/ under registry.training_key, evaluations, energy bounds and reward studies in OUT/eval/
under a hash of the task, the evaluation seeds and the code that computes them. A rerun computes only what
is new; a file of another key, edited, or of the wrong structure is reported in one line and recomputed.
results.json too carries a key and a checksum (RESULTS_KEY): --only refuses one that does not match, and a
sibling folder's is skipped with one line. A checksum catches damage and a number edited by hand, not a
forgery: the checksum functions are public, and whoever edits a file and writes its checksum again is not
detected (the structure checks then keep the forged file from breaking a run, nothing more). Every file is
written to a temporary name and renamed.

A --controller's module is imported and run only in a process of its own (in_own_process), never in this
one; --only draws its saved evaluation and imports nothing a results.json names.
"""
from __future__ import annotations

# Run as a script: one BLAS thread in this process too, before NumPy is imported (OpenBLAS reads it then),
# so that a --train-run line typed without the OPENBLAS_NUM_THREADS=1 that --print-jobs writes trains as the
# workers do: at 2 threads float32 products of the critic's size give other bits (docs/CROSS_CPU.md). A value
# the shell sets is kept.
if __name__ == "__main__":
    import os as _os
    _os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import dataclasses
import gc
import glob
import inspect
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
from dataclasses import dataclass

import matplotlib
import numpy as np
import tqdm as tqdm_module
from tqdm import tqdm

import agents
import baselines
import checks
import claims
import figures
import files
import hvac_hrl
import optimum
import registry
import reports
import results_json
import sim

PARTS = registry.PARTS                       # limited: the 28-day agents of paper §5.5
EVAL_SEED_BASE = hvac_hrl.EVAL_SEED_BASE     # evaluation scenarios are seeds 10,000.. ;
                                             # training draws its own
# Validation scenarios (--validation): seeds 20,000.., on which settings are chosen (issue 34's best shot).
# No reported table may use them: what is chosen on a seed is not then measured on it. A validation run
# writes into its own folder (validation*/, never a results*/ folder) and its results.json and RESULTS.md
# say "validation scenarios, not for reporting"; its cached evaluations, bounds and studies are keyed by
# their seeds, so none is shared with an evaluation run.
VALIDATION_SEED_BASE = 20_000
VALIDATION_WORDS = reports.VALIDATION_WORDS
EPISODE_STEPS = registry.EPISODE_STEPS                       # 144 five-minute steps (paper §5.2: 12 hours)
EVALUATION_CODE = registry.TRAINING_CODE + ("baselines.py",)   # what determines an evaluation
STUDIES_CODE = ("sim.py", "baselines.py", "optimum.py")   # ... and the bounds and reward studies, with
                                                             # this file's two study functions (studies_code)
MAX_STEPS = registry.MAX_STEPS                               # --steps: at most 100 x the paper's 1M steps
MAX_JOBS = 256               # --jobs: trainings side by side, one core each: a typo guard
# What this program writes into --out (and its two folders): a folder holding anything else is refused.
OUT_FILES = ("results.json", "timings.json", "RESULTS.md", "TASKS.md", "fig*.png", "checkpoints", "eval")
CACHE_FILES = ("*.npz", "*_log.json", "*.json")
# Null in results.json means "none", not an undefined number, under these keys: a profile's limited_steps
# (None: the main part's steps), the interval of a claim that was not judged, the reward studies'
# best_schedule (None: the DP does not apply to the task), the return upper bound and its ratio (None: the
# task has none: Limits) and a claim-free controller's place. Every other null reads as NaN.
NULL_MEANS_NONE = ("limited_steps", "interval", "best_schedule", "upper_bound", "return_upper_bound",
                   "best_over_bound", "hla")


def read_json(path: str):
    """A results.json or timings.json this program wrote (null back as NaN for a number, see
    NULL_MEANS_NONE)."""
    return files.read_json(path, NULL_MEANS_NONE)


# results.json is written with this key and a checksum (files.write_keyed_json), and read back (--only, a
# sibling's Fig. 11 and TASKS.md) only if both match and it has the structure check_results asks for. The
# checksum catches damage and a number edited by hand; not a forgery: whoever edits the file and writes its
# checksum again (files.json_checksum is public) is not detected, and the structure check then only keeps the
# edit from breaking this run.
RESULTS_KEY = "hvac-hrl results.json"


def write_results(path: str, results: results_json.Results):
    """results.json: ``results`` (results_json.Results.to_json) with RESULTS_KEY and its checksum, strict
    JSON, atomically."""
    files.write_keyed_json(path, RESULTS_KEY, results.to_json())


def read_results(path: str) -> results_json.Results:
    """A results.json this program wrote, checked (its key, checksum and check_results), null back as NaN
    but under NULL_MEANS_NONE. Raises files.StaleFile saying what is wrong, for any file (too deep, a
    5,000-digit number, not JSON, not ours)."""
    try:
        content = files.read_keyed_json(path, RESULTS_KEY, check_results, NULL_MEANS_NONE)
    except files.StaleFile:
        raise
    except (RecursionError, ValueError, OSError, MemoryError) as error:
        raise files.StaleFile(f"unreadable ({type(error).__name__}: {error})") from None
    return results_json.Results.from_json(content)


def check_results(content: dict):
    """ValueError (or KeyError, TypeError) unless ``content`` (a results.json's) has the structure
    results_json.check asks for, and what this pipeline owns: its task (a Task), evaluation seeds of the kind
    its ``validation`` says (VALIDATION_SEED_BASE..: validation scenarios), and a record of each training that
    diverged (check_diverged)."""
    results_json.check(content)
    Task(**content["task"])
    seeds, validation = content["eval_seeds"], content["validation"]
    validating = [VALIDATION_SEED_BASE <= x < VALIDATION_SEED_BASE + registry.MAX_EVAL_SEEDS for x in seeds]
    checks.check(all(validating) if validation else not any(validating),
                 f"eval_seeds of a {'validation' if validation else 'reported'} run must "
                 f"{'' if validation else 'not '}be validation seeds ({VALIDATION_SEED_BASE:,}.."
                 f"{VALIDATION_SEED_BASE + registry.MAX_EVAL_SEEDS - 1:,})")
    for record in content["diverged"]:
        check_diverged(record)


# ---------------------------------------------------------------------------
# The task, the trainings, and the names they are saved under
# ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Task:
    """The plant and task every agent trains and is evaluated on (--plant, --chillers, --n-desired,
    --reward)."""

    plant_name: str = "paper"    # a sim.plant_preset name
    chillers: int = 2            # paper §5.2: two chillers
    n_desired: int = 1           # paper §5.2: n_d = 1
    reward_changes: tuple = ()   # ((RewardConfig field, value), ...) from --reward;
                                 # () is the paper's reward (§5.3)

    def __post_init__(self):
        """Check the reward changes and hold the task's RewardConfig (``reward``), built once; keep the
        changes in canonical order (sim.REWARD_FIELDS), as floats, without those equal to the paper's value,
        so that equal rewards give equal tasks and names."""
        changes = dict(tuple(pair) for pair in self.reward_changes)
        for name, value in changes.items():
            checks.check(name in sim.REWARD_FIELDS, f"Task.reward_changes: unknown RewardConfig field "
                         f"{name!r}; the fields are {', '.join(sim.REWARD_FIELDS)}")
            checks.check(isinstance(value, (int, float, np.integer, np.floating))
                         and not isinstance(value, (bool, np.bool_)),
                         f"Task.reward_changes: RewardConfig.{name} must be a number, got {value!r}")
        ordered = tuple((k, float(changes[k])) for k in sim.REWARD_FIELDS if k in changes
                        and float(changes[k]) != getattr(sim.RewardConfig, k))
        object.__setattr__(self, "reward_changes", ordered)
        # not a field (so not in the task's equality, asdict or results.json): what the fields make.
        # RewardConfig's own range checks name the field (NaN, a negative weight, n_desired)
        object.__setattr__(self, "_reward", sim.RewardConfig(n_desired=self.n_desired, **dict(ordered)))

    @property
    def plant(self) -> sim.PlantConfig:
        return dataclasses.replace(sim.plant_preset(self.plant_name), n_chillers=self.chillers)

    @property
    def scenario(self) -> sim.ScenarioConfig:
        return sim.ScenarioConfig()

    @property
    def reward(self) -> sim.RewardConfig:
        """The task's reward: the paper's (§5.3) with n_desired and the reward changes."""
        return self._reward

    def configs(self) -> dict:
        return {"plant": self.plant, "scenario": self.scenario, "reward": self.reward}

    def flags(self) -> list:
        """The command-line flags that select this task (none for the paper's)."""
        out = [] if self.plant_name == "paper" else ["--plant", self.plant_name]
        out += [] if self.chillers == Task.chillers else ["--chillers", str(self.chillers)]
        out += [] if self.n_desired == Task.n_desired else ["--n-desired", str(self.n_desired)]
        return out + [x for k, v in self.reward_changes for x in ("--reward", f"{k}={float(v)!r}")]

    def reward_label(self) -> str:
        """The reward's changed fields, compactly (``alpha_h10``, ``alpha_h10_lambda_h3``; "" for the
        paper's)."""
        return "_".join(f"{k}{hvac_hrl.number_label(v)}" for k, v in self.reward_changes)

    def default_out(self) -> str:
        """results/ for the paper's task, results_<plant>[_<n>ch_nd<k>][_<reward changes>]/ for the others
        (e.g. results_realistic_alpha_h10/), so they never mix."""
        suffix = [] if self.plant_name == "paper" else [self.plant_name]
        if (self.chillers, self.n_desired) != (Task.chillers, Task.n_desired):
            suffix.append(f"{self.chillers}ch_nd{self.n_desired}")
        suffix += [self.reward_label()] if self.reward_changes else []
        return "_".join(["results"] + suffix)

    @property
    def name(self) -> str:
        """A short name: "paper" for the paper's task, else its default folder's suffix
        (realistic_alpha_h10)."""
        return "paper" if self == Task() else self.default_out()[len("results_"):]


def studies_code() -> str:
    """The hash of what the bounds and reward studies run: STUDIES_CODE's files and the two functions of this
    file that call them (so editing a figure or a report recomputes no study)."""
    source = "".join(inspect.getsource(f) for f in (energy_bounds, reward_studies)) + repr(SENSITIVITY_GRIDS)
    return files.digest([files.code_hash(STUDIES_CODE), files.code_hash_of_text(source)])


@dataclass(frozen=True)
class Run:
    """One training: an agent, a part ("main" or "limited"), a seed, its budget, config and task, the hash of
    the training code it was planned with, and the name it is saved under (registry.training_key), carried
    along so that every process names it alike."""

    agent: str
    part: str
    seed: int
    steps: int
    config: hvac_hrl.AgentConfig
    task: Task
    code: str
    key: str
    spec: registry.AgentSpec | None = None   # the agent's registry entry, for a worker process that lacks it
    snapshots: tuple = ()    # ((S, key of the S-step training), ...): saved on the way (Profile.snapshots)


def plan_runs(profile: registry.Profile, task: Task = Task(), learned=None) -> list:
    """Every training of a profile: each learned agent (default: the registry's main group), part and seed.
    A main training carries its snapshots (``Run.snapshots``): the profile's snapshot steps that train fewer
    rounds than it does, each named as the training of that many steps (registry.training_key), so a
    snapshot saved by a longer training and that training trained alone are one file."""
    runs, code = [], LOADED_CODE["training"]
    learned = registry.learned_agents("main") if learned is None else learned
    for part in PARTS:
        for agent in learned:
            config, steps = hvac_hrl.training_config(agent, profile, part)
            shorter = [s for s in profile.snapshots if part == "main"
                       and _trained_steps(s, config) < _trained_steps(steps, config)]
            for seed in range(profile.train_seeds):
                key = {s: registry.training_key(agent, part, seed, s, config, task.configs(), code)
                       for s in (steps, *shorter)}
                runs.append(Run(agent, part, seed, steps, config, task, code, key[steps],
                                registry.spec(agent), tuple((s, key[s]) for s in shorter)))
    return runs


def snapshot_runs(runs: list) -> list:
    """The trainings the snapshots of ``runs`` are (Run.snapshots), as runs of their own steps: what a run
    evaluates for its budget curve, and trains alone if its longer training is saved but a snapshot is not."""
    return [dataclasses.replace(run, steps=steps, key=key, snapshots=()) for run in runs
            for steps, key in run.snapshots]


# ---------------------------------------------------------------------------
# Files read back: each under its key, checked on read, recomputed with a warning when it does not fit
# ---------------------------------------------------------------------------
def _warn_stale(path: str, error: Exception, what: str):
    print(f"warning: {what} {path} cannot be used ({error}); recomputing it")


def _refuse_folder_at(path: str):
    """Stop before any work if a folder sits where this run must write a file (never removed: not ours)."""
    if os.path.isdir(path):
        sys.exit(f"error: {path} is a folder where this run writes a file; move or rename it and run again")


def cached_json(folder: str, name: str, payload: dict, compute, check=None):
    """``compute()`` (a dict), saved in ``folder`` under a name and key made from ``payload`` and read back,
    so that a rerun reads the saved value and gets it in the same form as the run that computed it. A saved
    file of another key, edited since (its checksum) or failing ``check`` is reported and recomputed."""
    key = files.digest(payload)
    path = os.path.join(folder, f"{name}_{key}.json")
    _refuse_folder_at(path)
    if os.path.exists(path):
        try:
            return files.read_keyed_json(path, key, check, NULL_MEANS_NONE)
        except files.StaleFile as error:
            _warn_stale(path, error, "saved study")
    files.write_keyed_json(path, key, compute())
    return files.read_keyed_json(path, key, check, NULL_MEANS_NONE)


def check_out(out: str, force: bool = False):
    """Fail at once, before any work, if ``out`` or its two subfolders cannot hold the results, hold files
    this program did not write (unless ``force``), or hold a folder where a result file goes."""
    for folder, ours in ((out, OUT_FILES), (os.path.join(out, "checkpoints"), CACHE_FILES),
                         (os.path.join(out, "eval"), CACHE_FILES)):
        problem = files.out_folder_problem(folder, "--out" if folder == out else "--out's folder", ours,
                                           force)
        if problem:
            sys.exit(f"error: {problem}")


# ---------------------------------------------------------------------------
# Stage 1: training (in parallel processes, resumable; how Ctrl-C and SIGTERM stop them: files.py, "Stops",
# so that an interrupted run stops with one line and resumes).
# ---------------------------------------------------------------------------
def _init_worker(parent_pid: int):
    """A training process: Ctrl-C is the main process's to handle, it ends when the main process does
    (files.init_child), and tqdm gets a thread lock.

    Training makes a (disabled) tqdm bar, and tqdm's default lock is a multiprocessing semaphore; a worker
    stopped by Ctrl-C could not release it, and Python would warn of a "leaked semaphore" at exit.
    """
    files.init_child(parent_pid)
    tqdm.set_lock(threading.RLock())


def _train_worker(run: Run, folder: str, progress) -> tuple:
    """Train one run in a worker process and save it; ``progress.put(n)`` after every round of episodes.
    Returns (its key, the seconds it trained, None), or for a training whose learner diverged
    (agents.NonFiniteError) (its key, the seconds until then, the error's text), its record saved
    (save_diverged) in place of a checkpoint."""
    agents.use_fast_allocator()
    # a spawned process knows only the agents registered on import
    registry.REGISTRY.setdefault(run.agent, run.spec)
    round_steps = run.config.num_envs * EPISODE_STEPS    # one round of episodes
    snapshots = dict(run.snapshots)          # each saved as it is reached, unless saved already
    saver = hvac_hrl.snapshot_saver(folder, snapshots) if snapshots else None
    reached, start = [0], time.perf_counter()            # env steps of the rounds done

    def on_episode(done: int):
        reached[0] = done
        progress.put(round_steps)
    try:
        controller, log = hvac_hrl.train(run.agent, run.steps, run.seed, run.config, progress=False,
                                         on_episode=on_episode, snapshots=tuple(snapshots), on_snapshot=saver,
                                         **run.task.configs())
    except agents.NonFiniteError as error:
        seconds = time.perf_counter() - start
        save_diverged(run, folder, reached[0], seconds, str(error))
        return run.key, seconds, str(error)
    hvac_hrl.save_training(controller, log, folder, run.key)      # atomic; the checkpoint marks the run done
    return run.key, log["wall_time_s"], None


# ---------------------------------------------------------------------------
# A training whose learner diverges (agents.NonFiniteError: a loss, statistic or weight became NaN or
# infinite) is a result, not a crash: its record is saved beside the checkpoints under the training's key,
# so that no run trains it again, and every run reports it (Results.diverged, RESULTS.md). Its snapshots
# saved before it diverged stay points of the budget curves; every table and claim at its full budget is
# over the seeds that finished.
# ---------------------------------------------------------------------------
def diverged_file(folder: str, key: str) -> str:
    """Where the record of the diverged training ``key`` is saved: ``<key>_diverged.json`` beside its
    would-be checkpoint (registry.training_files)."""
    return os.path.join(folder, key + "_diverged.json")


DIVERGED_FIELDS = ("agent", "part", "seed", "steps", "env_steps_done", "wall_time_s", "error")


def check_diverged(record: dict):
    """ValueError unless ``record`` is a diverged training's record (save_diverged)."""
    checks.check(set(record) == set(DIVERGED_FIELDS), f"a diverged training's record has {DIVERGED_FIELDS}")
    checks.check(isinstance(record["agent"], str) and record["part"] in PARTS
                 and isinstance(record["error"], str), "agent, part and error must be text")
    for name in ("seed", "steps", "env_steps_done"):
        checks.check_integer(name, record[name], 0, MAX_STEPS)
    checks.check_number("wall_time_s", record["wall_time_s"], 0.0)


def save_diverged(run: Run, folder: str, env_steps_done: int, seconds: float, error: str):
    """Save the record of ``run``'s training that diverged after ``env_steps_done`` env steps (its rounds
    done), ``seconds`` in, with ``error`` (agents.NonFiniteError's text: what became non-finite, at which
    learner step)."""
    files.write_keyed_json(diverged_file(folder, run.key), run.key, {
        "agent": run.agent, "part": run.part, "seed": run.seed, "steps": run.steps,
        "env_steps_done": int(env_steps_done), "wall_time_s": float(seconds), "error": error})


def read_diverged(run: Run, folder: str) -> dict | None:
    """The record of ``run``'s training if it diverged (save_diverged), else None; one saved under another
    key, edited or damaged is reported and not used (the training is then trained again)."""
    path = diverged_file(folder, run.key)
    _refuse_folder_at(path)
    if not os.path.lexists(path):
        return None
    try:
        return files.read_keyed_json(path, run.key, check_diverged)
    except files.StaleFile as error:
        _warn_stale(path, error, "record of a diverged training")
        return None


def split_diverged(runs: list, folder: str) -> tuple:
    """(the runs of ``runs`` trained to the end; the saved snapshots of those whose training diverged, as
    runs of their own steps (snapshot_runs); the diverged ones' records, in run order)."""
    finished, partial, records = [], [], []
    for run in runs:
        record = None if is_trained(run, folder) else read_diverged(run, folder)
        if record is None:
            finished.append(run)
        else:
            records.append(record)
            partial += [s for s in snapshot_runs([run]) if is_trained(s, folder)]
    return finished, partial, records


def is_trained(run: Run, folder: str) -> bool:
    """The run's checkpoint and log exist, were saved under its key and pass their checks; one that does not
    is reported (and trained again, which replaces it). Its learners are not built (registry.is_trained)."""
    checkpoint, log = registry.training_files(folder, run.key)
    _refuse_folder_at(checkpoint)
    _refuse_folder_at(log)
    try:
        return registry.is_trained(folder, run.key, hvac_hrl.check_log)
    except files.StaleFile as error:
        _warn_stale(f"{checkpoint} (or its log {os.path.basename(log)})", error, "training")
        return False


def to_train(runs: list, folder: str) -> list:
    """The trainings of ``runs`` not yet in ``folder``: each one not trained (it saves its snapshots on the
    way, those saved already left as they are), and, for one trained already, each of its snapshots that is
    not, as a training of its own steps (the same training, bit for bit, and shorter than training on).
    A training that diverged (read_diverged) is not trained again; its snapshots before it diverged are, if
    missing."""
    todo = []
    for run in runs:
        if is_trained(run, folder):
            todo += [snapshot for snapshot in snapshot_runs([run]) if not is_trained(snapshot, folder)]
        elif (record := read_diverged(run, folder)) is not None:
            todo += [snapshot for snapshot in snapshot_runs([run])
                     if _trained_steps(snapshot.steps, snapshot.config) <= record["env_steps_done"]
                     and not is_trained(snapshot, folder)]
        else:
            todo.append(run)
    return todo


def _stale(runs: list, folder: str) -> int:
    """Checkpoints of these agents, parts and seeds trained by other code or configs (kept, not used); the
    runs' snapshots are theirs."""
    runs = runs + snapshot_runs(runs)
    keys = {r.key for r in runs}
    prefixes = {f"{r.agent}_{r.part}_seed{r.seed}_" for r in runs}
    found = {os.path.basename(p)[:-4] for p in glob.glob(os.path.join(folder, "*.npz"))}
    return sum(1 for k in found - keys if any(k.startswith(p) for p in prefixes))


def _trained_steps(steps: int, config: hvac_hrl.AgentConfig) -> int:
    """Env steps a training really runs (registry.trained_steps)."""
    return registry.trained_steps(steps, config.num_envs)


# A grid point with no measured time: its base's, about half of which is updates (bench.py: the target
# critic over sampled actions dominates), that half times the point's updates factor and the cost of one
# update at its width against 64 (bench.py's update_ms_*_w256 against update_ms_*: x1.8-x3.7).
GRID_UPDATE_SHARE = 0.5
GRID_WIDTH_COST = {64: 1.0, 256: 3.0}


def estimated_core_s(run: Run, profile: registry.Profile) -> tuple:
    """(core-seconds of ``run`` on one core, measured?): the agent's measured training (AgentSpec.measured_s)
    of the same part and config (any plant), scaled by env steps (--steps), the nearest in steps if several
    fit; else a grid point's from its base's (GRID_UPDATE_SHARE, GRID_WIDTH_COST), else ``profile``'s
    estimate per step (Profile.estimate_s_per_step), and False."""
    fits = []
    for (name, part), seconds in registry.spec(run.agent).measured.items():
        if part == run.part and name in registry.PROFILES:
            config, steps = hvac_hrl.training_config(run.agent, name, part)
            if config == run.config:
                ratio = _trained_steps(run.steps, config) / _trained_steps(steps, config)
                fits.append((abs(math.log(ratio)), seconds * ratio))
    if fits:
        return min(fits)[1], True
    grid = registry.grid_point(run.agent)
    if grid is not None:
        base, factor, width = grid
        base_run = dataclasses.replace(run, agent=base, config=hvac_hrl.training_config(base, profile,
                                                                                        run.part)[0])
        seconds = estimated_core_s(base_run, profile)[0]
        return seconds * (1 - GRID_UPDATE_SHARE + GRID_UPDATE_SHARE * factor * GRID_WIDTH_COST[width]), False
    return _trained_steps(run.steps, run.config) * profile.estimate_s_per_step, False


def training_estimate(runs: list, jobs: int, profile: registry.Profile) -> str:
    """The line printed before training: how long ``runs`` should take on ``jobs`` cores."""
    times = [estimated_core_s(r, profile) for r in runs]
    total, longest = sum(t for t, _ in times), max(t for t, _ in times)
    wall = max(total / min(jobs, len(runs)), longest)
    guessed = sum(1 for _, measured in times if not measured)
    unmeasured = (f" ({guessed} of them with no measured time: estimated from the profile's "
                  f"{profile.estimate_s_per_step:g} s per env step, a grid point's from its base's)") \
        if guessed else ""
    return (f"estimate: {total:,.0f} core-seconds, about {wall / 60:,.1f} min of wall time "
            f"with --jobs {jobs} on this project's 2-core machine{unmeasured}")


def train_all(runs: list, folder: str, jobs: int, profile: registry.Profile) -> dict:
    """Train every run not yet in ``folder``, ``jobs`` at a time; returns {key: wall seconds} of those
    trained to the end (_count_trained: one whose learner diverged is recorded, not counted).

    Trainings always run in worker processes started with one BLAS thread each (OPENBLAS_NUM_THREADS is
    read when a process imports NumPy), so ``jobs`` trainings use ``jobs`` cores.
    """
    todo = to_train(runs, folder)
    stale = _stale(runs, folder)
    note = f" ({stale} older checkpoints of other code or configs are not used)" if stale else ""
    alone = sum(1 for r in todo if r.key not in {run.key for run in runs})
    snapshots = (f" (and {alone} snapshots of trained agents, each trained alone to its steps)" if alone
                 else "")
    print(f"training: {len(runs) - len(todo) + alone} of {len(runs)} agents already in {folder}, "
          f"{len(todo) - alone} to train{snapshots}{note}")
    if not todo:
        return {}
    print(training_estimate(todo, jobs, profile))
    total = sum(_trained_steps(r.steps, r.config) for r in todo)
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")   # inherited by the workers
    context = multiprocessing.get_context("spawn")
    manager = pool = bar = None
    times, done = {}, 0
    try:
        multiprocessing.resource_tracker.ensure_running()   # first: starting it unblocks SIGINT again
        with files.signals_held():     # the manager and the workers start with Ctrl-C, SIGTERM, SIGHUP held
            starting = multiprocessing.managers.SyncManager(ctx=context)
            starting.start(files.init_child, (os.getpid(),))
            manager = starting
            pool = context.Pool(min(jobs, len(todo)), initializer=_init_worker, initargs=(os.getpid(),))
        bar = tqdm(total=total, desc=f"train {len(todo)} agents", unit="step", unit_scale=True,
                   mininterval=1.0)
        progress = manager.Queue()
        pending = [pool.apply_async(_train_worker, (run, folder, progress)) for run in todo]
        while pending:
            for job in [j for j in pending if j.ready()]:
                line = _count_trained(times, *job.get())       # job.get() re-raises a worker's error here
                if line:
                    bar.write(line)
                pending.remove(job)
                done += 1
                bar.set_postfix_str(f"{done}/{len(todo)} done")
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
    """Train one run here, in this process (the --train-run of a printed job line), with its snapshots; if it
    is trained already, any of its snapshots that is not (to_train)."""
    todo = to_train([run], folder)
    if not todo:
        record = None if is_trained(run, folder) else read_diverged(run, folder)
        print(f"{run.key} is already trained in {folder}" if record is None else
              f"{run.key} diverged in an earlier run ({diverged_file(folder, run.key)}: {record['error']})")
    times = {}
    for each in todo:
        with tqdm(total=_trained_steps(each.steps, each.config), unit="step", unit_scale=True,
                  desc=f"train {each.agent} ({each.part}) seed {each.seed}, {each.steps:,} steps") as bar:
            key, seconds, diverged = _train_worker(each, folder, _BarProgress(bar))
        print(_count_trained(times, key, seconds, diverged) or f"trained {key} in {seconds:.0f} s")
    return times


def _count_trained(times: dict, key: str, seconds: float, diverged: str | None) -> str | None:
    """Count the training ``key`` that _train_worker ended in ``times`` ({key: wall seconds}) if it
    finished: None. If its learner diverged (``diverged``: why), it is recorded (save_diverged), not
    trained, and not counted (RESULTS.md's "it trained N of the M trainings" counts those that finished):
    the line that says so."""
    if diverged:
        return f"diverged: {key} after {seconds:.0f} s ({diverged}); recorded, not trained again"
    times[key] = seconds
    return None


# ---------------------------------------------------------------------------
# Stage 2: evaluation
# ---------------------------------------------------------------------------
def _fixed_controller(name: str, task: Task):
    """A reference controller of the registry (HBP, the energy-optimal controller, a --controller) for this
    task."""
    return registry.spec(name).make(task.plant, task.scenario, task.reward)


# the --controller of this run: registry name -> {"controller": MODULE:FACTORY, "source"}
EXTERNAL = {}
EXTERNAL_COLOR = "#e41a1c"
# the --controller that failed in its evaluation: registry name -> the line saying where and why
FAILED = {}


def _source_hash(module_name: str) -> str | None:
    """A hash of the source file of an imported module (its code names its saved evaluation), or None."""
    try:
        path = inspect.getsourcefile(sys.modules[module_name])
        with open(path, "rb") as f:
            return files.digest(f.read().decode("utf-8", "replace"))
    except (TypeError, OSError, KeyError):
        return None


class ControllerFailed(Exception):
    """A --controller that raised (anything, SystemExit and KeyboardInterrupt included) in its own process;
    the message names its spec and, in an evaluation, the scenario seed and the step."""


class _Watched:
    """A controller, counted: the scenario seed of its episode and the steps it has acted on (1-based), so
    that a failure can say where it happened. Every other attribute is the controller's own."""

    def __init__(self, inner, seeds: list):
        self.inner, self.seed, self.step, self.seeds = inner, None, 0, seeds

    def reset(self, seed=None):
        self.seed, self.step = seed, 0
        return self.inner.reset(seed)

    def act(self, obs, info):
        self.step += 1
        return self.inner.act(obs, info)

    def where(self) -> str:
        seed = (f"scenario seed {self.seed}" if self.seed is not None
                else f"scenario seeds {self.seeds[0]}..{self.seeds[-1]}")
        return f"{seed} at step {self.step} of {EPISODE_STEPS}" if self.step else seed

    def __getattr__(self, name):
        return getattr(self.inner, name)


class _WatchedBatch(_Watched):
    """:class:`_Watched` for a controller with the batched pair (every seed at once: the step is counted)."""

    def reset_batch(self, n):
        self.step = 0
        return self.inner.reset_batch(n)

    def act_batch(self, obs, info):
        self.step += 1
        return self.inner.act_batch(obs, info)


def _check_controller(spec: str, task: Task) -> str | None:
    """In the controller's own process: baselines.controller_from's check on one step; its source's hash."""
    baselines.controller_from(spec, task.plant, task.scenario, task.reward)
    return _source_hash(spec.partition(":")[0])


def _evaluate_controller(spec: str, task: Task, eval_seeds: list) -> dict:
    """In the controller's own process: baselines.evaluate of the --controller ``spec``; a failure is raised
    as ControllerFailed naming the seed and the step."""
    made = baselines.controller_from(spec, task.plant, task.scenario, task.reward)
    watched = (_WatchedBatch if hasattr(made, "act_batch") else _Watched)(made, eval_seeds)
    try:
        return baselines.evaluate(watched, eval_seeds, **task.configs())
    except BaseException as error:         # SystemExit, KeyboardInterrupt: the controller's, not a stop
        if isinstance(error, baselines.ControllerError) and error.__cause__ is not None:
            error = error.__cause__         # evaluate's wrapper: where is said below; what failed
        raise ControllerFailed(f"--controller {spec} failed on {watched.where()} ({type(error).__name__}: "
                               f"{error})") from None


def _child(connection, parent_pid: int, function, args):
    """The body of a controller's process: ``function(*args)`` sent back as ("value", it) or ("error",
    ValueError or ControllerFailed, message). It ends with its parent and leaves Ctrl-C to it."""
    files.init_child(parent_pid)
    try:
        reply = ("value", function(*args))
    except ValueError as error:
        reply = ("error", "ValueError", str(error))
    except BaseException as error:      # the controller's SystemExit or KeyboardInterrupt too
        reply = ("error", "ControllerFailed", str(error) if isinstance(error, ControllerFailed)
                 else f"--controller {args[0]} failed ({type(error).__name__}: {error})")
    connection.send(reply)
    connection.close()


def in_own_process(function, *args):
    """``function(*args)`` (``args[0]``: the --controller's spec) in a process of its own, spawned: a user's
    controller is imported and run only there, so that what it changes (a monkeypatched simulator, sys.exit)
    cannot reach this process, its references or its other results. Its ValueError comes back as one,
    anything else it raises, or its process dying, as ControllerFailed; Ctrl-C here stops it with the run."""
    context = multiprocessing.get_context("spawn")
    receiver, sender = context.Pipe(duplex=False)
    process = context.Process(target=_child, args=(sender, os.getpid(), function, args), daemon=True)
    with files.signals_held():     # it starts with Ctrl-C, SIGTERM and SIGHUP held, as the pool's workers do
        process.start()
    sender.close()
    reply = None
    try:
        while not receiver.poll(0.2):
            if not process.is_alive() and not receiver.poll(0):
                raise ControllerFailed(f"--controller {args[0]} failed: its process ended with status "
                                       f"{process.exitcode} and no result")
        try:
            reply = receiver.recv()
        except EOFError:
            raise ControllerFailed(f"--controller {args[0]} failed: its process ended with status "
                                   f"{process.exitcode} and no result") from None
    finally:
        if reply is None and process.is_alive():        # stopped here (Ctrl-C): it stops too
            process.kill()
        process.join()
        receiver.close()
    if reply[0] == "value":
        return reply[1]
    raise (ValueError if reply[1] == "ValueError" else ControllerFailed)(reply[2])


def _register_external(spec: str, source: str | None) -> str:
    """Register --controller ``spec`` as a fixed agent of the registry (evaluated, tabled and drawn beside the
    others), its evaluation named by ``source``; returns its registry name. Nothing is imported: its own
    process imports it (in_own_process), and --only draws its saved evaluation."""
    entry = "controller_" + "".join(ch if ch.isalnum() else "_" for ch in spec)
    registry.register(entry, "fixed", spec, EXTERNAL_COLOR, f"your controller {spec} (--controller)",
                      make=lambda plant, scenario, reward: baselines.controller_from(
                          spec, plant, scenario, reward))
    EXTERNAL[entry] = {"controller": spec, "source": source}
    return entry


def register_controller(name: str, task: Task) -> str:
    """--controller MODULE:FACTORY: checked on the task before any work, in its own process
    (baselines.controller_from: a ValueError says what is wrong) and registered (_register_external); returns
    its registry name. Its evaluation is named by its module's source but run again by every run: what a
    controller does can depend on more than its source (a model file, an environment variable), which no key
    of ours can see."""
    try:
        source = in_own_process(_check_controller, name, task)
    except ControllerFailed as error:
        raise ValueError(str(error)) from None
    return _register_external(name, source)


def metric_names() -> tuple:
    """The per-episode metrics baselines.episode_metrics gives (read off a two-step trace of zeros)."""
    zeros = {name: np.zeros((1, 2)) for name in ("temperature_f", "power_kw", "reward")}
    zeros.update({f"reward_{term}": np.zeros((1, 2)) for term in baselines.TERMS})
    zeros.update(enabled=np.zeros((1, 2, 2), dtype=bool), initial_enabled=np.zeros((1, 2), dtype=bool))
    return tuple(baselines.episode_metrics(zeros))


def check_evaluation(arrays: dict, seeds: list, steps: int = EPISODE_STEPS):
    """ValueError unless ``arrays`` are an evaluation of ``seeds``: every metric one finite value per episode
    (the off time may be NaN: no off period), every trace (episodes, steps, ...)."""
    checks.check(arrays["seeds"].tolist() == list(seeds),
                 f"its seeds are not this run's ({len(seeds)} from {seeds[0]})")
    for name in metric_names():
        values = arrays[f"episodes/{name}"]
        checks.check(values.shape == (len(seeds),),
                     f"episodes/{name} has shape {values.shape}, not ({len(seeds)},)")
        finite = np.isfinite(values) | (np.isnan(values) if name == "avg_chiller_off_time_h" else False)
        checks.check(bool(np.all(finite)), f"episodes/{name} holds non-finite values")
    for name in baselines.TRACED:
        trace = arrays[f"traces/{name}"]
        checks.check(trace.shape[:2] == (len(seeds), steps), f"traces/{name} has shape {trace.shape}")


def _as_evaluation(arrays: dict) -> dict:
    return {"episodes": {k[9:]: arrays[k] for k in arrays if k.startswith("episodes/")},
            "traces": {k[7:]: arrays[k] for k in arrays if k.startswith("traces/")},
            "seeds": arrays["seeds"].tolist()}


def _evaluate(name: str, run, task: Task, checkpoints: str, eval_seeds: list) -> dict:
    """baselines.evaluate of a trained agent (``run``), a fixed one (``name``), or a --controller, in its own
    process (in_own_process; ControllerFailed if it fails)."""
    if name in EXTERNAL:
        return in_own_process(_evaluate_controller, EXTERNAL[name]["controller"], task, eval_seeds)
    if run is not None:
        controller = hvac_hrl.load_controller(registry.training_files(checkpoints, run.key)[0], run.key)
    else:
        controller = _fixed_controller(name, task)
    return baselines.evaluate(controller, eval_seeds, **task.configs())


def evaluate_all(runs: list, task: Task, checkpoints: str, folder: str, eval_seeds: list,
                 load_only: bool = False, command: str = "") -> dict:
    """Evaluate every trained controller and the fixed agents; their episodes and traces saved in ``folder``.

    Evaluations already saved for these seeds, task and code are loaded, not rerun (a --controller's is run
    again by every run, last; --only loads it); one that was saved under another key, was edited, or does not
    fit these seeds is reported and recomputed. ``load_only`` fails if one is missing, naming ``command``
    (the run's, to rerun). A --controller that fails is left out of the run (its registry entry and
    EXTERNAL), the line saying why kept in FAILED.
    """
    fixed = sorted(registry.fixed_agents(), key=lambda name: name in EXTERNAL)   # the references first
    items = [(r.key, r) for r in runs] + [(name, None) for name in fixed]
    results, code = {}, LOADED_CODE["evaluation"]
    for name, run in tqdm(items, desc="evaluate", unit="agent", disable=load_only):
        external = EXTERNAL.get(name, {})
        key = files.digest({"name": name, "seeds": eval_seeds, "sim": task.configs(), "code": code,
                            **({"source": external["source"]} if external else {})})
        path = os.path.join(folder, f"{name}_{key}.npz")
        _refuse_folder_at(path)
        if os.path.lexists(path) and (load_only or not external):
            try:
                results[name] = _as_evaluation(files.load_keyed_npz(
                    path, key, lambda a: check_evaluation(a, eval_seeds)))
                continue
            except files.StaleFile as error:
                _warn_stale(path, error, "saved evaluation")
        if load_only:
            sys.exit(f"--only: the saved evaluation {path} is missing or unusable: run without --only first"
                     + (f" ({command})" if command else ""))
        try:
            result = _evaluate(name, run, task, checkpoints, eval_seeds)
        except ControllerFailed as error:
            FAILED[name] = str(error)
            registry.REGISTRY.pop(name, None)
            EXTERNAL.pop(name, None)
            continue
        arrays = {f"episodes/{k}": v for k, v in result["episodes"].items()}
        arrays.update({f"traces/{k}": v for k, v in result["traces"].items()})
        arrays["seeds"] = np.array(eval_seeds)
        files.save_keyed_npz(path, key, arrays)
        results[name] = _as_evaluation(files.load_keyed_npz(path, key))
    return results


def energy_bounds(eval_seeds: list, task: Task) -> dict:
    """The relaxation's lower bound on each evaluation episode's energy, kWh
    (baselines.energy_lower_bound_kwh)."""
    return {"bounds_kwh": [float(baselines.energy_lower_bound_kwh(seed, handover=True, **task.configs()))
                           for seed in eval_seeds]}


def check_bounds(saved: dict, seeds: list):
    """ValueError unless ``saved`` holds one finite energy bound >= 0 per evaluation seed (0: a task that
    needs no chiller on, --n-desired 0, can be held with none)."""
    bounds = saved["bounds_kwh"]
    checks.check(isinstance(bounds, list) and len(bounds) == len(seeds), "not one bound per evaluation seed")
    checks.check(all(checks.is_real(b) and b >= 0 for b in bounds), "the bounds must be finite numbers >= 0")


# ---------------------------------------------------------------------------
# Stage 3: reward studies (no learning)
# ---------------------------------------------------------------------------
# The start-up sensitivity grids (Fig. 10): start-up energy (kWh; ours is 50), soft-load duration (s; the
# paper preset's 60, Trane's default soft-load of 600, docs/startup_sources.md) and the balance weight
# alpha_h (the paper's 30 down to 0.01). The quick profile's smaller grids only check that the study runs.
SENSITIVITY_GRIDS = {
    "full": dict(startup_energies_kwh=(5.0, 25.0, 50.0, 100.0, 200.0),
                 soft_loads_s=(60.0, 300.0, 600.0, 900.0),
                 alpha_h_values=(30.0, 10.0, 3.0, 1.0, 0.3, 0.1, 0.03, 0.01)),
    "quick": dict(startup_energies_kwh=(10.0, 50.0), soft_loads_s=(60.0, 600.0), alpha_h_values=(30.0, 0.3)),
}


def reward_studies(eval_seeds: list, task: Task, grid: str = "full") -> dict:
    """What the task's reward prefers, and the return from both sides (no learning).

    ``swap``: one chiller on, the same feedback setpoint controller, swapped every k steps
    (baselines.scripted_swap_study). ``best_schedule``: the best chiller schedule and setpoints found for the
    task, per seed the best on the simulator of a search over hand-over times and setpoints
    (optimum.best_schedule_return; None unless two chillers and n_d = 1): the return reference.
    ``upper_bound``: a return no controller can pass, per seed (optimum.return_upper_bound; None unless two
    chillers). ``sensitivity``: the best swap interval over start-up energy x soft-load duration, lockouts off
    and on, and over the balance weight alpha_h (baselines.startup_sensitivity), on the first
    reports.SENSITIVITY_SEEDS evaluation seeds.
    """
    with tqdm(total=4, desc="reward studies", unit="study") as bar:
        swap = baselines.scripted_swap_study(eval_seeds, **task.configs())
        bar.update()
        schedule = bound = None
        if (task.chillers, task.n_desired) == (2, 1):
            schedule = optimum.best_schedule_return(eval_seeds, **task.configs())
            for name in ("seconds", "setpoints_f", "planned"):     # a timing, and what only a replay needs
                schedule.pop(name, None)
        bar.update()
        if task.chillers == 2:
            bound = optimum.return_upper_bound(eval_seeds, **task.configs())
            bound.pop("seconds", None)
        bar.update()
        sensitivity = baselines.startup_sensitivity(eval_seeds[:reports.SENSITIVITY_SEEDS],
                                                    base_plant=task.plant, scenario=task.scenario,
                                                    reward=task.reward, **SENSITIVITY_GRIDS[grid])
        sensitivity.pop("seconds", None)        # a timing: timings.json has the stage's wall time
        bar.update()
    return {"swap": swap, "best_schedule": schedule, "upper_bound": bound, "sensitivity": sensitivity}


def check_studies(saved: dict):
    """ValueError (or KeyError, TypeError) unless ``saved`` has the reward studies' structure: swap rows with
    their period and every STUDY_METRICS mean, finite; the best schedule (or None) with its return and starts;
    the sensitivity grids."""
    checks.check(isinstance(saved["swap"], list) and len(saved["swap"]) >= 1, "swap must be a list of rows")
    for row in saved["swap"]:
        for name in ("swap_every_min",) + baselines.STUDY_METRICS:
            checks.check(checks.is_real(row[name]),
                         f"swap row {name} must be a finite number, got {row[name]!r}")
    if saved["best_schedule"] is not None:
        for name in ("task_return", "chiller_starts", "never_swap_return"):
            checks.check(checks.is_real(saved["best_schedule"][name]), f"best_schedule.{name} must be finite")
    if saved["upper_bound"] is not None:
        checks.check(checks.is_real(saved["upper_bound"]["task_return"]),
                     "upper_bound.task_return must be finite")
    s = saved["sensitivity"]
    grid = np.asarray(s["best_swap_min"], dtype=float)
    checks.check(grid.shape == (len(s["startup_energies_kwh"]), len(s["soft_loads_s"]), len(s["lockouts"])),
                 "sensitivity.best_swap_min does not match its grids")
    checks.check(len(s["alpha_best_swap_min"]) == len(s["alpha_h_values"]),
                 "sensitivity's alpha_h rows do not match")


# The code this process runs, hashed once when it is imported (with the project modules it imports): a file
# edited while a run goes on must not lend its hash to results the old code computed.
LOADED_CODE = {"training": registry.training_code(),
               "evaluation": files.code_hash(EVALUATION_CODE, skip_calls=registry.TRAINING_CODE_SKIPS),
               "studies": studies_code()}
# ---------------------------------------------------------------------------
# Stages 4-5: statistics, the references, and the tasks of the sibling folders
# ---------------------------------------------------------------------------
def score_matrices(evals: dict, runs: list, part: str) -> dict:
    """{agent: {metric: (S, E) array}}, rows in training-seed order; HBP and the optimal controller one
    row."""
    groups = {name: [evals[name]] for name in registry.fixed_agents()}
    for agent in registry.learned_agents():
        members = sorted((r for r in runs if r.agent == agent and r.part == part), key=lambda r: r.seed)
        if members:
            groups[agent] = [evals[r.key] for r in members]
    return {agent: {metric: np.stack([m["episodes"][metric] for m in members]).astype(float)
                    for metric in members[0]["episodes"]} for agent, members in groups.items()}


def _task_name(results: results_json.Results) -> str:
    """A task's short name (Task.name) from a run's results."""
    return Task(**results.task).name


def sibling_tasks(out: str, results: results_json.Results) -> tuple:
    """This run's results and those of every sibling folder of ``out`` (results/, results_*/) that holds a
    results.json comparable with it, sorted by the task's value of swapping (Limits.swap_value). Each
    entry: {"folder", "name", "results"}.

    Comparable: the same profile (its name and every field: steps, seeds, networks), the same evaluation
    seeds and the same evaluation code hash, and the fields Fig. 11 needs. A folder that differs, or whose
    task name is already taken (a copy of a task's folder), is skipped with a line naming it and why; the
    folders used are named too. Returns (entries, those lines), so the caller prints them once its files
    are written."""
    lines = []
    say = lines.append
    out = os.path.abspath(out)
    entries = [{"folder": out, "name": _task_name(results), "results": results}]
    parent = os.path.dirname(out)
    same = ("profile_name", "profile", "eval_seeds")
    for folder in sorted(glob.glob(os.path.join(parent, "results"))
                         + glob.glob(os.path.join(parent, "results_*"))):
        path = os.path.join(folder, "results.json")
        if os.path.abspath(folder) == out or not os.path.isfile(path):
            continue
        try:
            other = read_results(path)
            name = _task_name(other)
        except files.StaleFile as error:
            say(f"Fig. 11: skipping {folder}: its results.json cannot be used ({error})")
            continue
        as_read = lambda v: files.nan_for_null(json.loads(files.json_text(v)), NULL_MEANS_NONE)
        differs = [k for k in same
                   if json.dumps(as_read(getattr(other, k))) != json.dumps(as_read(getattr(results, k)))]
        if other.code.get("evaluation") != results.code.get("evaluation"):
            differs.append("evaluation code hash")
        if differs:
            say(f"Fig. 11: skipping {folder}: its {', '.join(differs)} differ from this run's")
        elif name in {e["name"] for e in entries}:
            say(f"Fig. 11: skipping {folder}: task {name} is already drawn from another folder")
        else:
            entries.append({"folder": os.path.abspath(folder), "name": name, "results": other})
    say("Fig. 11 / TASKS.md use: " + ", ".join(f"{e['name']} ({e['folder']})" for e in entries))
    return sorted(entries, key=lambda e: (e["results"].limits.swap_value, e["name"])), lines


def physical_limits(summary: dict, bounds: list, studies: dict) -> results_json.Limits:
    """The references every agent is measured against: the optimal energy and its lower bound; the best return
    found, the upper bound above it, never swapping's return and the value of swapping (reports.py says how
    each is read)."""
    best = max(studies["swap"], key=lambda row: row["task_return"])
    never = max((row for row in studies["swap"] if row["swap_every_min"] >= EPISODE_STEPS * reports.STEP_MIN),
                key=lambda row: row["task_return"])
    optimal = summary["optimal"]["energy_kwh"]["mean"]
    bound = float(np.mean(bounds))
    schedule, upper = studies.get("best_schedule"), studies.get("upper_bound")
    found = {"best_found_return": best["task_return"], "best_found_starts": best["chiller_starts"],
             "best_found_kind": "periodic", "never_swap_return": never["task_return"]}
    if schedule is not None:
        found = {"best_found_return": schedule["task_return"],
                 "best_found_starts": schedule["chiller_starts"],
                 "best_found_kind": "search", "never_swap_return": schedule["never_swap_return"]}
    found["return_upper_bound"] = upper["task_return"] if upper is not None else None
    found["best_over_bound"] = (found["best_found_return"] / upper["task_return"] if upper is not None
                                else None)
    found["swap_value"] = 1.0 - found["never_swap_return"] / found["best_found_return"]
    return results_json.Limits(
        optimal_energy_kwh=optimal, lower_bound_kwh=bound, bound_per_seed_kwh=bounds,
        optimal_violation_steps=summary["optimal"]["violation_steps"]["mean"],
        optimal_wrong_count_steps=summary["optimal"]["wrong_count_steps"]["mean"],
        optimal_over_bound=optimal / bound if bound > 0 else float("nan"),   # NaN: a bound of 0 kWh
        best_scripted_return=best["task_return"], best_scripted_swap_min=best["swap_every_min"], **found)


def cpu_model() -> str:
    """The processor's model name: /proc/cpuinfo's first "model name" where it exists (Linux), else
    platform.processor() (which is often empty or only the architecture on Linux), else "unknown CPU"."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            for line in f:
                if line.lower().startswith("model name") and ":" in line:
                    return " ".join(line.split(":", 1)[1].split())
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def _machine() -> str:
    """What RESULTS.md says a run ran on: the CPU model, architecture, cores, system, Python and NumPy."""
    return (f"{cpu_model()} ({platform.machine()}, {os.cpu_count()} cores, {platform.system()}), "
            f"Python {platform.python_version()}, NumPy {np.__version__}")


def _versions() -> dict:
    return {"python": platform.python_version(), "numpy": np.__version__,
            "matplotlib": matplotlib.__version__, "tqdm": tqdm_module.__version__}


def _logs(runs: list, checkpoints: str, part: str = "main") -> dict:
    logs = {}
    for run in runs:
        if run.part == part:
            path = registry.training_files(checkpoints, run.key)[1]
            logs.setdefault(run.agent, []).append(files.read_keyed_json(path, run.key, hvac_hrl.check_log))
    return logs


def training_core_seconds(runs: list, checkpoints: str) -> dict:
    """{training key: the core-seconds it took (its log's wall_time_s: one process on one core, s >= 0)} for
    ``runs`` and their snapshots (snapshot_runs: each snapshot's log is the training of its steps'), each log
    read back under its key and checked (hvac_hrl.check_log)."""
    return {run.key: files.read_keyed_json(registry.training_files(checkpoints, run.key)[1], run.key,
                                           hvac_hrl.check_log)["wall_time_s"]
            for run in runs + snapshot_runs(runs)}


def _seed_evals(evals: dict, runs: list) -> dict:
    """Per learned agent, the evaluations of its main runs in training-seed order (Fig. 12)."""
    out = {}
    for run in sorted((r for r in runs if r.part == "main"), key=lambda r: r.seed):
        out.setdefault(run.agent, []).append(evals[run.key])
    return out


def _first_seed_evals(evals: dict, runs: list) -> dict:
    """Per agent, the evaluation of its first training seed's main run (for the per-episode figures)."""
    named = {name: evals[name] for name in registry.fixed_agents()}
    for run in sorted((r for r in runs if r.part == "main"), key=lambda r: -r.seed):
        named[run.agent] = evals[run.key]
    return named


# ---------------------------------------------------------------------------
# The command line
# ---------------------------------------------------------------------------
# Stage 6: results.json (results only) and the pipeline
# ---------------------------------------------------------------------------
def build_results(args, argv, profile, runs, eval_seeds, evals, bounds, studies, logs,
                  core_seconds: dict, partial: list = (), diverged: list = ()) -> results_json.Results:
    """Everything results.json holds (results_json.Results says what each field is): results only, so the
    same command gives the same bytes (the same checkpoints: ``core_seconds``, training_core_seconds, is what
    their logs say the trainings took).
    ``runs``: the trainings that finished; ``partial``, ``diverged``: the saved snapshots and the records of
    those that diverged (split_diverged)."""
    matrices = {part: score_matrices(evals, runs, part) for part in PARTS}
    summary = {part: claims.summarise(matrices[part]) for part in PARTS}
    gone = diverged_agents(runs, diverged)
    judged = claims.judge_claims(matrices["main"], matrices["limited"], logs, gone)
    limits = physical_limits(summary["main"], bounds["bounds_kwh"], studies)
    return results_json.Results(
        command=" ".join(["python reproduce.py"] + list(sys.argv[1:] if argv is None else argv)),
        profile_name=args.profile, profile=profile, task=dataclasses.asdict(args.task),
        agents=list(args.agents), eval_seeds=eval_seeds, validation=bool(args.validation),
        code=dict(LOADED_CODE), sim=args.task.configs(), configs={r.key: r.config for r in runs},
        reward=args.task.reward, reward_changes=dict(args.task.reward_changes),
        best_scripted_swap_min=limits.best_scripted_swap_min, summary=summary, limits=limits,
        budget=budget_curves(evals, runs, limits.best_found_return, core_seconds, partial),
        budget_claims=budget_claims(evals, runs, matrices["limited"], logs, partial, gone),
        diverged=list(diverged),
        improvements=claims.improvement_table(matrices["main"], pairs=_energy_pairs()),
        return_improvements=claims.return_improvements(matrices["main"], pairs=_return_pairs()),
        reward_studies=studies, claims=[c.as_dict() for c in judged],
        controllers={name: entry["controller"] for name, entry in EXTERNAL.items()},
        controller_sources={name: entry["source"] or "" for name, entry in EXTERNAL.items()})


def diverged_agents(runs: list, diverged: list) -> dict:
    """{part: the agents with a training of that part that diverged (``diverged``, save_diverged's records)
    and none that finished (``runs``)}: a claim about one is not judged because it diverged, and says so
    (claims.judge_claims)."""
    finished = {(run.part, run.agent) for run in runs}
    return {part: {r["agent"] for r in diverged if r["part"] == part and (part, r["agent"]) not in finished}
            for part in PARTS}


def budget_curves(evals: dict, runs: list, best_found: float, core_seconds: dict, partial: list = ()) -> dict:
    """Results.budget, the points of the budget curves (Fig. 15 against env steps, Fig. 14 against
    core-seconds; issues 36 and 34): for each agent, its main trainings' snapshots (Run.snapshots) and the
    full trainings, {env steps trained (registry.trained_steps, as text): the steps asked for, the task
    return's summary over training seeds and evaluation episodes (claims.summarise: mean and 95% stratified
    bootstrap interval), the same over ``best_found``, each seed's mean, and the core-seconds each seed's
    training took to get there (``core_seconds`` of its key, training_core_seconds) with their mean}, the
    full training's point last. ``partial``: the snapshots of trainings that diverged (split_diverged),
    points too: a point's seeds are those that got there. A run whose profile names no snapshots has one
    point per agent, its full trainings' (what Fig. 14 sets against the others' core-seconds: the
    best-shot grid's runs)."""
    points = {}
    for run in [r for r in runs if r.part == "main"] + snapshot_runs(runs) + list(partial):
        point = points.setdefault(run.agent, {}).setdefault(_trained_steps(run.steps, run.config), {})
        point[run.seed] = (run.steps, evals[run.key]["episodes"]["task_return"], core_seconds[run.key])
    curves = {}
    for agent, by_steps in points.items():
        curves[agent] = {}
        for steps, seeds in sorted(by_steps.items()):
            matrix = np.stack([seeds[seed][1] for seed in sorted(seeds)]).astype(float)
            summary = claims.summarise({agent: {"task_return": matrix}})[agent]
            mean, low, high = reports.ratio(summary["task_return"], best_found)
            seconds = [float(seeds[seed][2]) for seed in sorted(seeds)]
            curves[agent][str(steps)] = {
                "env_steps": max(asked for asked, _, _ in seeds.values()),
                "task_return": summary["task_return"],
                "over_best_found": {"mean": mean, "ci_low": low, "ci_high": high},
                "per_seed": [row["task_return"] for row in summary["per_seed"]],
                "core_seconds": {"per_seed": seconds, "mean": float(np.mean(seconds))}}
    return curves


def budget_claims(evals: dict, runs: list, limited: dict, logs: dict, partial: list = (),
                  diverged: dict | None = None) -> dict:
    """Results.budget_claims (issue 36, item 4): for a run whose main trainings saved snapshots, at each
    env-step budget asked for (the snapshots' and the full training's, as text, ascending) the claims
    (claims.judge_claims, as Results.claims) and P(X > Y) in task return (the pipeline's return pairs, as
    Results.return_improvements), judged on the main agents' evaluations at that budget: each snapshot of
    that many steps in place of its full training; the limited part's score matrices (``limited``) and the
    training logs (``logs``, C1's returns at 100k steps) as they are. An agent without a training of that
    many steps is left out there, so a claim about it is "not judged". At the full training's budget these
    are Results.claims and Results.return_improvements exactly. ``partial``: the snapshots of trainings
    that diverged (split_diverged), in place at their budgets; ``diverged``: the agents none of whose
    trainings finished (diverged_agents), whose claims say so where they are not judged. {} for a run
    without snapshots."""
    if not any(run.snapshots for run in runs) and not partial:
        return {}
    at = {}
    main = [run for run in runs if run.part == "main"]
    for run in main + snapshot_runs(main) + [p for p in partial if p.part == "main"]:
        at.setdefault(run.steps, []).append(run)
    out = {}
    for steps in sorted(at):
        matrices = score_matrices(evals, at[steps], "main")
        judged = claims.judge_claims(matrices, limited, logs, diverged)
        out[str(steps)] = {"claims": [c.as_dict() for c in judged],
                           "return_improvements": claims.return_improvements(matrices, pairs=_return_pairs())}
    return out


# a --controller's place: P(it > each of these), P(it < them in energy)
COMPARED_WITH = ("hrl", "marl", "dmpo")


def _energy_pairs() -> tuple:
    """claims.IMPROVEMENTS, and for each --controller P(it < X in energy) for COMPARED_WITH and HBP."""
    return claims.IMPROVEMENTS + tuple((name, y, "energy_kwh") for name in EXTERNAL
                                       for y in COMPARED_WITH + ("hbp",))


def _return_pairs() -> tuple:
    """claims.RETURN_PAIRS; for each --controller P(it > X in task return) for COMPARED_WITH; and each
    registered agent's own (registry.return_pairs: the variants of HRL P(it > MARL) and P(it > HRL))."""
    own = tuple(pair for pair in registry.return_pairs() if pair not in claims.RETURN_PAIRS)
    return claims.RETURN_PAIRS + tuple((name, y) for name in EXTERNAL for y in COMPARED_WITH) + own


def _stage(wall: dict, name: str, work):
    """``work()``, its wall time recorded in ``wall[name]``."""
    begin = time.perf_counter()
    value = work()
    wall[name] = time.perf_counter() - begin
    return value


def run_pipeline(args, argv):
    """Stages 1-6 (see the module docstring). Every file is written before anything optional is printed.
    Returns the exit status: 1 if a --controller failed (its row left out, FAILED says why), else 0."""
    start = time.perf_counter()
    out, profile = args.out, profile_of(args)
    checkpoints, eval_folder = os.path.join(out, "checkpoints"), os.path.join(out, "eval")
    removed = files.remove_stale_tmp(out, checkpoints, eval_folder)
    if removed:
        print(f"removed {removed} temporary file(s) an interrupted run of this program left in {out}")
    runs, wall = plan_runs(profile, args.task, args.agents), {}
    eval_seeds = _eval_seeds(profile, args.validation)
    trained = _stage(wall, "train", lambda: train_all(runs, checkpoints, args.jobs, profile))
    # from here on, runs are the trainings that finished; partial: the snapshots of those that diverged
    runs, partial, diverged = split_diverged(runs, checkpoints)
    # the snapshots are trainings of their own steps: evaluated (and cached) as any trained agent is
    evals = _stage(wall, "evaluate", lambda: evaluate_all(runs + snapshot_runs(runs) + partial, args.task,
                                                          checkpoints, eval_folder, eval_seeds))
    grid = "quick" if args.profile == "quick" else "full"
    # stage 3's key
    saved = {"seeds": eval_seeds, "sim": args.task.configs(), "code": LOADED_CODE["studies"]}
    bounds = _stage(wall, "bounds", lambda: cached_json(eval_folder, "bounds", saved,
                                                         lambda: energy_bounds(eval_seeds, args.task),
                                                         lambda b: check_bounds(b, eval_seeds)))
    studies = _stage(wall, "reward studies", lambda: cached_json(
        eval_folder, "reward_studies", dict(saved, grid=grid),
        lambda: reward_studies(eval_seeds, args.task, grid), check_studies))
    logs, core_seconds = _logs(runs, checkpoints), training_core_seconds(runs + partial, checkpoints)
    results = _stage(wall, "statistics", lambda: build_results(args, argv, profile, runs, eval_seeds, evals,
                                                                bounds, studies, logs, core_seconds,
                                                                partial, diverged))
    tasks, sibling_lines = sibling_tasks(out, results)
    write_results(os.path.join(out, "results.json"), results)
    inputs = figures.FigureInputs(args.task, results, logs, _first_seed_evals(evals, runs), tuple(tasks),
                                  _seed_evals(evals, runs))
    paths = _stage(wall, "figures", lambda: figures.draw_figures(list(figures.FIGURES), out, inputs))
    wall["total"] = time.perf_counter() - start
    timings = {"date": time.strftime("%Y-%m-%d"),
               "machine": _machine(),
               "versions": _versions(), "wall_time_s": wall, "trained_this_run": trained,
               "training_wall_time_s": {r.key: core_seconds[r.key] for r in runs}}
    files.write_json(os.path.join(out, "timings.json"), timings)
    files.write_text(os.path.join(out, "RESULTS.md"), reports.results_markdown(results, timings))
    files.write_text(os.path.join(out, "TASKS.md"), reports.tasks_markdown(tasks))
    _print_summary(args, profile, results, wall, paths, sibling_lines)
    for line in FAILED.values():
        print(f"error: {line}; results.json, RESULTS.md, TASKS.md and the figures in {out} are written "
              "without its row", file=sys.stderr)
    return 1 if FAILED else 0


def _print_summary(args, profile, results: results_json.Results, wall: dict, paths: list,
                   sibling_lines: list):
    """What a finished run prints: where its files are, and each claim's verdict."""
    for line in sibling_lines:
        print(line)
    print(f"\ndone in {wall['total']:.0f} s ("
          + ", ".join(f"{k} {v:.0f} s" for k, v in wall.items() if k != "total") + ")")
    names = [os.path.basename(p) for p in paths]
    print(f"figures: {os.path.dirname(paths[0])}/ ({names[0]} .. {names[-1]}); tables and claims: "
          f"{args.out}/RESULTS.md (across tasks: {args.out}/TASKS.md); numbers: {args.out}/results.json")
    if results.validation:
        print(f"evaluated on the {VALIDATION_WORDS} (seeds {results.eval_seeds[0]:,}.."
              f"{results.eval_seeds[-1]:,})")
    mark, reason = (reports.smoke_test_mark(args.profile, profile),
                    reports.smoke_test_reason(args.profile, profile))
    if mark:
        print(f"{reason.replace('`', '')}, a smoke-test budget: the verdicts show that the pipeline runs, "
              "nothing more")
    for claim in results.claims:
        print(f"  {claim['id']} {claim['verdict']:<14} " + (f"{mark} " if mark else "") + claim["note"])
    for record in results.diverged:
        print(f"diverged: {record['agent']} ({record['part']}) seed {record['seed']} after "
              f"{record['env_steps_done']:,} of {record['steps']:,} env steps ({record['error']}): left out "
              "at its full budget")


# ---------------------------------------------------------------------------
# The command line
# ---------------------------------------------------------------------------
def _agent_groups() -> str:
    names = [name for name in registry.learned_agents() if registry.spec(name).group != "grid"]
    return (", ".join(names) + f"; {registry.grid_help()}; or a group: {', '.join(registry.GROUPS)}, all")


def _parser() -> argparse.ArgumentParser:
    saved = lambda p: (f", saved on the way at {', '.join(f'{s:,}' for s in p.snapshots)} for Figs. 14 and 15"
                       if p.snapshots else "")
    profiles = ", ".join(f"{name} ({p.steps:,} steps{saved(p)}, {p.train_seeds} training seeds)"
                         for name, p in registry.PROFILES.items())
    parser = argparse.ArgumentParser(
        description="Reproduce every figure of Wong et al. (2022, arXiv:2209.08112), "
                    "'Optimizing Industrial HVAC Systems with Hierarchical Reinforcement Learning', and a "
                    "table of its claims judged on intervals, on our simulator.",
        epilog="Before training, the run prints how many trainings it will run and its estimate of the time "
               "(from the agents' measured trainings, registry.REGISTRY). Rerunning with the same --out "
               "retrains nothing already trained; Ctrl-C stops cleanly and the same command resumes.")
    add = lambda *a, **k: checks.add_once(parser, *a, **k)
    add("--profile", choices=sorted(registry.PROFILES), default=None,
        help=f"the budget: {profiles} (default: default; the configs are registry.PROFILES)")
    add("--quick", action="store_true",
        help="short for --profile quick: the same pipeline on a tiny budget (about a minute); checks that "
             "everything runs, its numbers mean nothing")
    add("--plant", choices=sim.PLANT_PRESETS, default="paper",
        help="the plant's start-up physics, a sim.plant_preset: paper (today's calibration, rapid cycling "
             "possible as in the paper's Fig. 5) or realistic (pre-start, soft-loading and anti-recycle "
             "timers from manufacturers' manuals) (default: paper)")
    add("--chillers", type=int, default=Task.chillers,
        help=f"chillers in the plant, 1..{hvac_hrl.MAX_PATTERN_CHILLERS} (default {Task.chillers}, "
             "paper §5.2)")
    add("--n-desired", type=int, default=Task.n_desired,
        help=f"n_d, chillers that should run at all times, 0..--chillers (default {Task.n_desired})")
    parser.add_argument("--reward", action="append", default=[], metavar="KEY=VALUE",
                        help="change a weight or constant of the task reward, a sim.RewardConfig field "
                             f"({', '.join(sim.REWARD_FIELDS)}), e.g. --reward alpha_h=10; repeatable, "
                             "each field once. The reward is part of the task: in every cache key, "
                             "results.json, RESULTS.md and the default --out (default: the paper's, §5.3)")
    add("--out", default=None,
        help="output folder for figures, results.json, timings.json, RESULTS.md, checkpoints/ and eval/ "
             "(default: results/ for the paper's plant and task, results_<plant>[_<n>ch_nd<k>][_<reward>]/ "
             "otherwise); a folder holding files this program did not write is refused (see --force)")
    add("--force", action="store_true",
        help="write into an --out that holds files this program did not write (files of the names it writes "
             "are replaced)")
    add("--agents", default="main",
        help=f"comma-separated learned agents to train and evaluate, from {_agent_groups()} (default: main, "
             "the paper's agents); claims about missing agents are 'not judged'")
    add("--eval-seeds", type=int, default=None,
        help=f"evaluation episodes per agent, scenario seeds {EVAL_SEED_BASE:,}.., "
             f"1..{registry.MAX_EVAL_SEEDS:,} (default: the profile's)")
    add("--steps", type=int, default=None,
        help="env steps (5-minute building-steps) per main training, the same for every agent, "
             f"1..{MAX_STEPS:,} (100 x the paper's 1M-step budget: more is a typo, not a plan) (default: the "
             "profile's); below the default profile's, every verdict is marked as a smoke test")
    add("--train-seeds", type=int, default=None,
        help=f"training seeds per learned agent, 1..{registry.MAX_TRAIN_SEEDS:,}, for the intervals and "
             "Fig. 3's bands (default: the profile's)")
    add("--jobs", type=int, default=2,
        help=f"trainings run in parallel processes, one core each, 1..{MAX_JOBS} (default 2)")
    _add_job_flags(add)
    return parser


def _add_job_flags(add):
    """The flags that pick the job rather than the task: redraw, your own controller, the validation
    scenarios, a cluster's lines."""
    add("--only", default=None,
        help=f"comma-separated figures to redraw ({', '.join(figures.FIGURES)}) from the saved results and "
             "checkpoints in --out, without training or evaluating; takes no other flag but --out")
    add("--controller", default=None, metavar="MODULE:FACTORY",
        help="evaluate your own controller beside the agents, on the same scenario seeds, references and "
             "comparisons: MODULE is imported in a process of its own (from the current folder first), "
             "FACTORY called with the "
             "task's plant, scenario and reward configs it names, and must return a controller with "
             "reset(seed) and act(obs, info) (as baselines' controllers have) or a policy function of the "
             "observation; checked on one step before any work (baselines.controller_from); one that fails "
             "later is named with the seed and step, and the run writes its results without it, status 1")
    add("--validation", action="store_true",
        help=f"evaluate on the validation scenarios, seeds {VALIDATION_SEED_BASE:,}.. (those on which "
             "settings are chosen), not the evaluation seeds: results.json and RESULTS.md say "
             f"'{VALIDATION_WORDS}'; into a folder of its own (default: validation/ for the paper's task, "
             "validation_<plant>...[_<reward>]/ otherwise), which an evaluation run refuses, as a "
             "--validation run refuses an evaluation run's")
    add("--print-jobs", action="store_true",
        help="print one shell command per training of this profile and task, and exit: run the lines "
             "anywhere that shares --out (a SLURM array, GNU parallel), then run this command without "
             "--print-jobs to evaluate and plot")
    add("--train-run", default=None, metavar="NAME",
        help="train only the training of this name (a line of --print-jobs) into --out, and exit")


def _given_flags(argv) -> list:
    """The flags given on the command line ``argv`` (abbreviations and ``--flag=value`` resolved as argparse
    resolves them), whatever their values: the parser again, with no defaults."""
    parser = _parser()
    for action in parser._actions:
        action.default = argparse.SUPPRESS
    given = vars(parser.parse_args(argv))
    return [action.option_strings[0] for action in parser._actions if action.dest in given]


def _refuse_with_only(parser, args, argv):
    """--only redraws what results.json describes: any flag but --out is an error (it would change nothing or
    contradict the saved run), even one given its default value."""
    given = [flag for flag in _given_flags(argv) if flag not in ("--only", "--out")]
    if given:
        parser.error(f"--only redraws from the saved results in --out and takes no {', '.join(given)}")
    wanted = [f.strip() for f in args.only.split(",") if f.strip()]
    if not wanted or set(wanted) - set(figures.FIGURES):
        parser.error(f"--only takes figure names from {', '.join(figures.FIGURES)}, got {args.only!r}")
    return wanted


def _agents_of(parser, text: str) -> tuple:
    """--agents: names and groups ("main", "ablation", "all") -> the learned agents, in registration order."""
    asked = [a.strip() for a in text.split(",")]
    known = set(registry.learned_agents()) | set(registry.GROUPS) | {"all"}
    if not all(asked) or set(asked) - known:
        parser.error(f"--agents takes names from {_agent_groups()}, got {text!r}")
    chosen = {a for a in asked if a in registry.REGISTRY}
    for group in set(asked) & (set(registry.GROUPS) | {"all"}):
        chosen |= set(registry.learned_agents(None if group == "all" else group))
    return tuple(a for a in registry.learned_agents() if a in chosen)


def parse_args(argv=None):
    """The command line, checked: every bad value is refused with the flag's name and allowed range."""
    parser = _parser()
    args = parser.parse_args(argv)
    for name, high in (("eval_seeds", registry.MAX_EVAL_SEEDS), ("steps", MAX_STEPS),
                       ("train_seeds", registry.MAX_TRAIN_SEEDS), ("jobs", MAX_JOBS)):
        value = getattr(args, name)
        if value is not None and not 1 <= value <= high:
            parser.error(f"--{name.replace('_', '-')} must be in 1..{high:,}, got {value:,}")
    if args.quick and args.profile not in (None, "quick"):
        parser.error(f"--quick is --profile quick; it cannot be combined with --profile {args.profile}")
    if not 1 <= args.chillers <= hvac_hrl.MAX_PATTERN_CHILLERS:
        parser.error(f"--chillers must be in 1..{hvac_hrl.MAX_PATTERN_CHILLERS}, got {args.chillers}")
    if not 0 <= args.n_desired <= args.chillers:
        parser.error(f"--n-desired must be in 0..{args.chillers} (--chillers), got {args.n_desired}")
    if args.train_run is not None and not args.train_run.strip():
        parser.error("--train-run takes the name of one training (a line of --print-jobs lists them), got ''")
    if args.print_jobs and args.train_run is not None:
        parser.error("--print-jobs lists the trainings and --train-run runs one of them: give one, not both")
    if args.out is not None and not args.out.strip():
        parser.error(f"--out takes a folder's name, got {args.out!r}")
    if args.only is not None:
        args.only = _refuse_with_only(parser, args, argv)
    args.agents = _agents_of(parser, args.agents)
    args.profile = "quick" if args.quick else args.profile or "default"
    try:
        changes = sim.reward_overrides(args.reward, args.n_desired)
    except ValueError as error:
        parser.error(str(error))
    args.task = Task(args.plant, args.chillers, args.n_desired, tuple(changes.items()))
    default_out = args.task.default_out()
    if args.validation:      # validation/, validation_<...>/: never a results*/ folder of Fig. 11's siblings
        default_out = "validation" + default_out[len("results"):]
    args.out = args.out if args.out is not None else default_out
    if args.controller is not None:
        try:
            register_controller(args.controller, args.task)
        except ValueError as error:
            parser.error(str(error))
    return args


def profile_of(args) -> registry.Profile:
    """The named profile with the budget flags (--steps, --train-seeds, --eval-seeds) applied."""
    overrides = {k: getattr(args, k) for k in ("steps", "train_seeds", "eval_seeds")
                 if getattr(args, k) is not None}
    return dataclasses.replace(registry.PROFILES[args.profile], **overrides)


def _eval_seeds(profile: registry.Profile, validation: bool = False) -> list:
    """The scenario seeds a run evaluates on: the profile's number of them from EVAL_SEED_BASE, or from
    VALIDATION_SEED_BASE for a --validation run."""
    base = VALIDATION_SEED_BASE if validation else EVAL_SEED_BASE
    return list(range(base, base + profile.eval_seeds))


def check_scenarios(out: str, validation: bool):
    """Stop before any work if ``out`` holds the results.json of the other kind of run (an evaluation run's
    in a --validation run's folder, or the reverse): the two are never mixed in one folder. A results.json
    that cannot be read is left to the run (replaced, as any file of ours)."""
    path = os.path.join(out, "results.json")
    if not os.path.isfile(path):
        return
    try:
        saved = read_results(path).validation
    except files.StaleFile:
        return
    if saved != validation:
        kinds = {True: f"a --validation run's ({VALIDATION_WORDS})", False: "an evaluation run's"}
        sys.exit(f"error: {out} holds {kinds[saved]} results.json; this is {kinds[validation][:-2]}: give it "
                 "a folder of its own (--out)")


def print_jobs(args):
    """One shell line per training: each trains exactly the run this profile and task would key."""
    out = os.path.abspath(args.out)
    # this interpreter's absolute path, not "python": a batch node or ssh shell has no virtual env activated
    command = ["OPENBLAS_NUM_THREADS=1", os.path.abspath(sys.executable), os.path.abspath(__file__),
               "--profile", args.profile]
    command += [x for k in ("steps", "train_seeds") if getattr(args, k) is not None
                for x in (f"--{k.replace('_', '-')}", str(getattr(args, k)))]
    command += args.task.flags() + ["--out", out] + (["--force"] if args.force else [])
    for run in plan_runs(profile_of(args), args.task, args.agents):
        print(" ".join(shlex.quote(x) for x in command + ["--agents", run.agent, "--train-run", run.key]))


def train_named_run(args):
    runs = {r.key: r for r in plan_runs(profile_of(args), args.task, args.agents)}
    if args.train_run not in runs:
        sys.exit(f"error: --train-run: no training of this profile and task is named {args.train_run!r}; "
                 f"--print-jobs with the same flags lists them")
    train_one(runs[args.train_run], os.path.join(args.out, "checkpoints"))


def redraw(args):
    """--only: redraw figures from the saved results.json, evaluations and logs in --out."""
    path = os.path.join(args.out, "results.json")
    if not os.path.isfile(path):
        sys.exit(f"--only redraws from {path}, which does not exist yet: run without --only first")
    try:
        results = read_results(path)
        task = Task(**results.task)
        runs = plan_runs(results.profile, task, tuple(results.agents))
        # those that finished: results.json's records of the diverged ones (what it was built from), not the
        # folder's today (a record edited since would be taken for a finished training, its log missing)
        gone = {(r["agent"], r["part"], r["seed"], r["steps"]) for r in results.diverged}
        runs = [r for r in runs if (r.agent, r.part, r.seed, r.steps) not in gone]
    except (files.StaleFile, ValueError, KeyError, TypeError) as error:
        sys.exit(f"--only: {path} cannot be redrawn from ({error}): run without --only first")
    # a --controller of the run is drawn from its saved evaluation: its module is never imported here
    for entry, spec in results.controllers.items():
        if _register_external(spec, results.controller_sources[entry] or None) != entry:
            sys.exit(f"--only: {path} names its controller {spec} as {entry!r}, not as this version of the "
                     f"program does: rerun its command ({results.command})")
    checkpoints = os.path.join(args.out, "checkpoints")
    try:
        logs = _logs(runs, checkpoints)
    except files.StaleFile as error:
        sys.exit(f"--only: a saved training log is missing or unusable ({error}): run without --only first")
    evals = evaluate_all(runs, task, checkpoints, os.path.join(args.out, "eval"), results.eval_seeds,
                         load_only=True, command=results.command)
    tasks = (sibling_tasks(args.out, results)[0] if "fig11" in args.only
             else [{"name": task.name, "results": results}])
    inputs = figures.FigureInputs(task, results, logs, _first_seed_evals(evals, runs), tuple(tasks),
                                  _seed_evals(evals, runs))
    try:
        paths = figures.draw_figures(args.only, args.out, inputs)
    except (KeyError, TypeError, ValueError, IndexError) as error:      # valid JSON of another structure
        sys.exit(f"--only: {path} lacks what the figures need ({type(error).__name__}: {error}): run without "
                 "--only first")
    print("redrew " + ", ".join(paths))


# the errors of a file that cannot be written: no room, read-only, no permission, over quota, too big, I/O
def main(argv=None):
    """``python reproduce.py``: parse, check --out, then run the pipeline (or one of --only, --print-jobs,
    --train-run). A closed stdout (``| head -1``) loses nothing: the run finishes and writes its files; a
    stdout that cannot be written (``> /dev/full``) neither, and the run ends with one line and status 1, as
    does a file it cannot write (a full disk, a read-only --out). Ctrl-C (exit status 130), SIGTERM (143) and
    SIGHUP (129, the terminal closed) stop every process of the run and keep what was saved."""
    # before --help: escape what a terminal cannot show; the printed lines of --print-jobs are the result
    files.guard_streams("exit" if argv is None and "--print-jobs" in sys.argv
                        or argv is not None and "--print-jobs" in argv else "continue")
    args = parse_args(argv)
    stopped = None      # the exit status of a run stopped by Ctrl-C (130), SIGTERM (143) or SIGHUP (129)
    status = 0          # ... of a run whose --controller failed: 1
    old = {signum: signal.signal(signum, files.raise_terminated) for signum in files.STOP_SIGNALS}
    try:
        if args.only:
            redraw(args)
        elif args.print_jobs:
            print_jobs(args)
        else:
            check_out(args.out, args.force)
            if args.train_run:
                train_named_run(args)
            else:
                check_scenarios(args.out, args.validation)
                status = run_pipeline(args, argv)
    except KeyboardInterrupt as stop:
        stopped = stop.status if isinstance(stop, files.Terminated) else 130
    except OSError as error:
        if error.errno not in files.WRITE_ERRORS:
            raise
        sys.exit(files.cannot_write(error, args.out, "trainings in checkpoints/, evaluations and studies in "
                                                     "eval/"))
    finally:
        for signum, handler in old.items():
            signal.signal(signum, handler)
    if stopped is not None:
        # Outside the except block the traceback is gone, so the stopped pool and its queues are collected
        # now and release their semaphores (otherwise multiprocessing warns of "leaked semaphore objects").
        gc.collect()
        print("\ninterrupted; rerun the same command to resume", file=sys.stderr)
        sys.exit(stopped)
    sys.stdout.flush()
    failure = files.stream_failure()
    if failure is not None and not args.print_jobs:
        print(f"{failure}; every file of the run was written in {args.out}", file=sys.stderr)
    return files.exit_status(status)


if __name__ == "__main__":
    sys.exit(main())
