"""The paper's method (§4.3) and its learned comparisons (§5.1) on our simulator: train and evaluate.

Agents (``--agent``):
    hrl    a high-level agent (HLA, discrete MPO) picks the chillers' enable pattern and a step goal k,
           the number of 5-minute steps the low-level agent (LLA, DMPO) then sets the setpoints for;
    marl   the same two agents, but the HLA picks the pattern on a fixed cadence of 12 steps (1 hour);
    dmpo, ddpg, d4pg   one flat agent that sets enable flags and setpoints every step.

Rewards (paper §4.3, built from the env's ``info["reward_terms"]``, never recomputed):
    R_HLA = alpha_h h^lambda_h - alpha_o 1(n_e != n_d) + alpha_p p^lambda_p     (balance + onoff + power)
    R_LLA = alpha_p p^lambda_p - alpha_c c^lambda_c                              (power + temperature)
    flat agents: the task reward R(t), all four terms.

What is inside, in reading order (the order of paper §4.3):
    1. The agent registry (``AgentSpec``, ``register``, ``REGISTRY``): per agent its kind (flat, two-level,
       fixed), learner presets, whether the HLA picks a step goal (HRL) or acts every hour (MARL), label
       and colour. A new agent is one ``register`` call.
    2. ``AgentConfig``: how an agent is built and trained, with the reward scales and their derivation;
       ``Profile``, ``PROFILES``, ``training_config``: the budgets of ``reproduce.py`` and of the command
       line, one source of truth.
    3. The reward split (``hla_reward``, ``lla_reward``, ``task_reward``) and the horizon rule
       (``horizon_discount``), said once for every agent.
    4. The two-level decision: ``Options`` (what each building's HLA decided), ``OptionRecorder`` (an open
       option closed into one SMDP transition), ``two_level_action`` (one step of the hierarchy).
    5. Training, one block: the update schedule and ``Trajectory`` (the n-step block of the flat agents
       and the LLA), then ``train`` -> ``train_flat`` or ``train_two_level`` (-> ``_two_level_episode``).
    6. After the method: controllers (``FlatController``, ``HierarchicalController``), checkpoints
       (``save_controller``, ``load_controller``) and the command line (``main``).
    Evaluation (episodes, traces, every metric) is ``baselines.evaluate``: one definition for learned and
    fixed controllers.

Command line (trains exactly ``training_config(AGENT, PROFILE, PART)``):
    python hvac_hrl.py --agent hrl --profile default --seed 0 --out runs/
"""
from __future__ import annotations

# Plumbing, run as a script only: one BLAS thread per process (our matrices are small, more threads
# only contend for the cores). OpenBLAS reads this when numpy is imported, so it must come first.
if __name__ == "__main__":
    import os as _os
    _os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import dataclasses
import json
import math
import os
import sys
import tempfile
import time
import zipfile
from dataclasses import dataclass, field

import numpy as np
from tqdm import tqdm

import agents
import baselines
import sim

STEP_GOALS = (1, 3, 6, 12, 24, 48)   # 5 min .. 4 h (paper §4.3); a coarse set that includes 1 and 48
MARL_PERIOD = 12                     # paper §5.1: the MARL high-level agent acts every hour
MAX_GOAL = 48                        # 4 h, the scale of the LLA's step-goal inputs
UPDATES_PER_STEP = 4.0               # learner updates per vector step of 32 buildings (the default profile)
HLA_UPDATES_PER_STEP = 1.0           # the HLA's: it stores one transition per decision, not per step
# The HLA's own LearnerConfig choices, under AgentConfig.hla_learner (which may override them): up to a
# third of its next states are horizon states, which it leaves out of its policy loss (README deviation 12; see
# agents.LearnerConfig.policy_on_terminal). The general dmpo_discrete preset keeps ACME's choice.
HLA_LEARNER = {"policy_on_terminal": False}
EVAL_SEED_BASE = 10_000              # evaluation scenarios are seeds 10,000.. ; training draws its own
LIMITED_STEPS = 28 * 24 * 12         # paper §5.5: 28 simulated days of 5-minute steps = 8,064
# An upper bound on learner updates per vector step, to catch typos (1e300 would never end): 256 x the
# default profile's 4; a DMPO update takes ~3.5 ms here (README, Speed), so 1,024 updates ~ 3.6 s a step.
MAX_UPDATES_PER_STEP = 1024.0
# Command-line bounds that catch typos before any work: 100 x the paper's 1M env steps per training (Fig. 3;
# ~14 h of one core at ~2,000 steps/s, README, Speed), and 1,024 buildings side by side (bench.py's largest
# batch; the env and replay arrays grow with it, and 1e11 buildings end in a MemoryError).
MAX_STEPS = 100_000_000
MAX_ENVS = 1024
_SET_BY_THE_AGENT = {"kind", "obs_dim", "action_dim"}   # LearnerConfig fields the agent sets, not its overrides


# ---------------------------------------------------------------------------
# The agent registry: one entry per agent, read by training, checkpoints and reproduce.py
# ---------------------------------------------------------------------------
KINDS = ("flat", "two-level", "fixed")


@dataclass(frozen=True)
class AgentSpec:
    """One agent of the comparison. ``register`` adds one; every consumer reads :data:`REGISTRY`.

    kind           "flat" (one learner sets enable flags and setpoints every step), "two-level" (an HLA
                   and an LLA, paper §4.3) or "fixed" (a non-learning reference controller of baselines.py)
    learner        the ``agents.make_learner`` preset of the flat agent or of the LLA (None if fixed)
    hla_learner    the HLA's preset (two-level only)
    step_goal      two-level: True if the HLA picks a step goal k (HRL), False if it acts every
                   ``AgentConfig.marl_period`` steps (MARL)
    label, color   how tables and figures name and draw it
    display        its place in tables and figures (ascending)
    make           fixed only: callable(plant, scenario, reward) -> a controller
    """

    name: str
    kind: str
    label: str
    color: str
    display: int
    learner: str | None = None
    hla_learner: str | None = None
    step_goal: bool = False
    make: object = None

    @property
    def learned(self) -> bool:
        return self.kind != "fixed"


REGISTRY: dict = {}      # name -> AgentSpec, in registration order (the order agents are trained)


def register(name: str, kind: str, label: str, color: str, learner: str | None = None,
             hla_learner: str | None = None, step_goal: bool = False, make=None,
             display: int | None = None) -> AgentSpec:
    """Add an agent to :data:`REGISTRY` (see :class:`AgentSpec`); ``display`` defaults to after every other."""
    if kind not in KINDS:
        raise ValueError(f"register: kind must be one of {KINDS}, got {kind!r}")
    if kind != "fixed" and learner not in agents.PRESETS:
        raise ValueError(f"register: learner must be one of {sorted(agents.PRESETS)}, got {learner!r}")
    if kind == "two-level" and hla_learner not in agents.PRESETS:
        raise ValueError(f"register: hla_learner must be one of {sorted(agents.PRESETS)}, got {hla_learner!r}")
    if kind == "fixed" and not callable(make):
        raise ValueError("register: a fixed agent needs make(plant, scenario, reward) -> controller")
    if display is None:
        display = max((s.display for s in REGISTRY.values()), default=-1) + 1
    spec = AgentSpec(name, kind, label, color, display, learner, hla_learner, bool(step_goal), make)
    REGISTRY[name] = spec
    return spec


def spec(name: str) -> AgentSpec:
    """The registry entry of ``name``; a ValueError names the registered agents otherwise."""
    if name not in REGISTRY:
        raise ValueError(f"agent must be one of {tuple(REGISTRY)}, got {name!r}")
    return REGISTRY[name]


def learned_agents() -> tuple:
    """The learned agents (flat and two-level), in registration order."""
    return tuple(name for name, s in REGISTRY.items() if s.learned)


def fixed_agents() -> tuple:
    """The reference controllers that do not learn, in registration order."""
    return tuple(name for name, s in REGISTRY.items() if not s.learned)


def display_order() -> tuple:
    """Every agent in the order tables and figures show them."""
    return tuple(sorted(REGISTRY, key=lambda name: REGISTRY[name].display))


def _energy_optimal(plant, scenario, reward):
    """The least energy with at least one hand-over, its time searched where that is defined
    (paper §5.3: both chillers should run)."""
    n, n_d = plant.n_chillers, reward.n_desired
    return baselines.EnergyOptimalController(plant, scenario, reward, handover=True,
                                             handover_search=0 < n_d < n <= 2 * n_d)


register("hbp", "fixed", "HBP", "#7f7f7f", display=0,
         make=lambda plant, scenario, reward: baselines.HeuristicPolicy(plant, reward))   # paper §5.1
register("optimal", "fixed", "Energy-optimal (perfect knowledge)", "#000000", display=1, make=_energy_optimal)
register("dmpo", "flat", "DMPO", "#1f77b4", learner="dmpo", display=4)                   # paper §5.1
register("ddpg", "flat", "DDPG", "#8c564b", learner="ddpg", display=3)
register("d4pg", "flat", "D4PG", "#9467bd", learner="d4pg", display=2)
register("marl", "two-level", "MARL", "#ff7f0e", learner="dmpo", hla_learner="dmpo_discrete", display=5)
register("hrl", "two-level", "HRL", "#2ca02c", learner="dmpo", hla_learner="dmpo_discrete", step_goal=True,
         display=6)                                                                        # paper §4.3


# ---------------------------------------------------------------------------
# Configuration
# ---------------------------------------------------------------------------
@dataclass
class AgentConfig:
    """How an agent is built and trained. Every field is saved with the controller.

    Reward scales. The critics' categorical support is ACME's [v_min, v_max] = [-150, 150]
    (51 atoms, 6 apart), so rewards are scaled to fit it. The bounds per step follow from
    ``sim.RewardConfig``'s constants: the supply temperature never exceeds the return air
    (75 °F), so c <= 75 - 57 = 18 °F and the temperature term is >= -alpha_c 18^2 = -648; the
    onoff term is >= -alpha_o = -25; power is in (0, alpha_p] = (0, 4]; balance in [0, alpha_h]
    = [0, 30]. So per step R(t) is in [-648 - 25, 30 + 4] = [-673, 34], R_HLA in [-25, 34],
    R_LLA in [-648, 4]. A 144-step return discounted at 0.99 is at most
    sum_{j<144} 0.99^j = 76.5 steps' worth.

    ``lla_reward_scale`` = 0.1 was chosen from the discounted returns of R_LLA that scripted controllers
    earn; README's deviation 11 has the measured table and the short trainings behind it
    (``tests/test_hvac_hrl.py::test_lla_returns_fit_the_support`` checks that they fit the support).
    The flat agents and the HLA use 0.05 (R(t): ~34 per step, ~130 over an episode at most).
    """

    agent: str = "hrl"
    num_envs: int = 32                 # buildings stepped together while training
    updates_per_step: float = UPDATES_PER_STEP          # learner updates per vector step (flat agent, LLA)
    hla_updates_per_step: float = HLA_UPDATES_PER_STEP  # HLA updates per vector step (its transitions are fewer)
    step_goals: tuple = STEP_GOALS     # HRL: the HLA's choices of k
    marl_period: int = MARL_PERIOD     # MARL: steps between the HLA's decisions
    reward_scale: float = 0.05         # flat agents and the HLA: 34 / step -> ~130 over an episode
    lla_reward_scale: float = 0.1      # LLA: the returns of a random LLA with a chiller running fit (above)
    bootstrap_at_horizon: bool = False  # see horizon_discount
    learner: dict = field(default_factory=dict)      # LearnerConfig overrides, flat agent or LLA
    hla_learner: dict = field(default_factory=dict)  # LearnerConfig overrides, HLA

    def __post_init__(self):
        as_tuples = lambda d: {k: tuple(v) if isinstance(v, list) else v for k, v in dict(d).items()}
        for name in ("learner", "hla_learner"):                         # JSON round trip: lists -> tuples
            if not isinstance(getattr(self, name), dict):
                raise ValueError(f"AgentConfig: {name} must be a dict of LearnerConfig overrides, got "
                                 f"{getattr(self, name)!r}")
            setattr(self, name, as_tuples(getattr(self, name)))
        goals = self.step_goals
        if not isinstance(goals, (tuple, list)) or not goals or not all(_is_int(k) for k in goals) \
                or not all(1 <= k <= MAX_GOAL for k in goals) or list(goals) != sorted(set(goals)):
            raise ValueError(f"AgentConfig: step_goals must be a non-empty tuple of distinct integers in "
                             f"1..{MAX_GOAL}, in increasing order, got {goals!r}")
        self.step_goals = tuple(int(k) for k in goals)
        number = lambda x: _is_real(x) and math.isfinite(x)
        checks = [
            (self.agent in learned_agents(), f"agent must be one of {learned_agents()}, got {self.agent!r}"),
            (_is_int(self.num_envs) and self.num_envs >= 1,
             f"num_envs must be an integer >= 1, got {self.num_envs!r}"),
            (all(number(x) and 0 <= x <= MAX_UPDATES_PER_STEP for x in (self.updates_per_step,
                                                                        self.hla_updates_per_step)),
             f"updates_per_step and hla_updates_per_step must be numbers in [0, {MAX_UPDATES_PER_STEP:g}], got "
             f"{self.updates_per_step!r}, {self.hla_updates_per_step!r}"),
            (_is_int(self.marl_period) and 1 <= self.marl_period <= MAX_GOAL,
             f"marl_period must be an integer in 1..{MAX_GOAL}, got {self.marl_period!r}"),
            (number(self.reward_scale) and number(self.lla_reward_scale) and self.reward_scale > 0
             and self.lla_reward_scale > 0,
             f"reward_scale and lla_reward_scale must be finite numbers > 0, got {self.reward_scale!r}, "
             f"{self.lla_reward_scale!r}"),
            (isinstance(self.bootstrap_at_horizon, bool),
             f"bootstrap_at_horizon must be True or False, got {self.bootstrap_at_horizon!r}"),
        ]
        for ok, message in checks:
            if not ok:
                raise ValueError(f"AgentConfig: {message}")
        for name, kind in self.learner_kinds().items():   # checked now, not when training builds the learner
            _check_learner_overrides(name, kind, getattr(self, name))

    def learner_kinds(self) -> dict:
        """The agents.PRESETS name each override dict is applied to: {"learner": ..., "hla_learner": ...}."""
        entry = spec(self.agent)
        return {"learner": entry.learner, "hla_learner": entry.hla_learner or "dmpo_discrete"}


def _is_int(x) -> bool:
    """An integer (Python or NumPy), not a bool: what counts and sizes take."""
    return isinstance(x, (int, np.integer)) and not isinstance(x, (bool, np.bool_))


def _is_real(x) -> bool:
    """A real number (Python or NumPy), not a bool."""
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, (bool, np.bool_))


def _check_learner_overrides(name: str, kind: str, overrides: dict):
    """Raise ValueError (naming ``AgentConfig.<name>``) unless ``overrides`` make a valid LearnerConfig of
    preset ``kind``; agents.LearnerConfig's own checks judge the values (sizes are the agent's to set)."""
    fields_ = {f.name for f in dataclasses.fields(agents.LearnerConfig)} - _SET_BY_THE_AGENT
    unknown = sorted(set(overrides) - fields_, key=str)
    if unknown:
        raise ValueError(f"AgentConfig: {name} has keys {unknown} that are not agents.LearnerConfig fields "
                         f"(kind, obs_dim and action_dim are set by the agent)")
    try:
        agents.LearnerConfig(kind=kind, **dict(agents.PRESETS[kind], **overrides))
    except ValueError as error:
        raise ValueError(f"AgentConfig: {name}: {error}") from None


def default_config(agent: str, **overrides) -> AgentConfig:
    """An AgentConfig for ``agent``; with no overrides, the default profile's main training."""
    return AgentConfig(agent=agent, **overrides)


# ---------------------------------------------------------------------------
# Training profiles: the one source of truth for what reproduce.py and the command line train
# ---------------------------------------------------------------------------
QUICK_LEARNER = dict(critic_hidden=(32, 32), policy_hidden=(32, 32), batch_size=64, min_replay=256)
LIMITED_LEARNER = dict(min_replay=256)  # 28 days hold only ~1,300 HLA decisions: start learning from 256


@dataclass(frozen=True)
class Profile:
    """A training budget for every agent of the pipeline; ``training_config`` turns it into one training.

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

    def __post_init__(self):
        for name in ("learner", "limited_learner"):      # a JSON round trip turns tuples into lists
            object.__setattr__(self, name, {k: tuple(v) if isinstance(v, list) else v
                                            for k, v in dict(getattr(self, name)).items()})
        for name in ("steps", "num_envs", "limited_envs", "train_seeds", "eval_seeds"):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 1:
                raise ValueError(f"Profile.{name} must be an integer >= 1, got {value!r}")
        for name in ("updates_per_step", "hla_updates_per_step", "limited_updates_per_step"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"Profile.{name} must be a finite number >= 0, got {value!r}")
        if self.limited_steps is not None and (not isinstance(self.limited_steps, (int, np.integer))
                                               or self.limited_steps < 1):
            raise ValueError(f"Profile.limited_steps must be an integer >= 1 or None, got {self.limited_steps!r}")


_DEFAULT_PROFILE = Profile(steps=200_000, num_envs=32, updates_per_step=UPDATES_PER_STEP,
                           hla_updates_per_step=HLA_UPDATES_PER_STEP, limited_envs=8,
                           limited_updates_per_step=UPDATES_PER_STEP, train_seeds=5, eval_seeds=20,
                           learner={}, limited_learner=LIMITED_LEARNER)
PROFILES = {
    # 19-26 minutes on 2 cores with reproduce.py --jobs 2 (1,154 s and 1,546 s measured on two machines,
    # README): one training seed of every agent and part costs ~450-470 core-seconds on the faster one
    # (reproduce.py --train-seeds 1), so the default profile's 5 seeds train in ~19 minutes there
    "default": _DEFAULT_PROFILE,
    # the same pipeline on a tiny budget, small networks, the limited part as long as the main one:
    # a smoke test, not a result
    "quick": Profile(steps=2 * 8 * sim.ScenarioConfig().episode_steps, num_envs=8, updates_per_step=1.0,
                     hla_updates_per_step=1.0, limited_envs=8, limited_updates_per_step=1.0, train_seeds=1,
                     eval_seeds=3, learner=QUICK_LEARNER, limited_learner=QUICK_LEARNER, limited_steps=None),
    # the paper's budget: 1M env steps per training (paper Fig. 3), otherwise the default profile
    "paper": dataclasses.replace(_DEFAULT_PROFILE, steps=1_000_000),
}
PARTS = ("main", "limited")


def training_config(agent: str, profile: str | Profile = "default", part: str = "main") -> tuple:
    """The AgentConfig and env-step budget of one training of a profile; returns (AgentConfig, env_steps).

    This is exactly what ``reproduce.py`` trains for that agent, profile and part, and what
    ``python hvac_hrl.py --agent AGENT --profile PROFILE --part PART`` trains.

    Args:
        agent: a learned agent of REGISTRY.
        profile: a name in PROFILES, or a Profile (e.g. one with reproduce's --steps override).
        part: "main" (paper §5.4) or "limited" (§5.5: 28 days, or the profile's steps if its
            ``limited_steps`` is None).
    """
    if isinstance(profile, str):
        if profile not in PROFILES:
            raise ValueError(f"profile must be one of {sorted(PROFILES)}, got {profile!r}")
        profile = PROFILES[profile]
    if part not in PARTS:
        raise ValueError(f"part must be one of {PARTS}, got {part!r}")
    if part == "main":
        steps, envs, updates, learner = profile.steps, profile.num_envs, profile.updates_per_step, profile.learner
    else:
        steps = profile.steps if profile.limited_steps is None else profile.limited_steps
        envs, updates, learner = profile.limited_envs, profile.limited_updates_per_step, profile.limited_learner
    config = AgentConfig(agent=agent, num_envs=envs, updates_per_step=updates,
                         hla_updates_per_step=min(updates, profile.hla_updates_per_step),
                         learner=dict(learner), hla_learner=dict(learner))
    return config, steps


# ---------------------------------------------------------------------------
# The reward split (paper §4.3) and the horizon rule
# ---------------------------------------------------------------------------
def hla_reward(terms: dict):
    """R_HLA (paper §4.3) = balance + onoff + power, from the env's reward terms."""
    return terms["balance"] + terms["onoff"] + terms["power"]


def lla_reward(terms: dict):
    """R_LLA (paper §4.3) = power + temperature, from the env's reward terms.

    The paper prints R_LLA = alpha_p p^lambda_p + alpha_c c^lambda_c; the
    constraint term is a penalty, as in R(t), so here it enters with its minus
    sign (the env's "temperature" term is already -alpha_c c^lambda_c).
    """
    return terms["power"] + terms["temperature"]


def task_reward(terms: dict):
    """R(t), the flat agents' reward: the sum of all four terms."""
    return terms["balance"] + terms["onoff"] + terms["power"] + terms["temperature"]


def horizon_discount(config: AgentConfig) -> float:
    """The horizon rule: what a transition that reaches the 12-hour horizon multiplies its gamma^k by.

    Used by every agent: the flat agents' and the LLA's n-step transitions (``Trajectory.store``)
    and the HLA's SMDP transitions (``OptionRecorder.close``). Neither level bootstraps there
    (0.0) by default: the 12-hour episode is the task itself (the balance entropy restarts with
    every episode, paper §3.2), and the time of day is in the observation, so the value after
    the last step is zero by definition and the finite-horizon value is a function of the
    observation. ``bootstrap_at_horizon=True`` treats the horizon as a time-limit truncation
    instead (1.0), as ACME's environment loop would: a time limit is not a terminal state.
    """
    return 1.0 if config.bootstrap_at_horizon else 0.0


def enable_patterns(n_chillers: int) -> np.ndarray:
    """Every on/off pattern of n chillers, (2^n, n) bool; pattern i has chiller j on if bit j of i is 1."""
    return np.array([[(i >> j) & 1 for j in range(n_chillers)] for i in range(2 ** n_chillers)], dtype=bool)


# ---------------------------------------------------------------------------
# The two-level decision, shared by training and evaluation
# ---------------------------------------------------------------------------
class Options:
    """The high level's current decision in each of B buildings.

    A decision fixes the enable ``pattern`` (B, n) for ``goal`` steps (HRL: the
    HLA's step goal; MARL: the fixed period); ``left`` counts the steps still to
    run. A building is due for a new decision when ``left`` reaches 0.
    """

    def __init__(self, num_envs: int, n_chillers: int, config: AgentConfig):
        self.config, self.num_envs = config, num_envs
        self.patterns = enable_patterns(n_chillers)
        self.pattern = np.zeros((num_envs, n_chillers), dtype=bool)
        self.goal = np.zeros(num_envs, dtype=np.int64)
        self.left = np.zeros(num_envs, dtype=np.int64)

    @property
    def heads(self) -> tuple:
        """The HLA's action heads: (patterns, step goals) for HRL, (patterns,) for MARL."""
        if spec(self.config.agent).step_goal:
            return (len(self.patterns), len(self.config.step_goals))
        return (len(self.patterns),)

    def due(self) -> np.ndarray:
        return self.left == 0

    def decide(self, mask: np.ndarray, hla_action: np.ndarray):
        """Start new decisions in the buildings of ``mask`` from HLA actions (mask.sum(), H)."""
        self.pattern[mask] = self.patterns[hla_action[:, 0]]
        if spec(self.config.agent).step_goal:
            self.goal[mask] = np.asarray(self.config.step_goals)[hla_action[:, 1]]
        else:
            self.goal[mask] = self.config.marl_period
        self.left[mask] = self.goal[mask]

    def lla_observation(self, obs: np.ndarray) -> np.ndarray:
        """The LLA sees the env observation, the HLA's pattern, its step goal and the steps left (/ 48)."""
        return np.concatenate([obs, self.pattern, self.goal[:, None] / MAX_GOAL, self.left[:, None] / MAX_GOAL],
                              axis=1)

    def advance(self):
        self.left -= 1


def lla_obs_dim(env_obs_dim: int, n_chillers: int) -> int:
    """Size of the LLA's observation: the env's, the pattern (n), the step goal and the steps left."""
    return env_obs_dim + n_chillers + 2


class OptionRecorder:
    """The HLA's open options in B buildings, each closed into one SMDP transition.

    An option opened at step t0 with HLA action a earns gamma^j r_HLA(t0 + j) at its j-th step.
    It closes when its k steps are done or when the episode ends (then it ran fewer than k
    steps); its transition (s_t0, a, sum_j gamma^j r_j, gamma^steps, s_end) spans the steps it
    ran, so its discount is gamma^steps, times the horizon rule if it closes at the horizon.
    """

    def __init__(self, obs: np.ndarray, num_heads: int, gamma: float):
        B = len(obs)
        self.gamma = gamma
        self.start_obs = np.zeros_like(obs)
        self.start_action = np.zeros((B, num_heads), dtype=np.int64)
        self.option_return = np.zeros(B)
        self.steps = np.zeros(B, dtype=np.int64)

    def open(self, mask: np.ndarray, obs: np.ndarray, hla_action: np.ndarray):
        """New options in the buildings of ``mask``, chosen at ``obs`` (B, O) with ``hla_action`` (mask.sum(), H)."""
        self.start_obs[mask], self.start_action[mask] = obs[mask], hla_action
        self.option_return[mask], self.steps[mask] = 0.0, 0

    def add(self, reward: np.ndarray):
        """One step of every open option with its (scaled) R_HLA, (B,)."""
        self.option_return += self.gamma ** self.steps * reward
        self.steps += 1

    def close(self, mask: np.ndarray, next_obs: np.ndarray, horizon: float = 1.0) -> tuple:
        """The SMDP transitions (obs, action, return, discount, next_obs) of the options of ``mask``.

        ``horizon`` is 1.0 inside the episode and ``horizon_discount(config)`` at its end.
        """
        discount = self.gamma ** self.steps[mask] * horizon
        return self.start_obs[mask], self.start_action[mask], self.option_return[mask], discount, next_obs[mask]


def decide_where_due(options: Options, hla: agents.Learner, obs: np.ndarray, explore: bool) -> tuple:
    """HIGH LEVEL: new decisions where the last one ran out; returns (due mask, HLA actions or None)."""
    due = options.due()
    hla_action = None
    if due.any():
        hla_action = hla.act(obs[due], explore).reshape(int(due.sum()), -1)
        options.decide(due, hla_action)
    return due, hla_action


def two_level_action(options: Options, hla: agents.Learner, lla: agents.Learner, obs: np.ndarray, explore: bool,
                     plant: sim.PlantConfig | None = None):
    """One step of the hierarchy for B buildings.

    HIGH LEVEL, where the last decision has run out: pick chillers (and, for
    HRL, a step goal). LOW LEVEL, everywhere: setpoints for this step.
    ``plant`` (default: the paper's plant with the options' n chillers) gives the action encoding.
    Returns (env action (B, 2n), LLA observation, due mask, HLA actions of the due buildings).
    """
    n = options.pattern.shape[1]
    plant = plant or sim.PlantConfig(n_chillers=n)
    due, hla_action = decide_where_due(options, hla, obs, explore)
    lla_obs = options.lla_observation(obs)
    setpoints = lla.act(lla_obs, explore)                 # (B, n), already in the env's [-1, 1] setpoint units
    flags = sim.encode_action(options.pattern, plant.setpoint_min_f, plant)[:, :n]   # the env's enable flags
    return np.concatenate([flags, setpoints], axis=1), lla_obs, due, hla_action


# ---------------------------------------------------------------------------
# Training
# ---------------------------------------------------------------------------
class _UpdateSchedule:
    """Fractional learner updates per vector step (e.g. 2.5 -> 2, 3, 2, 3, ...).

    The ratio of env steps to learner updates stays ``per_step`` whatever the fraction.
    """

    def __init__(self, per_step: float):
        self.per_step, self.owed = per_step, 0.0

    def take(self) -> int:
        self.owed += self.per_step
        n = int(self.owed)
        self.owed -= n
        return n


def _run_updates(learner: agents.Learner, schedule: _UpdateSchedule) -> dict | None:
    """The learner updates this vector step owes (once its replay can sample); the last one's stats, or None."""
    last = None
    for _ in range(schedule.take()):
        if learner.can_update:
            last = learner.update()
    return last


class Trajectory:
    """One episode of B buildings, kept for n-step transitions (the flat agents and the LLA).

    ``record`` is called once a step with o_t (B, O), a_t (B, A) and the scaled r_t (B,);
    ``store`` closes the episode with o_T and puts its n-step transitions into the learner's
    replay, with the horizon rule on the ones that reach the end of the episode.
    """

    def __init__(self):
        self.obs, self.actions, self.rewards = [], [], []

    def record(self, obs: np.ndarray, action: np.ndarray, reward: np.ndarray):
        self.obs.append(obs)
        self.actions.append(action)
        self.rewards.append(reward)

    def store(self, learner: agents.Learner, last_obs: np.ndarray, config: AgentConfig):
        self.obs.append(last_obs)
        transitions = agents.n_step_transitions(np.array(self.obs), np.array(self.actions), np.array(self.rewards),
                                                learner.config.n_step, learner.config.discount,
                                                terminated=horizon_discount(config) == 0.0)
        learner.observe(*transitions)


def train(agent: str, env_steps: int, seed: int = 0, config: AgentConfig | None = None,
          plant: sim.PlantConfig | None = None, scenario: sim.ScenarioConfig | None = None,
          reward: sim.RewardConfig | None = None, progress: bool = True, on_episode=None):
    """Train one agent on ``env_steps`` building-steps; returns (controller, log).

    Args:
        agent: hrl, marl, dmpo, ddpg or d4pg.
        env_steps: building-steps of experience (5 minutes each); rounded up to
            whole episodes of ``config.num_envs`` buildings x 144 steps, the same
            for every agent that is compared.
        seed: seeds everything (learners, scenario draws); the same seed gives the same controller.
        config: AgentConfig (default: ``default_config(agent)``, the default profile's main training).
        plant, scenario, reward: simulator configs (default: the paper's task); the controller keeps them.
        progress: show a tqdm bar.
        on_episode: optional callable(env_steps_done) after each round of episodes (e.g. for a
            progress bar in another process).
    Returns:
        controller, and a log dict: ``env_steps`` and ``episode_return`` (mean task return of each
        round of episodes, for Fig. 3), the per-level returns, wall time and the last update's stats.
    """
    config = config or default_config(agent)
    if config.agent != agent:
        config = dataclasses.replace(config, agent=agent)
    if env_steps < 1:
        raise ValueError(f"env_steps must be >= 1, got {env_steps}")
    env = sim.VecChillerPlantEnv(config.num_envs, plant, scenario, reward)
    B, T = config.num_envs, env.scenario.episode_steps
    rounds = math.ceil(env_steps / (B * T))
    rng = np.random.default_rng(seed)
    learner_seeds = rng.integers(0, 2**31, 2)
    log = {"agent": agent, "seed": seed, "env_steps": [], "episode_return": [], "episode_return_std": [],
           "level_returns": [], "config": dataclasses.asdict(config),
           "sim": {key: dataclasses.asdict(c) for key, c in zip(SIM_CONFIGS, (env.plant, env.scenario, env.reward_cfg))}}
    bar = tqdm(total=rounds * B * T, desc=f"train {agent} seed {seed}", unit="step", disable=not progress,
               leave=False, mininterval=1.0)
    start = time.perf_counter()
    trainer = train_flat if spec(agent).kind == "flat" else train_two_level
    controller = trainer(env, config, rounds, rng, learner_seeds, log, bar, on_episode)
    bar.close()
    log["wall_time_s"] = time.perf_counter() - start
    log["total_env_steps"] = rounds * B * T
    return controller, log


def _episode_seeds(rng: np.random.Generator, num_envs: int) -> list:
    return [int(s) for s in rng.integers(0, 2**31, num_envs)]


def train_flat(env, config: AgentConfig, rounds: int, rng, learner_seeds, log, bar, on_episode):
    """A flat agent: full env action every step, task reward R(t), n-step transitions."""
    B, T = env.num_envs, env.scenario.episode_steps
    learner = agents.make_learner(spec(config.agent).learner, env.obs_dim, env.action_dim, seed=int(learner_seeds[0]),
                                  **config.learner)
    schedule, stats = _UpdateSchedule(config.updates_per_step), {}
    for episode in range(rounds):
        obs, info = env.reset(seed=_episode_seeds(rng, B))
        trajectory, returns = Trajectory(), np.zeros(B)
        for t in range(T):
            action = learner.act(obs, explore=True)                              # act
            next_obs, _, _, _, info = env.step(action)                           # step
            r = task_reward(info["reward_terms"])
            trajectory.record(obs, action, config.reward_scale * r)              # store
            returns += r
            obs = next_obs
            last = _run_updates(learner, schedule)                               # update
            stats = stats if last is None else {"learner": last}
            bar.update(B)
        trajectory.store(learner, obs, config)     # the episode's n-step transitions (horizon rule)
        _log_episode(log, (episode + 1) * B * T, returns, {"task": returns}, stats, on_episode)  # log
        bar.set_postfix(ret=f"{returns.mean():.0f}")
    return FlatController(learner, config, env.plant, env.scenario, env.reward_cfg)


def train_two_level(env, config: AgentConfig, rounds: int, rng, learner_seeds, log, bar, on_episode):
    """HRL or MARL: the HLA stores one SMDP transition per decision, the LLA n-step transitions."""
    B, T, n = env.num_envs, env.scenario.episode_steps, env.n_chillers
    heads = Options(B, n, config).heads
    level = spec(config.agent)
    hla = agents.make_learner(level.hla_learner, env.obs_dim, heads, seed=int(learner_seeds[0]),
                              **{**HLA_LEARNER, **config.hla_learner})
    lla = agents.make_learner(level.learner, lla_obs_dim(env.obs_dim, n), n, seed=int(learner_seeds[1]), **config.learner)
    schedules = {"lla": _UpdateSchedule(config.updates_per_step), "hla": _UpdateSchedule(config.hla_updates_per_step)}
    stats = {}
    for episode in range(rounds):
        obs, info = env.reset(seed=_episode_seeds(rng, B))
        returns, updated = _two_level_episode(env, config, hla, lla, obs, schedules, bar)
        stats.update(updated)                      # each level's last update so far
        _log_episode(log, (episode + 1) * B * T, returns["task"], returns, stats, on_episode)
        bar.set_postfix(ret=f"{returns['task'].mean():.0f}")
    return HierarchicalController(hla, lla, config, n, env.plant, env.scenario, env.reward_cfg)


def _two_level_episode(env, config: AgentConfig, hla, lla, obs, schedules: dict, bar) -> tuple:
    """One training episode of the hierarchy in B buildings.

    Returns (the unscaled returns per level {"task", "hla", "lla"}: (B,) each, the stats of each level's
    last update in this episode {"lla", "hla"}: a level that did not update is left out).
    """
    B, T, n = env.num_envs, env.scenario.episode_steps, env.n_chillers
    options = Options(B, n, config)
    recorder = OptionRecorder(obs, len(options.heads), hla.config.discount)
    trajectory = Trajectory()
    returns = {"task": np.zeros(B), "hla": np.zeros(B), "lla": np.zeros(B)}
    stats = {}
    for t in range(T):
        # HIGH LEVEL: pick chillers (and a step goal) where the last decision ran out;
        # LOW LEVEL: setpoints for this step, every building
        action, lla_obs, due, hla_action = two_level_action(options, hla, lla, obs, explore=True, plant=env.plant)
        if hla_action is not None:
            recorder.open(due, obs, hla_action)
        next_obs, _, _, _, info = env.step(action)
        terms = info["reward_terms"]
        r_hla, r_lla = hla_reward(terms), lla_reward(terms)
        # STORE: the LLA's step (its next observation is known only after the next decision);
        # the HLA's options, each closed into one SMDP transition when its k steps or the episode end
        trajectory.record(lla_obs, action[:, n:], config.lla_reward_scale * r_lla)
        recorder.add(config.reward_scale * r_hla)
        options.advance()
        ended = options.due() | (t == T - 1)
        if ended.any():
            hla.observe(*recorder.close(ended, next_obs, horizon_discount(config) if t == T - 1 else 1.0))
        for key, r in (("task", task_reward(terms)), ("hla", r_hla), ("lla", r_lla)):
            returns[key] += r
        obs = next_obs
        # UPDATE both levels
        for name, learner in (("lla", lla), ("hla", hla)):
            last = _run_updates(learner, schedules[name])
            if last is not None:
                stats[name] = last
        bar.update(B)
    # END OF THE EPISODE: the LLA's last observation. When the horizon bootstraps, it must carry the
    # option the HLA would pick next where the last one ran out (not the stale one with left = 0);
    # otherwise it is a terminal placeholder whose value is never used.
    if horizon_discount(config) == 1.0:
        decide_where_due(options, hla, obs, explore=True)
    trajectory.store(lla, options.lla_observation(obs), config)
    return returns, stats


def _log_episode(log: dict, env_steps: int, task_returns, level_returns: dict, stats: dict, on_episode):
    log["env_steps"].append(env_steps)
    log["episode_return"].append(float(np.mean(task_returns)))
    log["episode_return_std"].append(float(np.std(task_returns)))
    log["level_returns"].append({k: float(np.mean(v)) for k, v in level_returns.items()})
    log["last_update"] = {name: {k: float(v) for k, v in s.items()} for name, s in stats.items()}
    if on_episode is not None:
        on_episode(env_steps)


# ---------------------------------------------------------------------------
# Controllers: baselines.Controller's reset(seed=None), act(obs, info) -> env action, and
# baselines.BatchController's reset_batch(B), act_batch(obs (B, O), info) -> (B, 2n); greedy
# ---------------------------------------------------------------------------
class _Controller:
    """What both trained controllers share: the sim configs they were trained on, the observation check."""

    def _sim_configs(self, plant, scenario, reward):
        self.plant = plant or sim.PlantConfig()
        self.scenario = scenario or sim.ScenarioConfig()
        self.reward = reward or sim.RewardConfig()

    def _check_obs(self, obs, obs_dim: int) -> np.ndarray:
        obs = np.asarray(obs)
        if obs.ndim != 2 or obs.shape[1] != obs_dim:
            raise ValueError(f"observation must have shape (B, {obs_dim}), the env's observation of a "
                             f"{self.plant.n_chillers}-chiller plant (sim.observation_names), got {obs.shape}")
        return obs

    def reset(self, seed=None):
        self.reset_batch(1)

    def act(self, obs, info=None) -> np.ndarray:
        return self.act_batch(np.asarray(obs)[None])[0]


class FlatController(_Controller):
    """A trained flat agent (DMPO, DDPG, D4PG): its greedy action every step."""

    def __init__(self, learner: agents.Learner, config: AgentConfig, plant=None, scenario=None, reward=None):
        self.learner, self.config = learner, config
        self._sim_configs(plant, scenario, reward)

    def reset_batch(self, num_envs: int):
        pass

    def act_batch(self, obs, info=None) -> np.ndarray:
        return self.learner.act(self._check_obs(obs, self.learner.config.obs_dim), explore=False)


class HierarchicalController(_Controller):
    """A trained HRL or MARL pair: the HLA decides when due, the LLA sets setpoints every step."""

    def __init__(self, hla: agents.Learner, lla: agents.Learner, config: AgentConfig, n_chillers: int,
                 plant=None, scenario=None, reward=None):
        self.hla, self.lla, self.config, self.n_chillers = hla, lla, config, n_chillers
        self._sim_configs(plant or sim.PlantConfig(n_chillers=n_chillers), scenario, reward)
        if self.plant.n_chillers != n_chillers:
            raise ValueError(f"n_chillers ({n_chillers}) must equal plant.n_chillers ({self.plant.n_chillers})")
        self.reset()

    def reset_batch(self, num_envs: int):
        self.options = Options(num_envs, self.n_chillers, self.config)

    def act_batch(self, obs, info=None) -> np.ndarray:
        obs = self._check_obs(obs, self.hla.config.obs_dim)          # the HLA sees the env's observation
        action = two_level_action(self.options, self.hla, self.lla, obs, explore=False, plant=self.plant)[0]
        self.options.advance()
        return action


# ---------------------------------------------------------------------------
# Checkpoints: one .npz with the agent's config, the sim configs and every learner's state
# ---------------------------------------------------------------------------
SIM_CONFIGS = {"plant_config": sim.PlantConfig, "scenario_config": sim.ScenarioConfig,
               "reward_config": sim.RewardConfig}


class CheckpointError(ValueError):
    """A checkpoint that cannot be loaded; the message names the file and what is wrong with it."""


def save_controller(controller, path: str):
    """One .npz with the agent's config, the plant, scenario and reward configs and every learner's state.

    Written atomically (``agents.save_npz``).
    """
    arrays = {"format_version": np.array(agents.CHECKPOINT_VERSION),
              "agent_config": np.array(json.dumps(dataclasses.asdict(controller.config)))}
    for key, value in (("plant_config", controller.plant), ("scenario_config", controller.scenario),
                       ("reward_config", controller.reward)):
        arrays[key] = np.array(json.dumps(dataclasses.asdict(value)))
    if isinstance(controller, HierarchicalController):
        arrays["n_chillers"] = np.array(controller.n_chillers)
        parts = {"hla": controller.hla, "lla": controller.lla}
    else:
        parts = {"flat": controller.learner}
    for prefix, learner in parts.items():
        arrays.update({f"{prefix}/{k}": v for k, v in learner.state_dict().items()})
    agents.save_npz(path, arrays)


def _learner_from(data, prefix: str, path: str) -> agents.Learner:
    """The learner stored under ``prefix/``, after checking every array its config needs is there, in shape."""
    state = {k[len(prefix) + 1:]: data[k] for k in data.files if k.startswith(prefix + "/")}
    if "config" not in state:
        raise CheckpointError(f"{path}: missing the array {prefix}/config (not a checkpoint of this agent?)")
    learner = agents.Learner(agents.config_from_json(str(state["config"])))
    expected = learner.state_dict()
    missing = sorted(set(expected) - set(state))
    if missing:
        raise CheckpointError(f"{path}: missing arrays {', '.join(prefix + '/' + k for k in missing[:5])}"
                              f"{' ...' if len(missing) > 5 else ''}")
    for key, value in expected.items():
        if np.shape(state[key]) != np.shape(value):
            raise CheckpointError(f"{path}: {prefix}/{key} has shape {np.shape(state[key])}, but its config "
                                  f"needs {np.shape(value)}")
        array = np.asarray(state[key])
        if array.dtype.kind in "fc" and not np.isfinite(array).all():   # NaN weights would make act() NaN
            raise CheckpointError(f"{path}: {prefix}/{key} holds NaN or infinite values")
    learner.load_state_dict(state)
    return learner


def _sim_config_from(data, key: str, path: str):
    """A sim config saved as JSON under ``key``; a checkpoint without it is refused (no silent default)."""
    cls = SIM_CONFIGS[key]
    if key not in data.files:
        raise CheckpointError(f"{path}: missing the array {key} (the sim.{cls.__name__} it was trained on)")
    try:
        fields_ = {k: tuple(v) if isinstance(v, list) else v for k, v in json.loads(str(data[key])).items()}
        return cls(**fields_)
    except (TypeError, ValueError, AttributeError) as error:   # not JSON, a field sim.py lacks, a bad value
        raise CheckpointError(f"{path}: {key} does not make a sim.{cls.__name__} ({type(error).__name__}: "
                              f"{error})") from error


def _controller_from(data, path: str):
    if "agent_config" not in data.files:
        raise CheckpointError(f"{path}: missing the array agent_config (not a hvac_hrl checkpoint?)")
    try:
        agents.check_checkpoint_version(data["format_version"] if "format_version" in data.files else None, path)
    except ValueError as error:
        raise CheckpointError(str(error)) from None
    config = AgentConfig(**json.loads(str(data["agent_config"])))
    plant, scenario, reward = (_sim_config_from(data, key, path) for key in SIM_CONFIGS)
    if spec(config.agent).kind == "flat":
        return FlatController(_learner_from(data, "flat", path), config, plant, scenario, reward)
    if "n_chillers" not in data.files:
        raise CheckpointError(f"{path}: missing the array n_chillers (the plant the {config.agent} agent controls)")
    n = int(data["n_chillers"])
    return HierarchicalController(_learner_from(data, "hla", path), _learner_from(data, "lla", path), config, n,
                                  plant, scenario, reward)


def load_controller(path: str):
    """The controller ``save_controller`` wrote: same configs, same greedy actions.

    Raises:
        FileNotFoundError: no file at ``path``.
        CheckpointError (a ValueError): the file is not an .npz, is truncated or damaged, was written
            by another version of the code (its ``format_version``), lacks arrays, or holds arrays of
            the wrong shape; the message names the file and the fault.
    """
    try:
        data = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as error:
        raise CheckpointError(f"{path}: not a readable .npz checkpoint (truncated, or another kind of file): "
                              f"{type(error).__name__}: {error}") from error
    if not isinstance(data, np.lib.npyio.NpzFile):
        raise CheckpointError(f"{path}: a single .npy array, not an .npz checkpoint")
    with data:
        try:
            return _controller_from(data, path)
        except CheckpointError:
            raise
        except (OSError, ValueError, EOFError, KeyError, TypeError, zipfile.BadZipFile) as error:
            raise CheckpointError(f"{path}: damaged checkpoint (truncated, corrupt, or from another version "
                                  f"of the code): {type(error).__name__}: {error}") from error


# ---------------------------------------------------------------------------
# Command line
# ---------------------------------------------------------------------------
def strict_json(value):
    """``value`` made strict JSON: NaN and infinite floats become None (``null``), NumPy scalars and arrays
    Python numbers and lists, dataclasses dicts. ``json.dump(strict_json(x), f, allow_nan=False)`` writes
    a file that jq, JavaScript's JSON.parse and every other strict reader accept (a bare ``NaN`` is not JSON).
    """
    if isinstance(value, dict):
        return {k: strict_json(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [strict_json(v) for v in value]
    if isinstance(value, np.ndarray):
        return strict_json(value.tolist())
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return strict_json(dataclasses.asdict(value))
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    return value


def check_out_folder(path: str) -> str | None:
    """None if ``path`` is (or can be made) a folder this process can write files into, else why not."""
    if os.path.exists(path) and not os.path.isdir(path):
        return f"--out {path!r} is a file, not a folder"
    try:
        os.makedirs(path, exist_ok=True)
        handle, probe = tempfile.mkstemp(dir=path, prefix=".write_test.")
        os.close(handle)
        os.remove(probe)
    except OSError as error:
        return f"--out {path!r} is not a writable folder: {error.strerror or error}"
    return None


REWARD_FIELDS = tuple(f.name for f in dataclasses.fields(sim.RewardConfig) if f.name != "n_desired")  # --reward keys


def reward_overrides(items, n_desired: int = 1) -> dict:
    """``--reward KEY=VALUE`` items (a list of strings) -> {field: float}, checked before any work.

    KEY is a field of ``sim.RewardConfig`` (:data:`REWARD_FIELDS`; n_desired has its own flag,
    --n-desired) and VALUE a number; the whole config is then built, so a value out of the field's
    range (NaN, a negative weight) raises ``sim.RewardConfig``'s ValueError naming the field and its range.
    Raises ValueError on a missing '=', an unknown or repeated key, or a value that is not a number.
    """
    changes = {}
    for item in items or []:
        key, sep, text = str(item).partition("=")
        key = key.strip()
        if not sep:
            raise ValueError(f"--reward takes KEY=VALUE with KEY in {', '.join(REWARD_FIELDS)}; got {item!r} "
                             "(no '=')")
        if key not in REWARD_FIELDS:
            raise ValueError(f"--reward: unknown RewardConfig field {key!r}; the fields are "
                             f"{', '.join(REWARD_FIELDS)}" + (" (n_desired: use --n-desired)" if key == "n_desired"
                                                              else ""))
        if key in changes:
            raise ValueError(f"--reward: RewardConfig.{key} is given twice")
        try:
            changes[key] = float(text)
        except ValueError:
            raise ValueError(f"--reward: RewardConfig.{key} must be a number, got {text!r}") from None
    sim.RewardConfig(n_desired=n_desired, **changes)    # the config's own range checks, naming the field
    return changes


def number_label(value: float) -> str:
    """A float as a short name that reads back as the same float: 10.0 -> '10', 0.3 -> '0.3'."""
    text = repr(float(value))
    return text[:-2] if text.endswith(".0") else text


def task_suffix(plant_name: str, plant: sim.PlantConfig, reward: sim.RewardConfig) -> str:
    """'' for the paper's task, else e.g. '_realistic_alpha_h10': what a file name needs so that trainings
    of different tasks written into one folder never overwrite each other."""
    default_plant, default_reward = sim.plant_preset(plant_name), sim.RewardConfig()
    parts = [] if plant_name == "paper" else [plant_name]
    if (plant.n_chillers, reward.n_desired) != (default_plant.n_chillers, default_reward.n_desired):
        parts.append(f"{plant.n_chillers}ch_nd{reward.n_desired}")
    parts += [f"{key}{number_label(getattr(reward, key))}" for key in REWARD_FIELDS
              if getattr(reward, key) != getattr(default_reward, key)]
    return "".join(f"_{part}" for part in parts)


def _parser() -> argparse.ArgumentParser:
    default = PROFILES["default"]
    parser = argparse.ArgumentParser(
        description="Train one agent of Wong et al. (2022) on the chiller-plant simulator, save it and its "
                    "training log, and evaluate it greedily. It trains exactly what reproduce.py trains for "
                    "the same --profile and --part: hvac_hrl.training_config(AGENT, PROFILE, PART) (buildings, "
                    "updates per step, HLA updates per step, learner overrides, env steps).")
    parser.add_argument("--agent", choices=learned_agents(), required=True,
                        help="hrl: high/low-level agents with learned step goals (paper §4.3); marl: the same "
                             "two agents, chillers decided every hour (§5.1); dmpo, ddpg, d4pg: flat agents")
    parser.add_argument("--profile", choices=sorted(PROFILES), default="default",
                        help=f"training budget of reproduce.py (default: default = {default.steps:,} env steps, "
                             f"{default.num_envs} buildings, {default.updates_per_step:g} updates per step, HLA "
                             f"{default.hla_updates_per_step:g}; paper = {PROFILES['paper'].steps:,} steps as in "
                             "the paper's Fig. 3; quick = a smoke test)")
    parser.add_argument("--part", choices=PARTS, default="main",
                        help=f"main: the agents of paper §5.4; limited: §5.5's 28 days ({LIMITED_STEPS:,} steps, "
                             f"{default.limited_envs} buildings) (default main)")
    round_steps = default.num_envs * sim.ScenarioConfig().episode_steps
    trained = math.ceil(default.steps / round_steps) * round_steps     # what training really runs
    parser.add_argument("--steps", type=int, default=None,
                        help="override the profile's env steps (5 minutes each), rounded up to whole rounds of "
                             f"buildings x 144 steps: the default profile's {default.steps:,} train {trained:,} "
                             f"steps = {trained * sim.PlantConfig().step_s / 86400:,.0f} simulated days; at most "
                             f"{MAX_STEPS:,}, 100 x the paper's 1M (~14 h of one core: more is a typo, not a plan)")
    parser.add_argument("--seed", type=int, default=0, help="seeds the learners and the scenarios (default 0)")
    parser.add_argument("--envs", type=int, default=None,
                        help="override the profile's buildings simulated side by side while training, 1.."
                             f"{MAX_ENVS:,} (bench.py's largest batch; memory grows with it)")
    parser.add_argument("--plant", choices=sim.PLANT_PRESETS, default="paper",
                        help="plant preset (sim.plant_preset) (default paper, "
                             "sim.PlantConfig(): start-ups as the paper's Fig. 5 allows; realistic: manufacturers' "
                             "soft-load and anti-recycle timers)")
    parser.add_argument("--chillers", type=int, default=None,
                        help="chillers in the plant, >= 1 (default: the preset's, 2 as in paper §5.2)")
    parser.add_argument("--n-desired", type=int, default=None,
                        help="n_d, chillers that should run at all times, 1..--chillers (default 1, paper §5.2)")
    parser.add_argument("--reward", action="append", default=[], metavar="KEY=VALUE",
                        help="change a weight or constant of the task reward, a sim.RewardConfig field "
                             f"({', '.join(REWARD_FIELDS)}), e.g. --reward alpha_h=10; repeatable (default: the "
                             "paper's, §5.3)")
    parser.add_argument("--out", default="runs", help="folder for <agent>[_limited]_seed<S>[_<task>].npz (the "
                                                      "controller; <task> names a plant, size or reward other than "
                                                      "the paper's, e.g. _realistic_alpha_h10) and its _log.json "
                                                      "(default runs/); checked before training")
    parser.add_argument("--eval-seeds", type=int, default=None,
                        help=f"evaluation episodes after training, seeds {EVAL_SEED_BASE:,}.. (default: the "
                             f"profile's, {default.eval_seeds} for default; 0 skips)")
    return parser


def _run_from_args(args, parser) -> tuple:
    """(AgentConfig, env steps, plant, reward, eval seeds) from the parsed flags; bad values exit with code 2."""
    for name in ("steps", "envs", "chillers"):
        if getattr(args, name) is not None and getattr(args, name) < 1:
            parser.error(f"--{name} must be >= 1, got {getattr(args, name)}")
    for name, most in (("steps", MAX_STEPS), ("envs", MAX_ENVS)):
        if getattr(args, name) is not None and getattr(args, name) > most:
            parser.error(f"--{name} must be <= {most:,} (see --help), got {getattr(args, name):,}")
    if args.seed < 0:
        parser.error(f"--seed must be >= 0, got {args.seed}")
    plant = sim.plant_preset(args.plant)
    if args.chillers is not None:
        plant = dataclasses.replace(plant, n_chillers=args.chillers)
    n_desired = 1 if args.n_desired is None else args.n_desired
    if not 1 <= n_desired <= plant.n_chillers:
        parser.error(f"--n-desired must be in 1..{plant.n_chillers} (the plant's chillers), got {n_desired}")
    try:
        changes = reward_overrides(args.reward, n_desired)
    except ValueError as error:
        parser.error(str(error))
    reward = dataclasses.replace(sim.RewardConfig(), n_desired=n_desired, **changes)
    config, steps = training_config(args.agent, args.profile, args.part)
    if args.envs is not None:
        config = dataclasses.replace(config, num_envs=args.envs)
    eval_seeds = PROFILES[args.profile].eval_seeds if args.eval_seeds is None else args.eval_seeds
    if eval_seeds < 0:
        parser.error(f"--eval-seeds must be >= 0, got {eval_seeds}")
    return config, steps if args.steps is None else args.steps, plant, reward, eval_seeds


def main(argv=None):
    parser = _parser()
    args = parser.parse_args(argv)
    config, steps, plant, reward, eval_seeds = _run_from_args(args, parser)
    problem = check_out_folder(args.out)          # before any training: a bad --out must not cost a run
    if problem:
        parser.error(problem)
    agents.use_fast_allocator()
    controller, log = train(args.agent, steps, args.seed, config, plant=plant, reward=reward)
    stem = os.path.join(args.out, f"{args.agent}{'_limited' if args.part == 'limited' else ''}_seed{args.seed}"
                                  + task_suffix(args.plant, plant, reward))
    save_controller(controller, stem + ".npz")

    def write_log(tmp):
        with open(tmp, "w") as f:
            json.dump(strict_json(log), f, allow_nan=False)
    agents.atomic_write(stem + "_log.json", write_log)
    print(f"trained {args.agent} on {log['total_env_steps']:,} env steps in {log['wall_time_s']:.0f} s; "
          f"last episode return {log['episode_return'][-1]:.0f}; saved {stem}.npz")
    if eval_seeds:
        result = baselines.evaluate(controller, range(EVAL_SEED_BASE, EVAL_SEED_BASE + eval_seeds))
        for key, value in result["mean"].items():
            print(f"  {key:<26} {value:10.2f}")


if __name__ == "__main__":
    try:
        main()
    except KeyboardInterrupt:      # Ctrl-C: one line, not a traceback; exit code 130 as a shell gives
        print("\ninterrupted; the unfinished training was not saved", file=sys.stderr)   # below the bar
        raise SystemExit(130) from None
