"""The paper's method (§4.3) and its learned comparisons (§5.1) on our simulator: train and evaluate.

The paper's agents (``--agent``; ``--help`` lists every agent of ``registry.py``, the diagnosis's variants
included):
    hrl    a high-level agent (HLA, discrete MPO) picks the chillers' enable pattern and a step goal k,
           the number of 5-minute steps the low-level agent (LLA, DMPO) then sets the setpoints for;
    marl   the same two agents, but the HLA picks the pattern on a fixed cadence of 12 steps (1 hour);
    dmpo, ddpg, d4pg   one flat agent that sets enable flags and setpoints every step.
    sac    (not in the paper) a flat SAC agent, the baseline a user would pick instead; sac_sb3 is it at
           Stable-Baselines3's settings, for the cross-check of docs/sac_crosscheck.py.

Rewards (paper §4.3, built from the env's ``info["reward_terms"]``, never recomputed):
    R_HLA = alpha_h h^lambda_h - alpha_o 1(n_e != n_d) + alpha_p p^lambda_p     (balance + onoff + power)
    R_LLA = alpha_p p^lambda_p - alpha_c c^lambda_c                              (power + temperature)
    flat agents: the task reward R(t), all four terms.

What is inside, in reading order (the order of paper §4.3):
    1. ``AgentConfig``: how an agent is built and trained, with the reward scales and their derivation;
       ``training_config``: the one of a registered agent and budget (the agents, their budgets and the
       names of their trainings are ``registry.py``'s).
    2. The reward split (``hla_reward``, ``lla_reward``, ``task_reward``) and the horizon rule
       (``horizon_discount``), said once for every agent.
    3. The two-level decision: ``Options`` (what each building's HLA decided), ``OptionRecorder`` (an open
       option closed into one SMDP transition), ``two_level_action`` (one step of the hierarchy).
    4. Training, one block: the update schedule and ``Trajectory`` (the n-step block of the flat agents
       and the LLA), then ``train`` -> ``train_flat`` or ``train_two_level`` (-> ``_two_level_episode``);
       ``train``'s snapshots (the learners at chosen env steps, ``snapshot_of``).
    5. After the method: controllers (``FlatController``, ``HierarchicalController``), checkpoints
       (``save_controller``, ``load_controller``) and the command line (``main``).
    Evaluation (episodes, traces, every metric) is ``baselines.evaluate``: one definition for learned and
    fixed controllers.

Command line (trains exactly ``training_config(AGENT, PROFILE, PART)``):
    python hvac_hrl.py --agent hrl --profile default --seed 0 --out runs/
    python hvac_hrl.py --agent hrl --profile paper --snapshots 100000,200000,400000,700000 --out runs/
The second also saves the 1M training as it is at each of those env steps (``train``'s ``snapshots``), each
under the name of the training of that many steps: its 200,000 is the default profile's training.
"""
from __future__ import annotations

# Plumbing, run as a script only: one BLAS thread per process (our matrices are small, more threads
# only contend for the cores). OpenBLAS reads this when numpy is imported, so it must come first.
if __name__ == "__main__":
    import os as _os
    _os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import copy
import dataclasses
import json
import os
import sys
import time
import zipfile
from dataclasses import dataclass, field

import numpy as np
from tqdm import tqdm

import agents
import baselines
import checks
import files
import registry
import sim

STEP_GOALS = (1, 3, 6, 12, 24, 48)   # 5 min .. 4 h (paper §4.3); a coarse set that includes 1 and 48
MARL_PERIOD = 12                     # paper §5.1: the MARL high-level agent acts every hour
MAX_REWARD_SCALE = 100.0             # reward_scale's bound: x 100, R(t)'s 4,896 an episode is 489,600, within
                                     # agents.MAX_SUPPORT; more is a typo (1e300 overflowed the first update)
MAX_GOAL = 48                        # 4 h, the scale of the LLA's step-goal inputs
HLA_TERMS = ("balance", "onoff", "power")   # paper §4.3: R_HLA = alpha_h h^lambda_h - alpha_o 1(..)
                                            # + alpha_p p^lambda_p
LLA_TERMS = ("power", "temperature")        # paper §4.3: R_LLA = alpha_p p^lambda_p - alpha_c c^lambda_c
TASK_TERMS = ("balance", "onoff", "power", "temperature")   # R(t), paper §3.2: the flat agents' reward
# The HLA's own LearnerConfig choice, the lowest override after the preset (registry.training_settings says
# the order):
# up to a third of its next states are horizon states, which it leaves out of its policy loss (README
# deviation 12; agents.LearnerConfig.policy_on_terminal).
# The general dmpo_discrete preset keeps ACME's choice.
HLA_LEARNER = {"policy_on_terminal": False}
EVAL_SEED_BASE = 10_000              # evaluation scenarios are seeds 10,000.. ; training draws its own
# Bounds that catch typos before any work (the budgets' own are registry.py's: MAX_STEPS, MAX_ENVS, ...):
MAX_PATTERN_CHILLERS = 6             # chillers whose 2^n enable patterns a two-level agent enumerates (its
                                     # HLA critic outputs 2^n x goals x atoms values: 64 x 6 x 51 = 19,584
                                     # for 6); the plant's own bound, sim.MAX_CHILLERS, is far larger
MAX_SEED = 2**31 - 1                 # training seeds: what np.random.default_rng takes is far larger;
                                     # a typo guard


# ---------------------------------------------------------------------------
# Configuration
# ---------------------------------------------------------------------------
@dataclass
class AgentConfig:
    """How an agent is built and trained. Every field is saved with the controller. ``training_config``
    builds the one of a registered agent, profile and part (with the order in which overrides apply).

    Reward scales. The critics' categorical support is ACME's [v_min, v_max] = [-150, 150]
    (51 atoms, 6 apart), so rewards are scaled to fit it. The bounds per step follow from
    ``sim.RewardConfig``'s constants: the supply temperature never exceeds the return air
    (75 °F), so c <= 75 - 57 = 18 °F and the temperature term is >= -alpha_c 18^2 = -648; the
    onoff term is >= -alpha_o = -25; power is in (0, alpha_p] = (0, 4]; balance in [0, alpha_h]
    = [0, 30]. So per step R(t) is in [-648 - 25, 30 + 4] = [-673, 34], R_HLA in [-25, 34],
    R_LLA in [-648, 4]. A 144-step return discounted at 0.99 is at most
    sum_{j<144} 0.99^j = 76.5 steps' worth.

    ``lla_reward_scale`` = 0.1 was chosen from the discounted returns of R_LLA that scripted controllers
    earn; docs/DEVIATIONS.md, deviation 11, has the measured table and the short trainings behind it
    (``tests/test_hvac_hrl.py::test_lla_returns_fit_the_support`` checks that they fit the support).
    The flat agents and the HLA use 0.05 (R(t) <= 34 a step, 34 x 144 = 4,896 an episode; scaled by 0.05
    and discounted at 0.99 over 144 steps at most 130, inside the support's 150).

    What the agent is comes from its registry entry (registry.spec(agent)), read once here, when the config
    is built, into attributes that are not fields (each is in every training key through
    ``registry.AgentSpec.training_facts``): ``family`` ("flat" or "two-level"), ``preset`` (the flat
    agent's or the LLA's agents.PRESETS name), ``hla_preset`` (the HLA's) and ``goals``, the HLA's goal
    set: the step goals it picks from (HRL; then ``picks_goal`` is True), or the one fixed period (MARL).
    The loops read these; none of them looks an agent up by name.
    """

    agent: str = "hrl"
    num_envs: int = 32                 # buildings stepped together while training
    updates_per_step: float = registry.UPDATES_PER_STEP          # learner updates per vector step
                                                                 # (flat agent, LLA)
    hla_updates_per_step: float = registry.HLA_UPDATES_PER_STEP  # HLA updates per vector step
                                                        # (its transitions are fewer)
    hla_samples_per_insert: float | None = None  # if set: the HLA's updates follow what it stores instead,
                                       # batch_size / this many transitions per update (ACME's ratio: 32)
    step_goals: tuple = STEP_GOALS     # HRL: the HLA's choices of k
    marl_period: int = MARL_PERIOD     # MARL: steps between the HLA's decisions
    reward_scale: float = 0.05         # flat agents and the HLA: <= 34 a step -> <= 130 scaled and discounted
    lla_reward_scale: float = 0.1      # LLA: the returns of a random LLA with a chiller running fit (above)
    hla_terms: tuple = HLA_TERMS       # the terms of R(t) the HLA is paid
                                       # (paper §4.3; TASK_TERMS: all of R(t))
    lla_goal_inputs: bool = True       # the LLA observes the step goal and the steps left (paper §4.3)
    lla_cut_at_decisions: bool = False  # the LLA's n-step transitions stop at the HLA's next decision
    bootstrap_at_horizon: bool = False  # see horizon_discount
    learner_overrides: dict = field(default_factory=dict)      # LearnerConfig overrides, flat agent or LLA
    hla_learner_overrides: dict = field(default_factory=dict)  # LearnerConfig overrides, HLA

    def __post_init__(self):
        f = "AgentConfig."
        for name in ("learner_overrides", "hla_learner_overrides"):     # JSON round trip: lists -> tuples
            checks.check(isinstance(getattr(self, name), dict),
                         f"{f}{name} must be a dict of LearnerConfig overrides, got {getattr(self, name)!r}")
            setattr(self, name, {k: tuple(v) if isinstance(v, list) else v
                                 for k, v in getattr(self, name).items()})
        goals = self.step_goals
        checks.check(isinstance(goals, (tuple, list)) and bool(goals)
                     and all(checks.is_integer(k) for k in goals)
                     and all(1 <= k <= MAX_GOAL for k in goals) and list(goals) == sorted(set(goals)),
                     f"{f}step_goals must be a non-empty tuple of distinct integers in 1..{MAX_GOAL}, in "
                     f"increasing order, got {goals!r}")
        self.step_goals = tuple(int(k) for k in goals)
        terms = self.hla_terms
        checks.check(isinstance(terms, (tuple, list)) and bool(terms) and set(terms) <= set(TASK_TERMS)
                     and len(set(terms)) == len(terms),
                     f"{f}hla_terms must be distinct terms of {TASK_TERMS}, got {terms!r}")
        self.hla_terms = tuple(terms)
        checks.check_choice(f + "agent", self.agent, registry.learned_agents())
        checks.check_integer(f + "num_envs", self.num_envs, 1, registry.MAX_ENVS)
        for name in ("updates_per_step", "hla_updates_per_step"):
            checks.check_number(f + name, getattr(self, name), 0.0, registry.MAX_UPDATES_PER_STEP)
        if self.hla_samples_per_insert is not None:
            checks.check_number(f + "hla_samples_per_insert", self.hla_samples_per_insert, 0.0,
                                agents.MAX_BATCH, low_open=True)
        checks.check_integer(f + "marl_period", self.marl_period, 1, MAX_GOAL)
        for name in ("reward_scale", "lla_reward_scale"):
            checks.check_number(f + name, getattr(self, name), 0.0, MAX_REWARD_SCALE, low_open=True)
        for name in ("lla_goal_inputs", "lla_cut_at_decisions", "bootstrap_at_horizon"):
            checks.check_bool(f + name, getattr(self, name))
        entry = registry.spec(self.agent)                # what the agent is: read once (class docstring)
        self.family, self.preset = entry.family, entry.preset
        self.hla_preset = entry.hla_preset or "dmpo_discrete"
        self.picks_goal = entry.step_goal
        self.goals = self.step_goals if self.picks_goal else (self.marl_period,)
        # checked now, not when training builds the learner
        for name, preset in (("learner_overrides", self.preset), ("hla_learner_overrides", self.hla_preset)):
            registry.check_learner_overrides(name, preset, getattr(self, name))


def training_config(agent: str, profile: str | registry.Profile = "default", part: str = "main") -> tuple:
    """The AgentConfig and env-step budget of one training of a profile; returns (AgentConfig, env_steps).

    This is exactly what ``reproduce.py`` trains for that agent, profile and part, and what
    ``python hvac_hrl.py --agent AGENT --profile PROFILE --part PART`` trains: the fields of
    ``registry.training_settings`` (which says the order in which a profile's and an entry's settings apply).

    Args:
        agent: a learned agent of the registry (registry.learned_agents()).
        profile: a name in registry.PROFILES, or a registry.Profile (e.g. one with reproduce's --steps).
        part: "main" (paper §5.4) or "limited" (§5.5: 28 days, or the profile's steps if its
            ``limited_steps`` is None).
    Raises:
        ValueError naming the argument and its allowed values.
    """
    fields_, steps = registry.training_settings(agent, profile, part)
    return AgentConfig(**fields_), steps


def default_config(agent: str, **overrides) -> AgentConfig:
    """The default profile's main-part AgentConfig of ``agent`` (training_config), with ``overrides``
    replacing its fields."""
    return dataclasses.replace(training_config(agent, "default")[0], **overrides)


# ---------------------------------------------------------------------------
# The reward split (paper §4.3) and the horizon rule
# ---------------------------------------------------------------------------
def reward_of(terms: dict, names: tuple):
    """The sum of the named terms of R(t), from the env's ``info["reward_terms"]``,
    added in the order given."""
    total = terms[names[0]]
    for name in names[1:]:
        total = total + terms[name]
    return total


def hla_reward(terms: dict, config: AgentConfig | None = None):
    """R_HLA (paper §4.3) = balance + onoff + power, from the env's reward terms; ``config.hla_terms`` if
    given (an ablation that charges the HLA the temperature term too pays it R(t))."""
    return reward_of(terms, HLA_TERMS if config is None else config.hla_terms)


def lla_reward(terms: dict):
    """R_LLA (paper §4.3) = power + temperature, from the env's reward terms.

    The paper prints R_LLA = alpha_p p^lambda_p + alpha_c c^lambda_c; the
    constraint term is a penalty, as in R(t), so here it enters with its minus
    sign (the env's "temperature" term is already -alpha_c c^lambda_c).
    """
    return reward_of(terms, LLA_TERMS)


def task_reward(terms: dict):
    """R(t), the flat agents' reward: the sum of all four terms."""
    return reward_of(terms, TASK_TERMS)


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
    """Every on/off pattern of n chillers (1..MAX_PATTERN_CHILLERS), (2^n, n) bool; pattern i has chiller j
    on if bit j of i is 1."""
    checks.check_integer("n_chillers", n_chillers, 1, MAX_PATTERN_CHILLERS)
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
        self.goals = np.asarray(config.goals)          # the goal set: HRL's step goals, or MARL's one period
        # The HLA's action heads: (patterns, step goals) for HRL, (patterns,) for MARL
        self.heads = (len(self.patterns), len(self.goals)) if config.picks_goal else (len(self.patterns),)
        self.pattern = np.zeros((num_envs, n_chillers), dtype=bool)
        self.goal = np.zeros(num_envs, dtype=np.int64)
        self.left = np.zeros(num_envs, dtype=np.int64)

    def due(self) -> np.ndarray:
        return self.left == 0

    def decide(self, mask: np.ndarray, hla_action: np.ndarray):
        """Start new decisions in the buildings of ``mask`` from HLA actions (mask.sum(), H): the pattern of
        head 0 and the goal of head 1 (MARL, one head: its one period)."""
        self.pattern[mask] = self.patterns[hla_action[:, 0]]
        self.goal[mask] = self.goals[hla_action[:, 1] if hla_action.shape[1] > 1 else 0]
        self.left[mask] = self.goal[mask]

    def lla_observation(self, obs: np.ndarray) -> np.ndarray:
        """The LLA sees the env observation, the HLA's pattern, its step goal and the steps left (/ 48;
        paper §4.3: "the high level agent's action and step goal"); without the last two if the config's
        ``lla_goal_inputs`` is False."""
        if not self.config.lla_goal_inputs:
            return np.concatenate([obs, self.pattern], axis=1)
        return np.concatenate([obs, self.pattern, self.goal[:, None] / MAX_GOAL,
                               self.left[:, None] / MAX_GOAL], axis=1)

    def advance(self):
        self.left -= 1


def lla_obs_dim(env_obs_dim: int, n_chillers: int, config: AgentConfig | None = None) -> int:
    """Size of the LLA's observation: the env's, the pattern (n), the step goal and the steps left (the last
    two left out if ``config.lla_goal_inputs`` is False)."""
    return env_obs_dim + n_chillers + (2 if config is None or config.lla_goal_inputs else 0)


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
        """New options in the buildings of ``mask``, chosen at ``obs`` (B, O)
        with ``hla_action`` (mask.sum(), H)."""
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
        return (self.start_obs[mask], self.start_action[mask], self.option_return[mask], discount,
                next_obs[mask])


def decide_where_due(options: Options, hla: agents.Learner, obs: np.ndarray, explore: bool) -> tuple:
    """HIGH LEVEL: new decisions where the last one ran out; returns (due mask, HLA actions or None)."""
    due = options.due()
    hla_action = None
    if due.any():
        hla_action = hla.act(obs[due], explore).reshape(int(due.sum()), -1)
        options.decide(due, hla_action)
    return due, hla_action


def two_level_action(options: Options, hla: agents.Learner, lla: agents.Learner, obs: np.ndarray,
                     explore: bool, plant: sim.PlantConfig | None = None):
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
    # (B, n), already in the env's [-1, 1] setpoint units
    setpoints = lla.act(lla_obs, explore)
    flags = sim.encode_action(options.pattern, plant.setpoint_min_f, plant)[:, :n]   # the env's enable flags
    return np.concatenate([flags, setpoints], axis=1), lla_obs, due, hla_action


# ---------------------------------------------------------------------------
# Training
# ---------------------------------------------------------------------------
class _UpdateSchedule:
    """Fractional learner updates per vector step (e.g. 2.5 -> 2, 3, 2, 3, ...), and per transition stored.

    ``per_step`` updates are owed every vector step, and ``per_insert / batch_size`` for each transition the
    learner stores (ACME's samples per insert: each update samples ``batch_size`` transitions). The ratio of
    env steps (or of stored transitions) to learner updates stays fixed whatever the fraction.
    """

    def __init__(self, per_step: float, per_insert: float = 0.0, batch_size: int = 1):
        self.per_step, self.per_insert, self.batch_size, self.owed = per_step, per_insert, batch_size, 0.0

    def stored(self, transitions: int):
        """``transitions`` were stored: each owes its share of an update."""
        self.owed += transitions * self.per_insert / self.batch_size

    def take(self) -> int:
        """The whole updates owed now (one vector step's included); the fraction left is owed on."""
        self.owed += self.per_step
        n = int(self.owed)
        self.owed -= n
        return n


def hla_schedule(config: AgentConfig, batch_size: int) -> _UpdateSchedule:
    """The HLA's updates: ``config.hla_updates_per_step`` per vector step, or, if the config sets
    ``hla_samples_per_insert``, that many samples per transition it stores instead."""
    if config.hla_samples_per_insert is None:
        return _UpdateSchedule(config.hla_updates_per_step)
    return _UpdateSchedule(0.0, config.hla_samples_per_insert, batch_size)


def _run_updates(learner: agents.Learner, schedule: _UpdateSchedule) -> tuple:
    """The learner updates this vector step owes (once its replay can sample): (how many ran, the last one's
    stats or None)."""
    done, last = 0, None
    for _ in range(schedule.take()):
        if learner.can_update:
            last = learner.update()
            done += 1
    return done, last


class Trajectory:
    """One episode of B buildings, kept for n-step transitions (the flat agents and the LLA).

    ``record`` is called once a step with o_t (B, O), a_t (B, A), the scaled r_t (B,) and, for the LLA,
    where the high level decides anew at o_{t+1} (B,); with ``cut_at_decisions`` (the config's
    ``lla_cut_at_decisions``) an n-step transition stops there. ``store`` closes the episode with o_T and
    puts its n-step transitions into the learner's replay, with the horizon rule on the ones that reach the
    end of the episode.
    """

    def __init__(self, cut_at_decisions: bool = False):
        self.cut_at_decisions = cut_at_decisions
        self.obs, self.actions, self.rewards, self.stops = [], [], [], []

    def record(self, obs: np.ndarray, action: np.ndarray, reward: np.ndarray,
               decided: np.ndarray | None = None):
        self.obs.append(obs)
        self.actions.append(action)
        self.rewards.append(reward)
        if self.cut_at_decisions:
            self.stops.append(decided)

    def store(self, learner: agents.Learner, last_obs: np.ndarray, config: AgentConfig):
        self.obs.append(last_obs)
        stops = np.array(self.stops) if self.stops else None
        transitions = agents.n_step_transitions(np.array(self.obs), np.array(self.actions),
                                                np.array(self.rewards),
                                                learner.config.n_step, learner.config.gamma,
                                                terminated=horizon_discount(config) == 0.0, stops=stops)
        learner.observe(*transitions)


def train(agent: str, env_steps: int, seed: int = 0, config: AgentConfig | None = None,
          plant: sim.PlantConfig | None = None, scenario: sim.ScenarioConfig | None = None,
          reward: sim.RewardConfig | None = None, progress: bool = True, on_episode=None,
          snapshots=(), on_snapshot=None):
    """Train one agent on ``env_steps`` building-steps; returns (controller, log).

    Args:
        agent: a learned agent of the registry (registry.learned_agents()).
        env_steps: building-steps of experience (5 minutes each), 1..registry.MAX_STEPS; rounded up to
            whole episodes of ``config.num_envs`` buildings x 144 steps (registry.training_rounds), the same
            for every agent that is compared.
        seed: seeds everything (learners, scenario draws); the same seed gives the same controller.
        config: an AgentConfig (default: ``default_config(agent)``, the default profile's main training).
        plant, scenario, reward: simulator configs (default: the paper's task); the controller keeps them.
        progress: show a tqdm bar.
        on_episode: optional callable(env_steps_done) after each round of episodes (e.g. for a
            progress bar in another process).
        snapshots: env steps (integers in 1..``env_steps``, distinct) at which to hand the learners over to
            ``on_snapshot``: the snapshot at S is taken after the round at which a training of S steps
            would stop (``registry.training_rounds(S, num_envs)``), so it is that training, bit for bit
            (nothing in a training depends on its total length: tests/test_snapshots.py).
        on_snapshot: callable(S, controller, log) for each of ``snapshots``: the controller is a copy
            (``snapshot_of``: what saving and loading it would give, its replay empty), the log that of a
            training of S steps (``wall_time_s`` its training time so far). Taking it draws no random
            number and changes no learner; the time the callback takes is left out of ``wall_time_s``.
    Returns:
        controller, and a log dict: ``env_steps`` and ``episode_return`` (mean task return of each
        round of episodes, for Fig. 3), the per-level returns, wall time, the last update's stats and, for a
        two-level agent, ``hla`` (what its high level did in each round: HLADiagnostics).
    Raises:
        ValueError naming the argument (agent, config, env_steps, snapshots, on_snapshot) and its allowed
        values.
    """
    checks.check_choice("agent", agent, registry.learned_agents())
    checks.check(config is None or isinstance(config, AgentConfig),
                 f"config must be an AgentConfig (training_config builds one) or None, got {config!r}")
    config = config or default_config(agent)
    if config.agent != agent:
        config = dataclasses.replace(config, agent=agent)
    checks.check_integer("env_steps", env_steps, 1, registry.MAX_STEPS)
    check_snapshots(snapshots, env_steps)
    checks.check(on_snapshot is None or callable(on_snapshot),
                 f"on_snapshot must be a callable(env_steps, controller, log) or None, got {on_snapshot!r}")
    checks.check(on_snapshot is not None or not snapshots, "on_snapshot must be given with snapshots")
    env = sim.VecChillerPlantEnv(config.num_envs, plant, scenario, reward)
    B, T = config.num_envs, env.scenario.episode_steps
    rounds = registry.training_rounds(env_steps, B, T)
    # SNAPSHOTS: the one at S is taken after the round a training of S steps stops at. Nothing of a training
    # depends on its length: ``rounds`` sets only how long the loop runs (and the bar's total); the learners'
    # settings, replay size, update schedules and random draws are the same in every round whatever comes
    # after. So the snapshot at S is the S-step training, bit for bit (tests/test_snapshots.py).
    due = {}                                       # round -> the snapshots taken after it
    for steps in sorted(snapshots):
        due.setdefault(registry.training_rounds(steps, B, T), []).append(int(steps))
    rng = np.random.default_rng(seed)
    learner_seeds = rng.integers(0, 2**31, 2)
    log = {"agent": agent, "seed": seed, "env_steps": [], "episode_return": [], "episode_return_std": [],
           "level_returns": [], "config": dataclasses.asdict(config),
           "sim": {key: dataclasses.asdict(c)
                   for key, c in zip(SIM_CONFIGS, (env.plant, env.scenario, env.reward_config))}}
    bar = tqdm(total=rounds * B * T, desc=f"train {agent} seed {seed}", unit="step", disable=not progress,
               leave=False, mininterval=1.0)
    start, paused = time.perf_counter(), 0.0      # paused: seconds spent in on_snapshot, not training

    def after_round(done: int, controller):
        """Called by the trainers after round ``done`` (1..rounds) has been logged."""
        nonlocal paused
        if on_episode is not None:
            on_episode(done * B * T)
        for steps in due.get(done, ()):
            taken = time.perf_counter()
            so_far = _finished_log(log, taken - start - paused, done * B * T)
            on_snapshot(steps, snapshot_of(controller), so_far)
            paused += time.perf_counter() - taken

    trainer = train_flat if config.family == "flat" else train_two_level
    with agents.one_blas_thread():       # the bits of one thread, also under `import hvac_hrl` (CROSS_CPU.md)
        controller = trainer(env, config, rounds, rng, learner_seeds, log, bar, after_round)
    bar.close()
    wall_time_s = time.perf_counter() - start - paused
    return controller, _finished_log(log, wall_time_s, rounds * B * T, in_place=True)


def _finished_log(log: dict, wall_time_s: float, env_steps: int, in_place: bool = False) -> dict:
    """The log of a training that ends here: its wall time and total env steps added to a deep copy (so that
    training on does not change a snapshot's log), or to ``log`` itself if ``in_place``."""
    out = log if in_place else copy.deepcopy(log)
    out["wall_time_s"], out["total_env_steps"] = wall_time_s, env_steps
    return out


def check_snapshots(snapshots, env_steps: int):
    """ValueError unless ``snapshots`` is a tuple or list of distinct integers in 1..``env_steps``."""
    checks.check(isinstance(snapshots, (tuple, list, range))
                 and all(checks.is_integer(s) and 1 <= s <= env_steps for s in snapshots)
                 and len(set(snapshots)) == len(snapshots),
                 f"snapshots must be distinct integers in 1..{env_steps:,} (the training's env_steps), "
                 f"got {snapshots!r}")


def snapshot_of(controller):
    """A copy of a trained controller that shares no array with it: what ``save_controller`` then
    ``load_controller`` would give (same configs, weights, optimizer states, learner steps and random state;
    the replay left empty, as a loaded checkpoint's). Draws no random number of the training."""
    return _controller_from(_Arrays(checkpoint_arrays(controller)), "a snapshot")


def _episode_seeds(rng: np.random.Generator, num_envs: int) -> list:
    return [int(s) for s in rng.integers(0, 2**31, num_envs)]


def train_flat(env, config: AgentConfig, rounds: int, rng, learner_seeds, log, bar, after_round):
    """A flat agent: full env action every step, task reward R(t), n-step transitions.
    ``after_round(rounds_done, controller)`` after each round is logged (``train``'s)."""
    B, T = env.num_envs, env.scenario.episode_steps
    learner = agents.make_learner(config.preset, env.obs_dim, env.action_dim,
                                  seed=int(learner_seeds[0]), **config.learner_overrides)
    controller = FlatController(learner, config, env.plant, env.scenario, env.reward_config)   # live learner
    schedule, stats = _UpdateSchedule(config.updates_per_step), {}
    for episode in range(rounds):
        obs, info = env.reset(seed=_episode_seeds(rng, B))
        trajectory, returns = Trajectory(), np.zeros(B)
        for _ in range(T):
            action = learner.act(obs, explore=True)                              # act
            next_obs, _, _, _, info = env.step(action)                           # step
            r = task_reward(info["reward_terms"])
            trajectory.record(obs, action, config.reward_scale * r)              # store
            returns += r
            obs = next_obs
            last = _run_updates(learner, schedule)[1]                            # update
            stats = stats if last is None else {"learner": last}
            bar.update(B)
        trajectory.store(learner, obs, config)     # the episode's n-step transitions (horizon rule)
        _log_episode(log, (episode + 1) * B * T, returns, {"task": returns}, stats)  # log
        bar.set_postfix(ret=f"{returns.mean():.0f}")
        after_round(episode + 1, controller)
    return controller


def train_two_level(env, config: AgentConfig, rounds: int, rng, learner_seeds, log, bar, after_round):
    """HRL or MARL: the HLA stores one SMDP transition per decision, the LLA n-step transitions.
    ``after_round(rounds_done, controller)`` after each round is logged (``train``'s)."""
    B, T, n = env.num_envs, env.scenario.episode_steps, env.n_chillers
    heads = Options(B, n, config).heads
    hla = agents.make_learner(config.hla_preset, env.obs_dim, heads, seed=int(learner_seeds[0]),
                              **{**HLA_LEARNER, **config.hla_learner_overrides})
    lla = agents.make_learner(config.preset, lla_obs_dim(env.obs_dim, n, config), n,
                              seed=int(learner_seeds[1]), **config.learner_overrides)
    controller = HierarchicalController(hla, lla, config, n, env.plant, env.scenario, env.reward_config)
    schedules = Schedules(lla=_UpdateSchedule(config.updates_per_step),
                          hla=hla_schedule(config, hla.config.batch_size))
    diagnostics = HLADiagnostics(config, heads, hla_probe_states(env.plant, env.scenario, env.reward_config))
    log["hla"] = {"probes": diagnostics.probe_names, "step_goals": list(config.step_goals), "rounds": []}
    stats = {}
    for episode in range(rounds):
        obs, info = env.reset(seed=_episode_seeds(rng, B))
        returns, updated = _two_level_episode(env, config, hla, lla, obs, schedules, bar, diagnostics)
        stats.update(updated)                      # each level's last update so far
        log["hla"]["rounds"].append(diagnostics.end_round(hla, stats.get("hla")))
        _log_episode(log, (episode + 1) * B * T, returns["task"], returns, stats)
        bar.set_postfix(ret=f"{returns['task'].mean():.0f}")
        after_round(episode + 1, controller)
    return controller


@dataclass
class Schedules:
    """The two levels' update schedules (the LLA's per vector step; the HLA's: ``hla_schedule``)."""

    lla: _UpdateSchedule
    hla: _UpdateSchedule


def _two_level_episode(env, config: AgentConfig, hla, lla, obs, schedules: Schedules, bar,
                       diagnostics: HLADiagnostics) -> tuple:
    """One training episode of the hierarchy in B buildings.

    Returns (the unscaled returns per level {"task", "hla", "lla"}: (B,) each, the stats of each level's
    last update in this episode {"lla", "hla"}: a level that did not update is left out).
    """
    B, T, n = env.num_envs, env.scenario.episode_steps, env.n_chillers
    options = Options(B, n, config)
    recorder = OptionRecorder(obs, len(options.heads), hla.config.gamma)
    trajectory = Trajectory(cut_at_decisions=config.lla_cut_at_decisions)
    returns = {"task": np.zeros(B), "hla": np.zeros(B), "lla": np.zeros(B)}
    stats = {}
    for t in range(T):
        # HIGH LEVEL: pick chillers (and a step goal) where the last decision ran out;
        # LOW LEVEL: setpoints for this step, every building
        action, lla_obs, due, hla_action = two_level_action(options, hla, lla, obs, explore=True,
                                                            plant=env.plant)
        if hla_action is not None:
            recorder.open(due, obs, hla_action)
            diagnostics.decided(hla, obs[due], hla_action)
        next_obs, _, _, _, info = env.step(action)
        terms = info["reward_terms"]
        r_hla, r_lla = hla_reward(terms, config), lla_reward(terms)
        # STORE: the LLA's step (its next observation is known only after the next decision);
        # the HLA's options, each closed into one SMDP transition when its k steps or the episode end
        options.advance()
        ended = options.due() | (t == T - 1)
        trajectory.record(lla_obs, action[:, n:], config.lla_reward_scale * r_lla, options.due())
        recorder.add(config.reward_scale * r_hla)
        if ended.any():
            diagnostics.closed(recorder.steps[ended], options.goal[ended], t == T - 1)
            hla.observe(*recorder.close(ended, next_obs, horizon_discount(config) if t == T - 1 else 1.0))
            schedules.hla.stored(int(ended.sum()))
        for key, r in (("task", task_reward(terms)), ("hla", r_hla), ("lla", r_lla)):
            returns[key] += r
        obs = next_obs
        # UPDATE both levels, the LLA first
        last = _run_updates(lla, schedules.lla)[1]
        stats.update({} if last is None else {"lla": last})
        done, last = _run_updates(hla, schedules.hla)
        stats.update({} if last is None else {"hla": last})
        diagnostics.updated(done)
        bar.update(B)
    # END OF THE EPISODE: the LLA's last observation. When the horizon bootstraps, it must carry the
    # option the HLA would pick next where the last one ran out (not the stale one with left = 0);
    # otherwise it is a terminal placeholder whose value is never used.
    if horizon_discount(config) == 1.0:
        decide_where_due(options, hla, obs, explore=True)
    trajectory.store(lla, options.lla_observation(obs), config)
    return returns, stats


def _log_episode(log: dict, env_steps: int, task_returns, level_returns: dict, stats: dict):
    log["env_steps"].append(env_steps)
    log["episode_return"].append(float(np.mean(task_returns)))
    log["episode_return_std"].append(float(np.std(task_returns)))
    log["level_returns"].append({k: float(np.mean(v)) for k, v in level_returns.items()})
    log["last_update"] = {name: {k: float(v) for k, v in s.items()} for name, s in stats.items()}


# ---------------------------------------------------------------------------
# Looking inside the high level: what it chose, ran and valued, round by round
# (README, "Why HRL short-cycles")
# ---------------------------------------------------------------------------
def hla_probe_states(plant, scenario, reward) -> tuple:
    """(names, observations (P, O)) at which the HLA's critic is read every round: a scripted day of the
    evaluation scenario EVAL_SEED_BASE, one feedback-controlled chiller handed over at mid-episode
    (baselines.FeedbackPolicy swapping every 72 steps), at its start, just after its hand-over and at the
    step of its peak demand. Deterministic, no random number of the training used."""
    env = sim.ChillerPlantEnv(plant, scenario, reward)
    T = env.scenario.episode_steps
    controller = baselines.FeedbackPolicy(env.plant, n_on=env.reward_config.n_desired,
                                          swap_every=max(T // 2, 1), episode_steps=T)
    obs, info = env.reset(seed=EVAL_SEED_BASE)
    controller.reset(EVAL_SEED_BASE)
    observations, demand = [obs], []
    for _ in range(T):
        obs, _, _, _, info = env.step(controller.act(obs, info))
        observations.append(obs)
        demand.append(info["demand_kw"])
    steps = {"start": 0, "after hand-over": min(T // 2 + 1, T - 1), "load peak": int(np.argmax(demand)) + 1}
    return tuple(steps), np.array([observations[t] for t in steps.values()])


class HLADiagnostics:
    """What the high level did in one round of training episodes, for the log (``log["hla"]["rounds"]``):

    goal_counts      decisions per step goal (index of config.step_goals; MARL: its one period)
    pattern_counts   decisions per enable pattern (enable_patterns order)
    run_steps        steps the closed options actually ran, summed per step goal
                     (with goal_counts: their mean)
    transitions      HLA transitions stored; at_horizon: of them, closed by the 12-hour horizon; cut:
                     of those, closed before their step goal ran out
    updates          HLA updates
    entropy          mean entropy (nats) of each head's policy at the states it decided in
    eta, alpha, kl_rel   MPO's dual eta (the E-step's), the mean KL multiplier and KL / epsilon_policy of
                     the round's last HLA update (None before the first)
    q                the critic's expected value of every joint action at each probe state (hla_probe_states),
                     (P, J) in reward units (the critic's values / reward_scale)
    """

    def __init__(self, config: AgentConfig, heads: tuple, probes: tuple):
        self.config, self.heads, (self.probe_names, self.probes) = config, heads, probes
        self.goals = list(config.goals)
        self._reset()

    def _reset(self):
        G = len(self.goals)
        self.goal_counts, self.run_steps, self.pattern_counts = np.zeros(G, int), np.zeros(G, int), None
        self.transitions = self.at_horizon = self.cut = self.updates = 0
        self.entropy_sum, self.decisions = None, 0

    def decided(self, hla: agents.Learner, obs: np.ndarray, hla_action: np.ndarray):
        """Decisions taken at ``obs`` (D, O) with ``hla_action`` (D, H)."""
        counts = np.bincount(hla_action[:, 0], minlength=self.heads[0])
        self.pattern_counts = counts if self.pattern_counts is None else self.pattern_counts + counts
        goal_index = hla_action[:, 1] if hla_action.shape[1] > 1 else np.zeros(len(hla_action), int)
        self.goal_counts += np.bincount(goal_index, minlength=len(self.goals))
        logits, start, entropy = hla.policy(np.asarray(obs, dtype=np.float32)), 0, []
        for size in self.heads:
            log_p = agents.log_softmax(logits[:, start:start + size].astype(np.float64))
            entropy.append(-(np.exp(log_p) * log_p).sum(axis=1).sum())
            start += size
        self.entropy_sum = np.array(entropy) + (0.0 if self.entropy_sum is None else self.entropy_sum)
        self.decisions += len(obs)

    def updated(self, updates: int):
        """The HLA ran ``updates`` updates this step."""
        self.updates += updates

    def closed(self, steps: np.ndarray, goals: np.ndarray, at_horizon: bool):
        """Options closed after ``steps`` of their step ``goals`` (both (C,));
        ``at_horizon``: at the episode end."""
        index = np.searchsorted(self.goals, goals)
        np.add.at(self.run_steps, index, steps)
        self.transitions += len(steps)
        if at_horizon:
            self.at_horizon += len(steps)
            self.cut += int(np.sum(steps < goals))

    def end_round(self, hla: agents.Learner, last_update: dict | None) -> dict:
        """This round's record (see the class docstring); the counters start again."""
        scale = self.config.reward_scale
        last = last_update or {}
        record = {"goal_counts": self.goal_counts.tolist(), "run_steps": self.run_steps.tolist(),
                  "pattern_counts": [] if self.pattern_counts is None else self.pattern_counts.tolist(),
                  "transitions": self.transitions, "at_horizon": self.at_horizon, "cut": self.cut,
                  "updates": self.updates,
                  "entropy": [] if self.entropy_sum is None else (self.entropy_sum / self.decisions).tolist(),
                  "eta": last.get("eta"), "alpha": last.get("alpha"),
                  "kl_rel": last.get("kl_rel"),
                  "q": (hla.q_values(self.probes) / scale).tolist()}
        self._reset()
        return record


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
                             f"{self.plant.n_chillers}-chiller plant (sim.observation_names), "
                             f"got {obs.shape}")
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
            raise ValueError(f"n_chillers ({n_chillers}) must equal "
                             f"plant.n_chillers ({self.plant.n_chillers})")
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


def save_controller(controller, path: str, key: str = ""):
    """One .npz with the agent's config, the plant, scenario and reward configs and every learner's state,
    the ``key`` it was trained under (training_key; "" for none) and a checksum of its arrays.

    Written atomically (files.save_keyed_npz); load_controller checks both.
    """
    files.save_keyed_npz(path, key, checkpoint_arrays(controller))


def checkpoint_arrays(controller) -> dict:
    """The arrays ``save_controller`` writes (before its key and checksum); the learners' are views of the
    live parameters, so copy them (``snapshot_of``) or save them before training on."""
    arrays = {"format_version": np.array(agents.CHECKPOINT_VERSION),
              "agent_config": np.array(json.dumps(files.strict_json(controller.config)))}
    for name, value in (("plant_config", controller.plant), ("scenario_config", controller.scenario),
                        ("reward_config", controller.reward)):
        arrays[name] = np.array(json.dumps(dataclasses.asdict(value)))
    if isinstance(controller, HierarchicalController):
        arrays["n_chillers"] = np.array(controller.n_chillers)
        parts = {"hla": controller.hla, "lla": controller.lla}
    else:
        parts = {"flat": controller.learner}
    for prefix, learner in parts.items():
        arrays.update({f"{prefix}/{k}": v for k, v in learner.state_dict().items()})
    return arrays


def _learner_from(data, prefix: str, path: str) -> agents.Learner:
    """The learner stored under ``prefix/``,
    after checking every array its config needs is there, in shape."""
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
        saved = files.parse_json(str(data[key]))
        fields_ = {k: tuple(v) if isinstance(v, list) else v for k, v in saved.items()}
        return cls(**fields_)
    except (TypeError, ValueError, AttributeError) as error:   # not JSON, a field sim.py lacks, a bad value
        raise CheckpointError(f"{path}: {key} does not make a sim.{cls.__name__} ({type(error).__name__}: "
                              f"{error})") from error


def _controller_from(data, path: str):
    config = AgentConfig(**files.parse_json(str(data["agent_config"])))
    plant, scenario, reward = (_sim_config_from(data, key, path) for key in SIM_CONFIGS)
    if config.family == "flat":
        return FlatController(_learner_from(data, "flat", path), config, plant, scenario, reward)
    if "n_chillers" not in data.files:
        raise CheckpointError(f"{path}: missing the array n_chillers "
                              f"(the plant the {config.agent} agent controls)")
    n = int(data["n_chillers"])
    return HierarchicalController(_learner_from(data, "hla", path), _learner_from(data, "lla", path),
                                  config, n, plant, scenario, reward)


def load_controller(path: str, key: str | None = None):
    """The controller ``save_controller`` wrote: same configs, same greedy actions.

    ``key``: the training key it must have been saved under (None: any); its checksum is checked always.
    Raises:
        FileNotFoundError: no file at ``path``.
        CheckpointError (a ValueError): the file is not an .npz, is truncated or damaged, was saved under
            another key, was edited since (its checksum), was written by another version of the code (its
            ``format_version``), lacks arrays, or holds arrays of the wrong shape or non-finite values; the
            message names the file and the fault.
    """
    if not os.path.lexists(path):
        raise FileNotFoundError(f"no checkpoint at {path}")
    if os.path.isdir(path):
        raise CheckpointError(f"{path}: a folder, not a checkpoint")
    try:
        arrays = files.read_npz(path)
        if "agent_config" not in arrays:
            raise CheckpointError(f"{path}: missing the array agent_config (not a hvac_hrl checkpoint?)")
        agents.check_checkpoint_version(arrays.get("format_version"), path)   # before the key: an old layout
        data = _Arrays(files.check_keyed_arrays(arrays, key))
    except files.StaleFile as error:
        raise CheckpointError(f"{path}: {error}") from None
    except CheckpointError:
        raise
    except ValueError as error:                                                 # the version check
        raise CheckpointError(str(error)) from None
    try:
        return _controller_from(data, path)
    except CheckpointError:
        raise
    except (OSError, ValueError, EOFError, KeyError, TypeError, zipfile.BadZipFile) as error:
        raise CheckpointError(f"{path}: damaged checkpoint (truncated, corrupt, or from another version "
                              f"of the code): {type(error).__name__}: {error}") from error


class _Arrays(dict):
    """A loaded checkpoint's arrays with the ``files`` attribute of an NpzFile
    (what the readers above use)."""

    @property
    def files(self):
        return list(self)


# ---------------------------------------------------------------------------
# Command line
# ---------------------------------------------------------------------------
def number_label(value: float) -> str:
    """A float as a short name that reads back as the same float: 10.0 -> '10', 0.3 -> '0.3'."""
    text = repr(float(value))
    return text[:-2] if text.endswith(".0") else text


def _agent_help() -> str:
    return "; ".join([f"{name}: {registry.spec(name).description}" for name in registry.learned_agents()
                      if registry.spec(name).group != "grid"] + [registry.grid_help()])


def _parser() -> argparse.ArgumentParser:
    default = registry.PROFILES["default"]
    parser = argparse.ArgumentParser(
        description="Train one agent of Wong et al. (2022, arXiv:2209.08112) on the chiller-plant simulator, "
                    "save it and its training log, and evaluate it greedily. It trains exactly what "
                    "reproduce.py trains for the same --profile and --part: hvac_hrl.training_config(AGENT, "
                    "PROFILE, PART) (buildings, updates per step, HLA updates per step, learner overrides, "
                    "env steps), and saves it under the same name (registry.training_key), so a training of "
                    "other settings never replaces it and --out OUT/checkpoints hands it to "
                    "reproduce.py --out OUT.")
    checks.add_once(parser, "--agent", choices=registry.learned_agents(), required=True, metavar="AGENT",
                    help=_agent_help())
    checks.add_once(parser, "--profile", choices=sorted(registry.PROFILES), default="default",
                    help=f"training budget of reproduce.py (default: default = {default.steps:,} env steps, "
                         f"{default.num_envs} buildings, {default.updates_per_step:g} updates per step, HLA "
                         f"{default.hla_updates_per_step:g}; paper = {registry.PROFILES['paper'].steps:,} "
                         "steps as in the paper's Fig. 3; quick = a smoke test)")
    checks.add_once(parser, "--part", choices=registry.PARTS, default="main",
                    help=f"main: the agents of paper §5.4; limited: §5.5's 28 days "
                         f"({registry.LIMITED_STEPS:,} steps, {default.limited_envs} buildings) "
                         "(default main)")
    trained = registry.trained_steps(default.steps, default.num_envs)     # what training really runs
    checks.add_once(parser, "--steps", type=int, default=None,
                    help="override the profile's env steps (5 minutes each), rounded up to whole rounds of "
                         f"buildings x 144 steps: the default profile's {default.steps:,} train {trained:,} "
                         f"steps = {trained * sim.PlantConfig().step_s / 86400:,.0f} simulated days; 1.."
                         f"{registry.MAX_STEPS:,}, 100 x the paper's 1M (more is a typo, not a plan)")
    checks.add_once(parser, "--seed", type=int, default=0,
                    help=f"seeds the learners and the scenarios, 0..{MAX_SEED:,} (default 0)")
    checks.add_once(parser, "--envs", type=int, default=None,
                    help=f"override the profile's buildings simulated side by side while training, "
                         f"1..{registry.MAX_ENVS:,} (bench.py's largest batch; memory grows with it)")
    checks.add_once(parser, "--plant", choices=sim.PLANT_PRESETS, default="paper",
                    help="plant preset (sim.plant_preset; default paper: start-ups as the paper's Fig. 5 "
                         "allows; realistic: manufacturers' soft-load and anti-recycle timers)")
    checks.add_once(parser, "--chillers", type=int, default=None,
                    help=f"chillers in the plant, 1..{MAX_PATTERN_CHILLERS} (a two-level agent enumerates "
                         "2^n enable patterns) (default: the preset's, 2 as in paper §5.2)")
    checks.add_once(parser, "--n-desired", type=int, default=None,
                    help="n_d, chillers that should run at all times, 0..--chillers (default 1, paper §5.2)")
    parser.add_argument("--reward", action="append", default=[], metavar="KEY=VALUE",
                        help="change a weight or constant of the task reward, a sim.RewardConfig field "
                             f"({', '.join(sim.REWARD_FIELDS)}), e.g. --reward alpha_h=10; repeatable, "
                             "each field once (default: the paper's, §5.3)")
    checks.add_once(parser, "--out", default="runs",
                    help="folder for <name>.npz (the controller) and <name>_log.json, <name> = "
                         "registry.training_key (<agent>_<part>_seed<S>_<hash of everything that defines the "
                         "training>) (default runs/); checked before training: a folder of files this "
                         "program did not write is refused")
    checks.add_once(parser, "--eval-seeds", type=int, default=None,
                    help=f"evaluation episodes after training, "
                         f"seeds {EVAL_SEED_BASE:,}.., 0..{registry.MAX_EVAL_SEEDS:,} "
                         f"(default: the profile's, {default.eval_seeds} for default; 0 skips)")
    checks.add_once(parser, "--snapshots", type=_step_list, default=(), metavar="S1,S2,...",
                    help="also save the training at these env steps (1..--steps), each under the name of the "
                         "training of that many steps (it is that training) if not saved yet (default: none)")
    checks.add_once(parser, "--force", action="store_true",
                    help="train even if the training is already saved in --out (it is replaced), and write "
                         "into an --out that holds files this program did not write")
    return parser


def _step_list(text: str) -> tuple:
    """--snapshots' value: comma-separated whole env steps, e.g. '100000,200000' -> (100000, 200000)."""
    try:
        return tuple(int(part) for part in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be whole env steps separated by commas, got {text!r}") \
            from None


def _run_from_args(args, parser) -> tuple:
    """(AgentConfig, env steps, plant, reward, eval seeds) from the parsed flags;
    bad values exit with code 2."""
    for name, low, high in (("steps", 1, registry.MAX_STEPS), ("envs", 1, registry.MAX_ENVS),
                            ("chillers", 1, MAX_PATTERN_CHILLERS), ("seed", 0, MAX_SEED),
                            ("eval_seeds", 0, registry.MAX_EVAL_SEEDS)):
        value = getattr(args, name)
        if value is not None and not low <= value <= high:
            parser.error(f"--{name.replace('_', '-')} must be in {low:,}..{high:,}, got {value:,}")
    plant = sim.plant_preset(args.plant)
    if args.chillers is not None:
        plant = dataclasses.replace(plant, n_chillers=args.chillers)
    n_desired = 1 if args.n_desired is None else args.n_desired
    if not 0 <= n_desired <= plant.n_chillers:
        parser.error(f"--n-desired must be in 0..{plant.n_chillers} (the plant's chillers), got {n_desired}")
    try:
        changes = sim.reward_overrides(args.reward, n_desired)
    except ValueError as error:
        parser.error(str(error))
    reward = dataclasses.replace(sim.RewardConfig(), n_desired=n_desired, **changes)
    config, steps = training_config(args.agent, args.profile, args.part)
    if args.envs is not None:
        config = dataclasses.replace(config, num_envs=args.envs)
    eval_seeds = registry.PROFILES[args.profile].eval_seeds if args.eval_seeds is None else args.eval_seeds
    steps = steps if args.steps is None else args.steps
    try:
        check_snapshots(args.snapshots, steps)
    except ValueError:
        parser.error(f"--snapshots must be distinct env steps in 1..{steps:,} (the training's), "
                     f"got {','.join(map(str, args.snapshots))}")
    return config, steps, plant, reward, eval_seeds


def check_log(log: dict):
    """ValueError (or KeyError, TypeError) unless ``log`` is a training log of ``train``: per round a number
    of env steps (increasing) and finite returns, the same number of each, a finite wall time >= 0."""
    steps, returns = log["env_steps"], log["episode_return"]
    checks.check(isinstance(steps, list) and isinstance(returns, list) and len(steps) == len(returns) >= 1,
                 "env_steps and episode_return must be lists of the same length >= 1")
    checks.check(all(checks.is_integer(s) for s in steps) and steps == sorted(set(steps)) and steps[0] >= 1,
                 "env_steps must be increasing integers")
    checks.check(all(checks.is_real(r) for r in returns), "episode_return must hold finite numbers")
    checks.check_number("wall_time_s", log["wall_time_s"], 0.0)
    checks.check_integer("total_env_steps", log["total_env_steps"], steps[-1], steps[-1])


def save_training(controller, log: dict, folder: str, key: str):
    """The controller and its log (``registry.training_files``), each under its key, atomically; the
    checkpoint last, so that its presence marks the training done."""
    checkpoint, log_path = registry.training_files(folder, key)
    files.write_keyed_json(log_path, key, log)
    save_controller(controller, checkpoint, key)


def is_saved(folder: str, key: str) -> bool:
    """Whether the training ``key`` is saved in ``folder`` and passes its checks (registry.is_trained, this
    module's check_log); one that is there but does not is reported, and False."""
    try:
        return registry.is_trained(folder, key, check_log)
    except files.StaleFile as error:
        print(f"warning: {registry.training_files(folder, key)[0]} cannot be used ({error}); saving it again")
        return False


def snapshot_saver(folder: str, keys: dict):
    """An ``on_snapshot`` for ``train`` that saves the snapshot at S (save_training) under ``keys[S]``, the
    training key of S steps, unless that training is saved in ``folder`` already (it is not rewritten).
    The snapshot is saved before training goes on; its log is the S-step training's."""
    def on_snapshot(steps: int, controller, log: dict):
        if not is_saved(folder, keys[steps]):
            save_training(controller, log, folder, keys[steps])
            print(f"snapshot at {steps:,} env steps: saved {registry.training_files(folder, keys[steps])[0]}")
    return on_snapshot


def load_training(folder: str, key: str) -> tuple:
    """(controller, log) saved by save_training under ``key``; CheckpointError or files.StaleFile if either
    is missing, damaged, of another key or of the wrong structure."""
    checkpoint, log_path = registry.training_files(folder, key)
    return load_controller(checkpoint, key), files.read_keyed_json(log_path, key, check_log)


def main(argv=None):
    """The command line (see --help): train one agent, save it under its training key, evaluate it."""
    files.guard_streams("continue")
    parser = _parser()
    args = parser.parse_args(argv)
    config, steps, plant, reward, eval_seeds = _run_from_args(args, parser)
    problem = files.out_folder_problem(args.out, ours=registry.TRAINING_FILES, force=args.force)
    if problem:                                   # before any training: a bad --out must not cost a run
        parser.error(problem)
    sim_configs = {"plant": plant, "scenario": sim.ScenarioConfig(), "reward": reward}
    code = registry.training_code()

    def key_of(env_steps: int) -> str:            # the name of this training at env_steps (a snapshot's too)
        return registry.training_key(args.agent, args.part, args.seed, env_steps, config, sim_configs, code)

    key = key_of(steps)
    checkpoint = registry.training_files(args.out, key)[0]
    # the snapshots still to save (the one at --steps is the training itself; one saved is never rewritten)
    snapshots = {s: key_of(s) for s in args.snapshots if s != steps and not is_saved(args.out, key_of(s))}
    saved = None
    if not args.force and os.path.lexists(checkpoint):
        try:
            saved = load_training(args.out, key)
            print(f"already trained: {checkpoint} (the same agent, settings, seed, task and code); "
                  f"--force retrains it")
        except (CheckpointError, files.StaleFile) as error:
            print(f"warning: {checkpoint} cannot be used ({error}); training it again")
    if saved is None or snapshots:
        until = steps                # a training saved already is trained again as far as its last snapshot
        if saved is not None:
            until = max(snapshots)
            print(f"training it again up to {until:,} env steps for its snapshots at "
                  f"{', '.join(f'{s:,}' for s in snapshots)} (the same training; {checkpoint} is kept)")
        agents.use_fast_allocator()
        trained = train(args.agent, until, args.seed, config, plant=plant, reward=reward,
                        snapshots=tuple(snapshots), on_snapshot=snapshot_saver(args.out, snapshots))
        if saved is None:
            saved = trained
            save_training(*saved, args.out, key)
            print(f"trained {args.agent} on {saved[1]['total_env_steps']:,} env steps "
                  f"in {saved[1]['wall_time_s']:.0f} s; "
                  f"last episode return {saved[1]['episode_return'][-1]:.0f}; saved {checkpoint}")
    if eval_seeds:
        result = baselines.evaluate(saved[0], range(EVAL_SEED_BASE, EVAL_SEED_BASE + eval_seeds))
        for name, value in result["mean"].items():
            print(f"  {name:<26} {value:10.2f}")
    return files.exit_status()


def run_command_line():
    """``python hvac_hrl.py``: main(), Ctrl-C as one line and exit code 130, a file it cannot write (a full
    disk, a read-only --out) as one line and exit code 1."""
    try:
        sys.exit(main())
    except KeyboardInterrupt:      # Ctrl-C: one line, not a traceback; exit code 130 as a shell gives
        print("\ninterrupted; the unfinished training was not saved", file=sys.stderr)   # below the bar
        sys.exit(130)
    except OSError as error:
        if error.errno not in files.WRITE_ERRORS:
            raise
        sys.exit(files.cannot_write(error, "--out", "the trainings and snapshots saved in --out"))


if __name__ == "__main__":
    run_command_line()
