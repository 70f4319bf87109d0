"""The agents of the comparison, their training budgets and the names their trainings are saved under.

One entry per agent (``register``): its family, the learner presets, its AgentConfig and LearnerConfig
overrides, label and colour, its group. Every consumer reads :data:`REGISTRY`: training (through the
AgentConfig that ``hvac_hrl.training_config`` builds from an entry and a profile), checkpoints, the command
lines, tables and figures. A new agent is one ``register`` call; it changes no other agent's key.

What is inside, in reading order:
    1. ``AgentSpec``, ``register``, ``spec`` and the lists drawn from them (``learned_agents``,
       ``fixed_agents``, ``display_order``); the groups an entry may join (``GROUPS``).
    2. ``Profile``, ``PROFILES``: the budgets of ``reproduce.py`` and of ``python hvac_hrl.py``; the order in
       which a profile's and an entry's settings apply (``training_settings``).
    3. ``training_code``, ``training_key``, ``training_files``: what names a training and its two files.
    4. The entries: the fixed references, the flat agents and the two-level agents of paper §5.1, then the
       variants of HRL that the diagnosis of its short cycles trains (README, "Why HRL short-cycles").
"""
from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass, field

import agents
import baselines
import checks
import files
import sim

UPDATES_PER_STEP = 4.0               # learner updates per vector step of 32 buildings (the default profile)
HLA_UPDATES_PER_STEP = 1.0           # the HLA's: it stores one transition per decision, not per step
LIMITED_STEPS = 28 * 24 * 12         # paper §5.5: 28 simulated days of 5-minute steps = 8,064
# Bounds that catch typos before any work (the same for the profiles, AgentConfig and the command lines):
MAX_UPDATES_PER_STEP = 1024.0        # learner updates per vector step: 256 x the default profile's 4 (a
                                     # DMPO update takes a few ms: 1,024 are seconds a step)
MAX_UPDATES_FACTOR = 64.0            # AgentSpec.updates_factor: a typo guard (the grid's largest is 8)
MAX_STEPS = 100_000_000              # env steps per training: 100 x the paper's 1M (Fig. 3),
                                     # ~14 h of one core
MAX_ENVS = 1024                      # buildings side by side: bench.py's largest batch (the env and replay
                                     # arrays grow with it; 1e11 buildings end in a MemoryError)
MAX_EVAL_SEEDS = 10_000              # evaluation episodes: their traces are (E, 144, n) arrays,
                                     # ~0.2 GB at 10^4
MAX_TRAIN_SEEDS = 1000               # training seeds per agent: a typo guard (ours 5; 1,000 is days of CPU)
# What determines a training: the code of these files (files.code_hash; comments, docstrings and the
# register(...) calls left out), with the facts of the agent's registry entry, its AgentConfig (the entry's
# overrides in it), the sim configs, the seed and the budget (training_key). So a new or changed agent
# retrains that agent alone. checks.py and files.py (range checks, file plumbing) change no number.
# The top-level calls of the functions that only declare (a group, an agent, the grid's agents) are left out
# too: a group shapes which agents a run trains, not how; an agent's facts are in its own key.
TRAINING_CODE = ("sim.py", "agents.py", "registry.py", "hvac_hrl.py")
TRAINING_CODE_SKIPS = ("declare_group", "register", "register_grid")
EPISODE_STEPS = sim.ScenarioConfig().episode_steps   # 144 five-minute steps (paper §5.2: 12 hours)


# ---------------------------------------------------------------------------
# The agent registry: one entry per agent, read by training, checkpoints and reproduce.py
# ---------------------------------------------------------------------------
# what kind of controller an agent is, in the order tables show them
FAMILIES = ("fixed", "flat", "two-level")
# The groups an entry joins (AgentSpec.group), declared here (declare_group) and nowhere else; reproduce.py's
# --agents takes a group's name for all of its agents.
GROUPS: dict = {}        # name -> what its agents are


def declare_group(name: str, description: str) -> None:
    """Add a group that ``register``'s ``group`` may name (its agents: ``learned_agents(name)``)."""
    checks.check(isinstance(name, str) and name.isidentifier() and name != "all",
                 f"declare_group: name must be an identifier other than 'all', got {name!r}")
    GROUPS[name] = description


declare_group("main", "the agents of paper §5.1: every reproduce.py run trains them")
declare_group("ablation", "the variants of HRL the diagnosis of its short cycles trains: trained when "
                          "--agents names them")
declare_group("grid", "the best-shot grid: around each learner family, the settings that speed trimmed "
                      "(updates per env step, network width), scored on validation scenarios; trained when "
                      "--agents names them")
declare_group("other", "any other agent (the default of register): trained when --agents names it")


@dataclass(frozen=True)
class AgentSpec:
    """One agent of the comparison. ``register`` adds one; every consumer reads :data:`REGISTRY`.

    family         "flat" (one learner sets enable flags and setpoints every step), "two-level" (an HLA
                   and an LLA, paper §4.3) or "fixed" (a non-learning reference controller of baselines.py)
    label, color   how tables and figures name and draw it
    description    one line for --help and the README's tables
    preset         the ``agents.PRESETS`` entry of the flat agent or of the LLA (None if fixed)
    hla_preset     the HLA's preset (two-level only)
    step_goal      two-level: True if the HLA picks a step goal k (HRL), False if it acts every
                   ``AgentConfig.marl_period`` steps (MARL)
    config         AgentConfig fields this agent sets (a variant's goal set, its HLA reward, ...)
    learner_overrides, hla_learner_overrides   LearnerConfig overrides of the flat agent or LLA, and of
                   the HLA (AgentConfig's fields of those names)
    measured_s     {(profile, part): core-seconds of one training} measured on this project's machine
                   (docs/RESULTS_default_run.md, Timings); without one, the estimate is printed as such
    display        its place among its family in tables and figures (None: after the others of its family)
    group          a name of GROUPS: "main" (every run trains it), "ablation" (a variant of HRL of the
                   diagnosis) or "other" (the default: trained when --agents names it)
    compared_with  the agents whose task return this one's is compared with, P(it > each), in the run's
                   results (the paper's own comparisons are claims.RETURN_PAIRS)
    updates_factor what its every learner's updates per step are multiplied by, after the profile's and
                   its own config's (1: as set; the best-shot grid's points: 4 and 8)
    make           fixed only: callable(plant, scenario, reward) -> a controller
    order          its registration index (set by ``register``)
    The dict-like fields are stored as sorted tuples of pairs, so an AgentSpec is hashable (``dict()`` of one
    is the dict); the properties ``config_overrides`` and ``measured`` give those two as dicts.
    """

    name: str
    family: str
    label: str
    color: str
    description: str = ""
    preset: str | None = None
    hla_preset: str | None = None
    step_goal: bool = False
    config: tuple = ()
    learner_overrides: tuple = ()
    hla_learner_overrides: tuple = ()
    measured_s: tuple = ()
    display: float | None = None
    group: str = "other"
    compared_with: tuple = ()
    make: object = None
    order: int = 0
    updates_factor: float = 1.0

    @property
    def learned(self) -> bool:
        return self.family != "fixed"

    config_overrides = property(lambda self: dict(self.config))
    measured = property(lambda self: dict(self.measured_s))

    def learner_presets(self) -> dict:
        """The agents.PRESETS name each LearnerConfig override dict is applied to (a learned agent):
        {"learner_overrides": the flat agent's or the LLA's, "hla_learner_overrides": the HLA's
        (two-level only)}."""
        if self.family == "flat":
            return {"learner_overrides": self.preset}
        return ({"learner_overrides": self.preset, "hla_learner_overrides": self.hla_preset} if self.learned
                else {})

    def training_facts(self) -> dict:
        """What of this entry shapes a training beyond its AgentConfig (which holds the overrides): in every
        training key, so that an agent registered again with other facts is trained again."""
        return {"family": self.family, "preset": self.preset, "hla_preset": self.hla_preset,
                "step_goal": self.step_goal}


REGISTRY: dict = {}      # name -> AgentSpec, in registration order (the order agents are trained)


def _pairs(mapping, what: str) -> tuple:
    checks.check(mapping is None or isinstance(mapping, dict),
                 f"register: {what} must be a dict, got {mapping!r}")
    return tuple(sorted((mapping or {}).items(), key=lambda item: str(item[0])))


def register(name: str, family: str, label: str, color: str, description: str = "", preset: str | None = None,
             hla_preset: str | None = None, step_goal: bool = False, config: dict | None = None,
             learner_overrides: dict | None = None, hla_learner_overrides: dict | None = None,
             measured_s: dict | None = None,
             display: float | None = None, group: str = "other", compared_with: tuple = (),
             make=None, updates_factor: float = 1.0) -> AgentSpec:
    """Add an agent to :data:`REGISTRY` (the fields: :class:`AgentSpec`); every value is checked, the
    LearnerConfig overrides by building the learner's config, so a bad entry raises ValueError here, not in
    training (its AgentConfig overrides are checked by AgentConfig, when ``hvac_hrl.training_config``
    builds one)."""
    checks.check(isinstance(name, str) and name.isidentifier(),
                 f"register: name must be an identifier, got {name!r}")
    checks.check_choice("register: family", family, FAMILIES)
    checks.check_choice("register: group", group, tuple(GROUPS))
    if family != "fixed":
        checks.check_choice("register: preset", preset, tuple(agents.PRESETS))
    if family == "two-level":
        checks.check_choice("register: hla_preset", hla_preset, tuple(agents.PRESETS))
    checks.check(family != "fixed" or callable(make),
                 "register: a fixed agent needs make(plant, scenario, reward)")
    checks.check(display is None or checks.is_real(display),
                 f"register: display must be a number, got {display!r}")
    checks.check(isinstance(compared_with, (tuple, list)) and all(isinstance(a, str) and a != name
                                                                   for a in compared_with),
                 f"register: compared_with must be a tuple of other agents' names, got {compared_with!r}")
    checks.check(checks.is_real(updates_factor) and 0 < updates_factor <= MAX_UPDATES_FACTOR,
                 f"register: updates_factor must be in (0, {MAX_UPDATES_FACTOR:g}], got {updates_factor!r}")
    entry = AgentSpec(name, family, label, color, description, preset, hla_preset, bool(step_goal),
                      _pairs(config, "config"),
                      _pairs(learner_overrides, "learner_overrides"),
                      _pairs(hla_learner_overrides, "hla_learner_overrides"),
                      _pairs(measured_s, "measured_s"), display, group, tuple(compared_with), make,
                      REGISTRY[name].order if name in REGISTRY else len(REGISTRY), float(updates_factor))
    try:
        for what, preset_ in entry.learner_presets().items():   # with the default profile's in place
            overrides = {**PROFILES["default"].learner, **dict(getattr(entry, what))}
            check_learner_overrides(what, preset_, overrides)
    except ValueError as error:
        raise ValueError(f"register({name!r}): {error}") from None
    REGISTRY[name] = entry
    return entry


def spec(name: str) -> AgentSpec:
    """The registry entry of ``name``; a ValueError names the registered agents otherwise."""
    if name not in REGISTRY:
        raise ValueError(f"agent must be one of {tuple(REGISTRY)}, got {name!r}")
    return REGISTRY[name]


def learned_agents(group: str | None = None) -> tuple:
    """The learned agents (flat and two-level) in registration order; ``group`` (a name of GROUPS): only
    those of that group."""
    if group is not None:
        checks.check_choice("group", group, tuple(GROUPS))
    return tuple(name for name, s in REGISTRY.items() if s.learned and group in (None, s.group))


def fixed_agents() -> tuple:
    """The reference controllers that do not learn, in registration order."""
    return tuple(name for name, s in REGISTRY.items() if not s.learned)


def return_pairs() -> tuple:
    """(x, y) for every registered agent x and each agent y of its ``compared_with``, in registration order:
    the probabilities P(x > y in task return) a run reports beside the paper's own."""
    return tuple((name, other) for name, s in REGISTRY.items() for other in s.compared_with)


def label(agent: str) -> str:
    """How tables and figures name an agent: its entry's label; a name the registry does not hold (one a
    sibling run registered) as is."""
    return REGISTRY[agent].label if agent in REGISTRY else agent


def display_order() -> tuple:
    """Every agent in the order tables and figures show them: by family (FAMILIES), then its ``display``
    (an entry without one after those with), then registration order."""
    key = lambda s: (FAMILIES.index(s.family), math.inf if s.display is None else s.display, s.order)
    return tuple(s.name for s in sorted(REGISTRY.values(), key=key))


def check_learner_overrides(name: str, preset: str, overrides: dict):
    """Raise ValueError (naming ``AgentConfig.<name>``) unless ``overrides`` make a valid LearnerConfig of
    ``preset``; agents.LearnerConfig's own checks judge the values (sizes are the agent's to set)."""
    fields_ = {f.name for f in dataclasses.fields(agents.LearnerConfig)} - set(agents.SET_BY_THE_CALLER)
    unknown = sorted(set(overrides) - fields_, key=str)
    checks.check(not unknown, f"AgentConfig.{name} has keys {unknown} that are not agents.LearnerConfig "
                               f"fields (preset, obs_dim and action_dim are set by the agent)")
    try:
        agents.LearnerConfig(preset=preset, **dict(agents.PRESETS[preset], **overrides))
    except ValueError as error:
        raise ValueError(f"AgentConfig.{name}: {error}") from None


# ---------------------------------------------------------------------------
# Training profiles: the one source of truth for what reproduce.py and the command line train
# ---------------------------------------------------------------------------
QUICK_LEARNER = dict(critic_hidden=(32, 32), policy_hidden=(32, 32), batch_size=64, min_replay=256)
LIMITED_LEARNER = dict(min_replay=256)  # 28 days hold only ~1,300 HLA decisions: start learning from 256
PARTS = ("main", "limited")             # the two parts of a profile (Profile.budget)


@dataclass(frozen=True)
class Profile:
    """A training budget for every agent of the pipeline; ``training_settings`` turns it into one training.

    Two parts: "main" (the agents of paper §5.4, Fig. 3-8) and "limited" (§5.5, Fig. 9: 28 days).
    """

    steps: int                       # env steps per main training (every agent the same)
    num_envs: int                    # buildings per training round, main part
    updates_per_step: float          # learner updates per vector step (flat agent, LLA), main part
    hla_updates_per_step: float      # HLA updates per vector step (capped at the part's updates_per_step)
    limited_envs: int                # buildings per round, limited part
    limited_updates_per_step: float  # learner updates per vector step, limited part
    train_seeds: int                 # training seeds per agent and part (0, 1, ...)
    eval_seeds: int                  # evaluation episodes, seeds EVAL_SEED_BASE, EVAL_SEED_BASE + 1, ...
    learner: dict = field(default_factory=dict)          # LearnerConfig overrides (both levels), main part
    limited_learner: dict = field(default_factory=dict)  # LearnerConfig overrides (both levels), limited part
    limited_steps: int | None = LIMITED_STEPS            # env steps of a limited training; None: ``steps``
    estimate_s_per_step: float = 6e-4  # core-seconds per env step printed for an agent with no measured time
                                       # (AgentSpec.measured_s), labelled as an estimate: the slowest
                                       # measured agent's rate on this project's machine, rounded up
    snapshots: tuple = ()            # env steps below ``steps`` at which a main training also saves itself
                                     # (hvac_hrl.train's snapshots): each the training of that many steps,
                                     # evaluated as one, for the budget curves (Figs. 14-15); () none

    def __post_init__(self):
        f = "Profile."
        for name in ("learner", "limited_learner"):      # a JSON round trip turns tuples into lists
            checks.check(isinstance(getattr(self, name), dict),
                         f"{f}{name} must be a dict of LearnerConfig overrides, got {getattr(self, name)!r}")
            object.__setattr__(self, name, {k: tuple(v) if isinstance(v, list) else v
                                            for k, v in getattr(self, name).items()})
        checks.check_integer(f + "steps", self.steps, 1, MAX_STEPS)
        for name in ("num_envs", "limited_envs"):
            checks.check_integer(f + name, getattr(self, name), 1, MAX_ENVS)
        checks.check_integer(f + "train_seeds", self.train_seeds, 1, MAX_TRAIN_SEEDS)
        checks.check_integer(f + "eval_seeds", self.eval_seeds, 1, MAX_EVAL_SEEDS)
        for name in ("updates_per_step", "hla_updates_per_step", "limited_updates_per_step"):
            checks.check_number(f + name, getattr(self, name), 0.0, MAX_UPDATES_PER_STEP)
        if self.limited_steps is not None:
            checks.check_integer(f + "limited_steps", self.limited_steps, 1, MAX_STEPS)
        checks.check_number(f + "estimate_s_per_step", self.estimate_s_per_step, 0.0)
        snapshots = tuple(self.snapshots) if isinstance(self.snapshots, (list, tuple)) else self.snapshots
        checks.check(isinstance(snapshots, tuple) and all(checks.is_integer(s) and 1 <= s <= MAX_STEPS
                                                          for s in snapshots)
                     and list(snapshots) == sorted(set(snapshots)),
                     f"{f}snapshots must be increasing distinct env steps in 1..{MAX_STEPS:,}, got "
                     f"{self.snapshots!r}")
        object.__setattr__(self, "snapshots", tuple(int(s) for s in snapshots))

    def budget(self, part: str) -> tuple:
        """(env steps, buildings, learner updates per vector step, LearnerConfig overrides) of ``part``."""
        checks.check_choice("part", part, PARTS)
        if part == "main":
            return self.steps, self.num_envs, self.updates_per_step, self.learner
        steps = self.steps if self.limited_steps is None else self.limited_steps
        return steps, self.limited_envs, self.limited_updates_per_step, self.limited_learner


_DEFAULT_PROFILE = Profile(steps=200_000, num_envs=32, updates_per_step=UPDATES_PER_STEP,
                           hla_updates_per_step=HLA_UPDATES_PER_STEP, limited_envs=8,
                           limited_updates_per_step=UPDATES_PER_STEP, train_seeds=5, eval_seeds=20,
                           learner={}, limited_learner=LIMITED_LEARNER)
PROFILES = {
    # what the project's results come from (README): 5 training seeds of every agent in about half an hour
    # on 2 cores (reproduce.py prints its estimate from the agents' measured times before training)
    "default": _DEFAULT_PROFILE,
    # the same pipeline on a tiny budget, small networks, the limited part as long as the main one:
    # a smoke test, not a result (a training takes a second or two: 1e-3 s a step, rounded up)
    "quick": Profile(steps=2 * 8 * EPISODE_STEPS, num_envs=8, updates_per_step=1.0,
                     hla_updates_per_step=1.0, limited_envs=8, limited_updates_per_step=1.0, train_seeds=1,
                     eval_seeds=3, learner=QUICK_LEARNER, limited_learner=QUICK_LEARNER, limited_steps=None,
                     estimate_s_per_step=1e-3, snapshots=(8 * EPISODE_STEPS,)),   # after its first round
    # the paper's budget: 1M env steps per training (paper Fig. 3), otherwise the default profile; each main
    # training saved on its way at 100k, 200k (the default profile's: its checkpoint, reused), 400k and 700k,
    # the points of the budget curve (issue 36)
    "paper": dataclasses.replace(_DEFAULT_PROFILE, steps=1_000_000,
                                 snapshots=(100_000, 200_000, 400_000, 700_000)),
}


def training_settings(agent: str, profile: str | Profile = "default", part: str = "main") -> tuple:
    """The AgentConfig fields and env-step budget of one training of a profile: (fields, env_steps);
    ``hvac_hrl.training_config`` builds the AgentConfig of them.

    The order in which settings apply, each later one winning (the one place it is written):
        LearnerConfig: the preset (agents.PRESETS) < the HLA's own choice (hvac_hrl.HLA_LEARNER, the HLA
                       only, applied when the learner is built) < the profile's (Profile.learner: sizes for
                       its budget) < the agent's (AgentSpec.learner_overrides, hla_learner_overrides:
                       what makes a variant what it is, under every profile);
        AgentConfig:   its defaults < the profile's budget (buildings, updates per step) < the agent's
                       (AgentSpec.config); then the updates per step (the HLA's too) times the agent's
                       AgentSpec.updates_factor.

    Args:
        agent: a learned agent of REGISTRY (learned_agents()).
        profile: a name in PROFILES, or a Profile (e.g. one with reproduce's --steps override).
        part: "main" (paper §5.4) or "limited" (§5.5: 28 days, or the profile's steps if its
            ``limited_steps`` is None).
    Raises:
        ValueError naming the argument and its allowed values.
    """
    checks.check_choice("agent", agent, learned_agents())
    if not isinstance(profile, Profile):
        checks.check_choice("profile", profile, tuple(PROFILES))
        profile = PROFILES[profile]
    steps, envs, updates, learner_overrides = profile.budget(part)
    entry = spec(agent)
    budget = dict(num_envs=envs, updates_per_step=updates,
                  hla_updates_per_step=min(updates, profile.hla_updates_per_step))
    fields_ = dict(agent=agent, **{**budget, **entry.config_overrides},
                   learner_overrides={**learner_overrides, **dict(entry.learner_overrides)},
                   hla_learner_overrides={**learner_overrides, **dict(entry.hla_learner_overrides)})
    if entry.updates_factor != 1.0:                      # the grid's points: x4, x8 of whatever is set
        scaled = ("updates_per_step", "hla_updates_per_step") if entry.family == "two-level" else \
            ("updates_per_step",)
        for name in scaled:
            fields_[name] *= entry.updates_factor
    return fields_, steps


def training_rounds(env_steps: int, num_envs: int, episode_steps: int = EPISODE_STEPS) -> int:
    """Rounds of episodes a training of ``env_steps`` runs: whole episodes of ``num_envs`` buildings side by
    side, rounded up (the one rounding rule of a training's budget)."""
    return -(-int(env_steps) // (num_envs * episode_steps))


def trained_steps(env_steps: int, num_envs: int, episode_steps: int = EPISODE_STEPS) -> int:
    """Env steps a training of ``env_steps`` really runs: ``training_rounds`` x buildings x episode."""
    return training_rounds(env_steps, num_envs, episode_steps) * num_envs * episode_steps


def training_code() -> str:
    """The code hash of TRAINING_CODE that names trainings (files.code_hash, the register calls left out)."""
    return files.code_hash(TRAINING_CODE, skip_calls=TRAINING_CODE_SKIPS)


def training_key(agent: str, part: str, seed: int, steps: int, config, sim_configs: dict, code: str) -> str:
    """The name a training is saved under, ``<agent>_<part>_seed<S>_<hash>``: the hash of everything that
    defines it (the agent's registry facts and AgentConfig, the budget, the seed, the plant, scenario and
    reward, and ``code``, a files.code_hash of TRAINING_CODE), so that a training of other settings never
    takes its place, and reproduce.py and the command line name the same training alike."""
    payload = {"agent": agent, "facts": spec(agent).training_facts(), "steps": int(steps), "seed": int(seed),
               "config": config, "sim": sim_configs, "code": code}
    return f"{agent}_{part}_seed{seed}_{files.digest(payload)}"


TRAINING_FILES = ("*.npz", "*_log.json")   # the patterns of training_files' names


def training_files(folder: str, key: str) -> tuple:
    """The two files of the training saved under ``key`` in ``folder``, the one place their names are made:
    (the controller, ``<key>.npz``; its training log, ``<key>_log.json``)."""
    return os.path.join(folder, key + ".npz"), os.path.join(folder, key + "_log.json")


def is_trained(folder: str, key: str, check_log=None) -> bool:
    """Whether both files of the training ``key`` are in ``folder``, saved under that key and matching their
    checksums (the log passing ``check_log`` too), without building its learners. Raises files.StaleFile
    saying what is wrong with a file that is there but not that training (a log missing beside its
    checkpoint too); False if the checkpoint is missing (the checkpoint is written last)."""
    checkpoint, log = training_files(folder, key)
    if not os.path.lexists(checkpoint):
        return False
    files.load_keyed_npz(checkpoint, key)
    files.read_keyed_json(log, key, check_log)
    return True


# ---------------------------------------------------------------------------
# The agents of the comparison (paper §5.1): one register call each
# ---------------------------------------------------------------------------
def _heuristic(plant, scenario, reward):
    """The heuristic building-operator policy (paper §5.1)."""
    return baselines.HeuristicPolicy(plant, reward)


def _energy_optimal(plant, scenario, reward):
    """The least energy (to within baselines.ENERGY_TIE_KWH) with at least one hand-over, its time searched
    where that is defined (paper §5.3: both chillers should run)."""
    n, n_d = plant.n_chillers, reward.n_desired
    return baselines.EnergyOptimalController(plant, scenario, reward, handover=True,
                                             handover_search=0 < n_d < n <= 2 * n_d)


# Measured core-seconds of one training on one core, by (profile, part): this project's 2-core x86_64 machine,
# the means over training seeds in the Timings of docs/RESULTS_default_run.md and
# docs/RESULTS_paper_budget.md.
register("hbp", "fixed", "HBP", "#7f7f7f", "the heuristic building-operator policy (paper §5.1)", display=0,
         group="main", make=_heuristic)
register("optimal", "fixed", "Energy-optimal (perfect knowledge)", "#000000",
         "the least energy with no violation and n_e = n_d, by dynamic programming (ours)", display=1,
         group="main", make=_energy_optimal)
register("dmpo", "flat", "DMPO", "#1f77b4", "a flat DMPO agent: enable flags and setpoints every step (§5.1)",
         preset="dmpo", display=2, group="main",
         measured_s={("default", "main"): 95, ("default", "limited"): 14, ("paper", "main"): 488,
                     ("paper", "limited"): 15})
register("ddpg", "flat", "DDPG", "#8c564b", "a flat DDPG agent (§5.1)", preset="ddpg", display=1,
         group="main", measured_s={("default", "main"): 34, ("default", "limited"): 5})
register("d4pg", "flat", "D4PG", "#9467bd", "a flat D4PG agent (§5.1)", preset="d4pg", display=0,
         group="main", measured_s={("default", "main"): 46, ("default", "limited"): 6})
register("marl", "two-level", "MARL", "#ff7f0e",
         "the same two agents, the chillers decided every hour (§5.1)", preset="dmpo",
         hla_preset="dmpo_discrete", display=0, group="main",
         measured_s={("default", "main"): 106, ("default", "limited"): 15})
register("hrl", "two-level", "HRL", "#2ca02c",
         "high/low-level agents, the HLA picks chillers and a step goal (paper §4.3)", preset="dmpo",
         hla_preset="dmpo_discrete", step_goal=True, display=1, group="main",
         measured_s={("default", "main"): 115, ("default", "limited"): 15, ("paper", "main"): 614,
                     ("paper", "limited"): 18})


# ---------------------------------------------------------------------------
# Beyond the paper: SAC, the flat learner a user would pick instead (issue 34's best shot)
# ---------------------------------------------------------------------------
# The paper has no SAC (§5.1 compares DMPO, DDPG, D4PG, MARL and HBP). Group "other": trained only when
# --agents names it.
register("sac", "flat", "SAC", "#c49c94",
         "a flat SAC agent (Haarnoja et al. 2018; not in the paper: the baseline a user would pick instead)",
         preset="sac", compared_with=("dmpo", "marl"))
# SAC at Stable-Baselines3's defaults (SB3 2.x SAC: 256 x 256, Adam 3e-4 (the sac preset's), batch 256,
# gamma 0.99, one update per env step, one env, replay 1M, learning_starts 100, 1-step, tau 0.005, no gradient
# clipping, the 144-step time limit bootstrapped as SB3's replay does with a truncation), on the task's raw
# R(t) (SB3 is given no scale); train it with --steps 100000 (docs/USING_WITH_SB3.md's budget).
register("sac_sb3", "flat", "SAC (SB3's settings)", "#dbdb8d",
         "flat SAC at Stable-Baselines3's default settings (not in the paper: the cross-check of sac)",
         preset="sac", compared_with=("dmpo", "marl"),
         config={"num_envs": 1, "updates_per_step": 1.0, "reward_scale": 1.0, "bootstrap_at_horizon": True},
         learner_overrides={"critic_hidden": (256, 256), "policy_hidden": (256, 256), "batch_size": 256,
                            "gamma": 0.99, "n_step": 1, "replay_size": 1_000_000,
                            # SB3's learning_starts; updates begin once replay holds a batch, at env step
                            # 288 here (transitions are stored per 144-step episode)
                            "min_replay": 100,
                            # SB3 clips no gradient: agents.py's largest bound, far above the norms
                            # measured on this task (critic ~1,500 after 2,000 steps), where the other
                            # presets' 40 would scale every step
                            "clip_norm": 1e6})


# ---------------------------------------------------------------------------
# The variants of HRL that the diagnosis of its short cycles trains (README, "Why HRL short-cycles")
# ---------------------------------------------------------------------------
# Each is the paper's HRL (the "hrl" entry: DMPO for the LLA, discrete MPO for the HLA, a learned step goal)
# with one thing changed, named for it. They are in group "ablation": reproduce.py trains them only when
# --agents names them (--agents ablation names them all). The letters are those of the diagnosis's
# hypotheses:
#     a  the goal set: without its short goals
#     b  the HLA's SMDP target and horizon cut: its policy loss at the horizon states too (ACME's choice)
#     c  what the HLA is paid: R(t), the temperature term included, instead of the paper's R_HLA
#     d  exploration and trust region: ACME's categorical MPO duals and bound instead of ours
#     e  the LLA across option boundaries: without the goal inputs; n-step transitions cut at decisions
#     f  the HLA's update ratio: per transition it stores (ACME's samples per insert) instead of per step
# Their entries carry no measured time: reproduce.py prints their estimate from the profile.
HRL = dict(family="two-level", preset="dmpo", hla_preset="dmpo_discrete", step_goal=True, group="ablation",
           compared_with=("marl", "hrl"))
TASK_TERMS = ("balance", "onoff", "power", "temperature")   # R(t)'s four terms (AgentConfig.hla_terms checks
                                                            # them against hvac_hrl.TASK_TERMS)

# ACME's categorical MPO (acme/agents/jax/mpo, CategoricalPolicyLossConfig): log-temperature (our eta's) and
# log-alpha parameters start at 3 and the KL bound is 0.0025 (ours: 10, 10 and 0.01; docs/DEVIATIONS.md,
# deviation 18).
ACME_CATEGORICAL_DUALS = {"init_eta_param": 3.0, "init_alpha_mean_param": 3.0,
                          "epsilon_policy": 0.0025}
ACME_SAMPLES_PER_INSERT = 32.0       # ACME's samples per insert (its MPO and D4PG configs)

register("hrl_goals12", label="HRL, goals 1-4 h", color="#17becf",
         description="(a) HRL with step goals 12, 24, 48 (1, 2, 4 h): no goal shorter than MARL's hour",
         config={"step_goals": (12, 24, 48)}, **HRL)
register("hrl_goals6", label="HRL, goals 30 min-4 h", color="#9edae5",
         description="(a) HRL with step goals 6, 12, 24, 48 (30 min .. 4 h)",
         config={"step_goals": (6, 12, 24, 48)}, **HRL)
register("hrl_policy_at_horizon", label="HRL, policy at horizon", color="#bcbd22",
         description="(b) HRL whose HLA applies its policy loss at horizon states too "
                     "(policy_on_terminal=True, ACME's)",
         hla_learner_overrides={"policy_on_terminal": True}, **HRL)
register("hrl_paid_task", label="HRL, HLA paid R(t)", color="#d62728",
         description="(c) HRL whose HLA is paid the task reward R(t), temperature term included",
         config={"hla_terms": TASK_TERMS}, **HRL)
register("hrl_acme_duals", label="HRL, ACME's HLA duals", color="#e377c2",
         description="(d) HRL whose HLA starts its duals and bounds its KL as ACME's categorical MPO does",
         hla_learner_overrides=ACME_CATEGORICAL_DUALS, **HRL)
register("hrl_lla_no_goal", label="HRL, LLA blind to goal", color="#aec7e8",
         description="(e) HRL whose LLA does not observe the step goal and the steps left",
         config={"lla_goal_inputs": False}, **HRL)
register("hrl_lla_cut", label="HRL, LLA cut at decisions", color="#c5b0d5",
         description="(e) HRL whose LLA's n-step transitions stop at the HLA's next decision",
         config={"lla_cut_at_decisions": True}, **HRL)
register("hrl_hla_per_insert", label="HRL, HLA updates per insert", color="#ffbb78",
         description=f"(f) HRL whose HLA updates {ACME_SAMPLES_PER_INSERT:g} samples per transition it "
                     "stores",
         config={"hla_samples_per_insert": ACME_SAMPLES_PER_INSERT}, **HRL)
# Two of the fixes the single changes found, together (README, "Why HRL short-cycles"):
register("hrl_paid_goals12", label="HRL, paid R(t), goals 1-4 h", color="#8b0000",
         description="(a + c) HRL with step goals 12, 24, 48 whose HLA is paid R(t)",
         config={"step_goals": (12, 24, 48), "hla_terms": TASK_TERMS}, **HRL)
register("hrl_goals12_updates4", label="HRL, goals 1-4 h, 4 HLA updates", color="#006d77",
         description="(a + f) HRL with step goals 12, 24, 48 whose HLA updates 4 times a step, as the LLA "
                     "does",
         config={"step_goals": (12, 24, 48), "hla_updates_per_step": 4.0}, **HRL)


# ---------------------------------------------------------------------------
# The best-shot grid: each learner family at the settings that speed trimmed
# ---------------------------------------------------------------------------
# Our learners were sized for speed: one update per 8 env steps (4 per vector step of 32 buildings; ACME's
# MPO and D4PG: samples per insert 32, i.e. one batch of 256 per 8 inserts; SB3's SAC: one per step) and
# 64 x 64 networks (ACME: 512-512-256 critics, 256 x 3 policies). A grid point is a base agent with its
# every learner's updates per step multiplied (AgentSpec.updates_factor: x4, one update per 2 env steps at
# the default and paper profiles' 32 buildings; x8, one per env step; the two levels keep their ratio; the
# limited part's and the quick profile's updates are multiplied alike) and every network's two hidden
# layers 64 or 256 wide. Each point is scored on the validation scenarios (reproduce.py --validation); the
# point a family scores best there is then trained on more seeds and reported on the evaluation scenarios.
# (x1, width 64) is the base agent itself.
GRID_FACTORS = (1, 4, 8)
GRID_WIDTHS = (64, 256)


def register_grid(bases: tuple, points: tuple) -> tuple:
    """Register each grid point (factor, width) of each base agent: ``<base>_x<factor>_w<width>``, group
    "grid", the learned agent ``base`` with its updates per step multiplied by ``factor`` (GRID_FACTORS; the
    flat learner's, or the LLA's and the HLA's) and every network's two hidden layers ``width`` wide
    (GRID_WIDTHS). Returns the names."""
    names = []
    for base in bases:
        entry = spec(base)
        checks.check(entry.learned, f"register_grid: base must be a learned agent, got {base!r}")
        for factor, width in points:
            checks.check(factor in GRID_FACTORS and width in GRID_WIDTHS and (factor, width) != (1, 64),
                         f"register_grid: a point must be (factor in {GRID_FACTORS}, width in "
                         f"{GRID_WIDTHS}), not (1, 64) (the base itself), got {(factor, width)!r}")
            widths = {"critic_hidden": (width, width), "policy_hidden": (width, width)}
            levels = {"learner_overrides": {**dict(entry.learner_overrides), **widths}}
            if entry.family == "two-level":
                levels["hla_learner_overrides"] = {**dict(entry.hla_learner_overrides), **widths}
            words = f"{factor}x updates, width {width}"
            names.append(register(f"{base}_x{factor}_w{width}", entry.family, f"{entry.label}, {words}",
                                  entry.color, f"{base} at {words} (the best-shot grid)", preset=entry.preset,
                                  hla_preset=entry.hla_preset, step_goal=entry.step_goal,
                                  config=entry.config_overrides, group="grid", compared_with=(base,),
                                  updates_factor=factor, **levels).name)
    return tuple(names)


def grid_point(agent: str) -> tuple | None:
    """(base, updates factor, width) of a point of the grid (register_grid), None for any other name."""
    entry = REGISTRY.get(agent)
    if entry is None or entry.group != "grid":
        return None
    width = dict(entry.learner_overrides)["critic_hidden"][0]
    return entry.compared_with[0], int(entry.updates_factor), int(width)


def grid_help() -> str:
    """The grid's points in one sentence, for a --help (listing each would bury the other agents)."""
    bases = dict.fromkeys(spec(name).compared_with[0] for name in learned_agents("grid"))
    return (f"the best-shot grid's {len(learned_agents('grid'))} points (group grid), named "
            f"<base>_x<factor>_w<width>: base {', '.join(bases)}; its updates per step times 4 or 8, or 1; "
            "two hidden layers of 64 or 256; registry.py's register_grid calls declare which")


# The declared grid (docs/RESULTS.md, "The best-shot grid"): for every family (x4, 64) and (x1, 256); for
# SAC, the cheapest update, also (x8, 64) (its (x8, 256) is sac_sb3's SB3 settings). Cut from 3 x 2 at every
# family to fit about 8 hours of 2 cores (3 seeds, two tasks) by one measured training of each point
# (bench.py --only train_200k): (x8, 64) is 6-8 default trainings, (x4, 256) 13-18, (x8, 256) 25-36.
register_grid(("dmpo", "sac", "d4pg", "marl", "hrl", "hrl_goals12_updates4"), ((4, 64), (1, 256)))
register_grid(("sac",), ((8, 64),))
