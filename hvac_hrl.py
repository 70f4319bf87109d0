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

Command line:
    python hvac_hrl.py --agent hrl --steps 200000 --seed 0 --out runs/
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import time
from dataclasses import dataclass, field

import numpy as np
from tqdm import tqdm

import agents
import sim

AGENTS = ("hrl", "marl", "dmpo", "ddpg", "d4pg")
FLAT_AGENTS = ("dmpo", "ddpg", "d4pg")
STEP_GOALS = (1, 3, 6, 12, 24, 48)   # 5 min .. 4 h (paper §4.3); a coarse set that includes 1 and 48
MARL_PERIOD = 12                     # paper §5.1: the MARL high-level agent acts every hour
MAX_GOAL = 48                        # 4 h, the scale of the LLA's step-goal inputs


# ---------------------------------------------------------------------------
# Configuration
# ---------------------------------------------------------------------------
@dataclass
class AgentConfig:
    """How an agent is built and trained. Every field is saved with the controller.

    The reward scales map returns into the critics' support [v_min, v_max] = [-150, 150]
    (ACME's default): per step, R(t) is in about [-850, 34], R_HLA in [-25, 34],
    R_LLA in [-800, 4], and a 144-step discounted return is at most ~76 steps' worth.
    """

    agent: str = "hrl"
    num_envs: int = 32                 # buildings stepped together while training
    updates_per_step: float = 8.0      # learner updates per vector step (flat agent, LLA)
    hla_updates_per_step: float = 2.0  # HLA updates per vector step (its transitions are fewer)
    step_goals: tuple = STEP_GOALS     # HRL: the HLA's choices of k
    marl_period: int = MARL_PERIOD     # MARL: steps between the HLA's decisions
    reward_scale: float = 0.05         # flat agents and the HLA: 34 / step -> ~130 over an episode
    lla_reward_scale: float = 0.25     # LLA: ~3 / step in band -> ~57; a violation of 1 °F costs 0.5
    bootstrap_at_horizon: bool = False  # see _horizon_discount
    learner: dict = field(default_factory=dict)      # LearnerConfig overrides, flat agent or LLA
    hla_learner: dict = field(default_factory=dict)  # LearnerConfig overrides, HLA

    def __post_init__(self):
        self.step_goals = tuple(int(k) for k in self.step_goals)
        as_tuples = lambda d: {k: tuple(v) if isinstance(v, list) else v for k, v in dict(d).items()}
        self.learner, self.hla_learner = as_tuples(self.learner), as_tuples(self.hla_learner)  # JSON round trip
        checks = [
            (self.agent in AGENTS, f"agent must be one of {AGENTS}, got {self.agent!r}"),
            (self.num_envs >= 1, f"num_envs must be >= 1, got {self.num_envs}"),
            (self.updates_per_step >= 0 and self.hla_updates_per_step >= 0, "updates per step must be >= 0"),
            (len(self.step_goals) >= 1 and min(self.step_goals) >= 1 and max(self.step_goals) <= MAX_GOAL,
             f"step_goals must be in 1..{MAX_GOAL}, got {self.step_goals}"),
            (1 <= self.marl_period <= MAX_GOAL, f"marl_period must be in 1..{MAX_GOAL}, got {self.marl_period}"),
            (self.reward_scale > 0 and self.lla_reward_scale > 0, "reward scales must be > 0"),
        ]
        for ok, message in checks:
            if not ok:
                raise ValueError(f"AgentConfig: {message}")


def _horizon_discount(config: AgentConfig) -> float:
    """What a transition that reaches the 12-hour horizon multiplies its gamma^k by.

    Neither agent bootstraps there (0.0) by default: the 12-hour episode is the
    task itself (the balance entropy restarts with every episode, paper §3.2),
    and the time of day is in the observation, so the value after the last step
    is zero by definition and the finite-horizon value is a function of the
    observation. ``bootstrap_at_horizon=True`` treats the horizon as a time-limit
    truncation instead (1.0), as ACME's environment loop would.
    """
    return 1.0 if config.bootstrap_at_horizon else 0.0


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
        if self.config.agent == "hrl":
            return (len(self.patterns), len(self.config.step_goals))
        return (len(self.patterns),)

    def due(self) -> np.ndarray:
        return self.left == 0

    def decide(self, mask: np.ndarray, hla_action: np.ndarray):
        """Start new decisions in the buildings of ``mask`` from HLA actions (mask.sum(), H)."""
        self.pattern[mask] = self.patterns[hla_action[:, 0]]
        if self.config.agent == "hrl":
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
    return env_obs_dim + n_chillers + 2


def two_level_action(options: Options, hla: agents.Learner, lla: agents.Learner, obs: np.ndarray, explore: bool):
    """One step of the hierarchy for B buildings.

    HIGH LEVEL, where the last decision has run out: pick chillers (and, for
    HRL, a step goal). LOW LEVEL, everywhere: setpoints for this step.
    Returns (env action (B, 2n), LLA observation, due mask, HLA actions of the due buildings).
    """
    due = options.due()
    hla_action = None
    if due.any():
        hla_action = hla.act(obs[due], explore).reshape(int(due.sum()), -1)
        options.decide(due, hla_action)
    lla_obs = options.lla_observation(obs)
    setpoints = lla.act(lla_obs, explore)
    action = np.concatenate([np.where(options.pattern, 1.0, -1.0), setpoints], axis=1)
    return action, lla_obs, due, hla_action


# ---------------------------------------------------------------------------
# Controllers: reset(seed=None), act(obs, info) -> env action; greedy
# ---------------------------------------------------------------------------
class FlatController:
    """A trained flat agent (DMPO, DDPG, D4PG): its greedy action every step."""

    def __init__(self, learner: agents.Learner, config: AgentConfig):
        self.learner, self.config = learner, config

    def reset(self, seed=None):
        self.reset_batch(1)

    def reset_batch(self, num_envs: int):
        pass

    def act_batch(self, obs, info=None) -> np.ndarray:
        return self.learner.act(obs, explore=False)

    def act(self, obs, info=None) -> np.ndarray:
        return self.act_batch(np.asarray(obs)[None])[0]


class HierarchicalController:
    """A trained HRL or MARL pair: the HLA decides when due, the LLA sets setpoints every step."""

    def __init__(self, hla: agents.Learner, lla: agents.Learner, config: AgentConfig, n_chillers: int):
        self.hla, self.lla, self.config, self.n_chillers = hla, lla, config, n_chillers
        self.reset()

    def reset(self, seed=None):
        self.reset_batch(1)

    def reset_batch(self, num_envs: int):
        self.options = Options(num_envs, self.n_chillers, self.config)

    def act_batch(self, obs, info=None) -> np.ndarray:
        action = two_level_action(self.options, self.hla, self.lla, obs, explore=False)[0]
        self.options.advance()
        return action

    def act(self, obs, info=None) -> np.ndarray:
        return self.act_batch(np.asarray(obs)[None])[0]


def save_controller(controller, path: str):
    """One .npz with the agent's config and every learner's state; written atomically."""
    arrays = {"agent_config": np.array(json.dumps(dataclasses.asdict(controller.config)))}
    if isinstance(controller, HierarchicalController):
        arrays["n_chillers"] = np.array(controller.n_chillers)
        parts = {"hla": controller.hla, "lla": controller.lla}
    else:
        parts = {"flat": controller.learner}
    for prefix, learner in parts.items():
        arrays.update({f"{prefix}/{k}": v for k, v in learner.state_dict().items()})
    agents.save_npz(path, arrays)


def _learner_from(data, prefix: str) -> agents.Learner:
    state = {k[len(prefix) + 1:]: data[k] for k in data.files if k.startswith(prefix + "/")}
    learner = agents.Learner(agents.config_from_json(str(state["config"])))
    learner.load_state_dict(state)
    return learner


def load_controller(path: str):
    """The controller ``save_controller`` wrote: same config, same greedy actions."""
    with np.load(path) as data:
        config = AgentConfig(**json.loads(str(data["agent_config"])))
        if config.agent in FLAT_AGENTS:
            return FlatController(_learner_from(data, "flat"), config)
        return HierarchicalController(_learner_from(data, "hla"), _learner_from(data, "lla"), config,
                                      int(data["n_chillers"]))


# ---------------------------------------------------------------------------
# Training
# ---------------------------------------------------------------------------
def default_config(agent: str, **overrides) -> AgentConfig:
    return AgentConfig(agent=agent, **overrides)


class _UpdateSchedule:
    """Fractional learner updates per vector step (e.g. 2.5 -> 2, 3, 2, 3, ...)."""

    def __init__(self, per_step: float):
        self.per_step, self.owed = per_step, 0.0

    def take(self) -> int:
        self.owed += self.per_step
        n = int(self.owed)
        self.owed -= n
        return n


def _run_updates(learner: agents.Learner, schedule: _UpdateSchedule, stats: dict, name: str):
    for _ in range(schedule.take()):
        if learner.can_update:
            stats[name] = learner.update()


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
        config: AgentConfig (default: ``default_config(agent)``).
        plant, scenario, reward: simulator configs (default: the paper's task).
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
           "level_returns": [], "config": dataclasses.asdict(config)}
    bar = tqdm(total=rounds * B * T, desc=f"train {agent} seed {seed}", unit="step", disable=not progress,
               leave=False, mininterval=1.0)
    start = time.perf_counter()
    if agent in FLAT_AGENTS:
        controller = _train_flat(env, config, rounds, rng, learner_seeds, log, bar, on_episode)
    else:
        controller = _train_two_level(env, config, rounds, rng, learner_seeds, log, bar, on_episode)
    bar.close()
    log["wall_time_s"] = time.perf_counter() - start
    log["total_env_steps"] = rounds * B * T
    return controller, log


def _episode_seeds(rng: np.random.Generator, num_envs: int) -> list:
    return [int(s) for s in rng.integers(0, 2**31, num_envs)]


def _train_flat(env, config: AgentConfig, rounds: int, rng, learner_seeds, log, bar, on_episode):
    """A flat agent: full env action every step, task reward R(t), n-step transitions."""
    B, T = env.num_envs, env.scenario.episode_steps
    learner = agents.make_learner(config.agent, env.obs_dim, env.action_dim, seed=int(learner_seeds[0]),
                                  **config.learner)
    gamma, n_step = learner.config.discount, learner.config.n_step
    schedule, stats = _UpdateSchedule(config.updates_per_step), {}
    for episode in range(rounds):
        obs, info = env.reset(seed=_episode_seeds(rng, B))
        trajectory_obs, trajectory_actions, rewards, returns = [obs], [], [], np.zeros(B)
        for t in range(T):
            action = learner.act(obs, explore=True)                              # act
            next_obs, _, _, _, info = env.step(action)                           # step
            r = task_reward(info["reward_terms"])
            trajectory_obs.append(next_obs)                                      # store
            trajectory_actions.append(action)
            rewards.append(config.reward_scale * r)
            returns += r
            obs = next_obs
            _run_updates(learner, schedule, stats, "learner")                    # update
            bar.update(B)
        # End of the 12-hour episode: n-step transitions; the last ones do not bootstrap
        # past the horizon unless configured to (see _horizon_discount).
        transitions = agents.n_step_transitions(np.array(trajectory_obs), np.array(trajectory_actions),
                                                np.array(rewards), n_step, gamma,
                                                terminated=not config.bootstrap_at_horizon)
        learner.observe(*transitions)
        _log_episode(log, (episode + 1) * B * T, returns, {"task": returns}, stats, on_episode)  # log
        bar.set_postfix(ret=f"{returns.mean():.0f}")
    return FlatController(learner, config)


def _train_two_level(env, config: AgentConfig, rounds: int, rng, learner_seeds, log, bar, on_episode):
    """HRL or MARL: the HLA stores one SMDP transition per decision, the LLA n-step transitions."""
    B, T, n = env.num_envs, env.scenario.episode_steps, env.n_chillers
    options = Options(B, n, config)
    hla = agents.make_learner("dmpo_discrete", env.obs_dim, options.heads, seed=int(learner_seeds[0]),
                              **config.hla_learner)
    lla = agents.make_learner("dmpo", lla_obs_dim(env.obs_dim, n), n, seed=int(learner_seeds[1]),
                              **config.learner)
    gamma, n_step, horizon = lla.config.discount, lla.config.n_step, _horizon_discount(config)
    hla_gamma = hla.config.discount
    lla_schedule, hla_schedule, stats = _UpdateSchedule(config.updates_per_step), \
        _UpdateSchedule(config.hla_updates_per_step), {}
    for episode in range(rounds):
        obs, info = env.reset(seed=_episode_seeds(rng, B))
        options = Options(B, n, config)
        # the decision each building is running: where it started, what it chose, what it has earned
        start_obs = np.zeros_like(obs)
        start_action = np.zeros((B, len(options.heads)), dtype=np.int64)
        option_return, option_steps = np.zeros(B), np.zeros(B, dtype=np.int64)
        lla_obs_list, lla_actions, lla_rewards = [], [], []
        returns = {"task": np.zeros(B), "hla": np.zeros(B), "lla": np.zeros(B)}
        for t in range(T):
            # HIGH LEVEL: pick chillers (and a step goal) where the last decision ran out;
            # LOW LEVEL: setpoints for this step, every building
            action, lla_obs, due, hla_action = two_level_action(options, hla, lla, obs, explore=True)
            if hla_action is not None:
                start_obs[due], start_action[due] = obs[due], hla_action
                option_return[due], option_steps[due] = 0.0, 0
            next_obs, _, _, _, info = env.step(action)
            terms = info["reward_terms"]
            r_hla, r_lla = hla_reward(terms), lla_reward(terms)
            # STORE. The LLA's trajectory, for n-step transitions at the episode's end.
            lla_obs_list.append(lla_obs)
            lla_actions.append(action[:, n:])
            lla_rewards.append(config.lla_reward_scale * r_lla)
            # The HLA's option earns gamma^j r_HLA at its j-th step. It ends when its k steps
            # are done or when the episode does (then it ran fewer than k steps). Its transition
            # spans the steps it ran: discount gamma^steps (times the horizon rule at the end).
            option_return += hla_gamma ** option_steps * (config.reward_scale * r_hla)
            option_steps += 1
            options.advance()
            ended = options.due() | (t == T - 1)
            if ended.any():
                discount = hla_gamma ** option_steps[ended] * (horizon if t == T - 1 else 1.0)
                hla.observe(start_obs[ended], start_action[ended], option_return[ended], discount,
                            next_obs[ended])
            for key, r in (("task", task_reward(terms)), ("hla", r_hla), ("lla", r_lla)):
                returns[key] += r
            obs = next_obs
            # UPDATE both levels
            _run_updates(lla, lla_schedule, stats, "lla")
            _run_updates(hla, hla_schedule, stats, "hla")
            bar.update(B)
        # End of the episode: the LLA's n-step transitions (its last observation, after the
        # horizon, is only a placeholder when nothing bootstraps there).
        lla_obs_list.append(options.lla_observation(obs))
        transitions = agents.n_step_transitions(np.array(lla_obs_list), np.array(lla_actions),
                                                np.array(lla_rewards), n_step, gamma,
                                                terminated=not config.bootstrap_at_horizon)
        lla.observe(*transitions)
        _log_episode(log, (episode + 1) * B * T, returns["task"], returns, stats, on_episode)
        bar.set_postfix(ret=f"{returns['task'].mean():.0f}")
    return HierarchicalController(hla, lla, config, n)


def _log_episode(log: dict, env_steps: int, task_returns, level_returns: dict, stats: dict, on_episode):
    log["env_steps"].append(env_steps)
    log["episode_return"].append(float(np.mean(task_returns)))
    log["episode_return_std"].append(float(np.std(task_returns)))
    log["level_returns"].append({k: float(np.mean(v)) for k, v in level_returns.items()})
    log["last_update"] = {name: {k: float(v) for k, v in s.items()} for name, s in stats.items()}
    if on_episode is not None:
        on_episode(env_steps)


# ---------------------------------------------------------------------------
# Evaluation
# ---------------------------------------------------------------------------
TERMS = ("balance", "onoff", "power", "temperature")


TRACED = ("temperature_f", "power_kw", "startup_kw", "enabled", "setpoints_f")


def run_episodes(controller, seeds, plant=None, scenario=None, reward=None, progress: bool = False) -> dict:
    """One greedy episode per seed; per-step traces, (E, T) or (E, T, n) arrays.

    Controllers with ``act_batch`` run all seeds together in one vector env
    (building i is identical to a single env reset with seeds[i]); the others
    (HBP, the model-based reference) run one single env per seed.
    """
    seeds = [int(s) for s in seeds]
    if hasattr(controller, "act_batch"):
        env = sim.VecChillerPlantEnv(len(seeds), plant, scenario, reward)
        obs, info = env.reset(seed=seeds)
        controller.reset_batch(len(seeds))
        initial, steps = info["enabled"].copy(), []
        for _ in tqdm(range(env.scenario.episode_steps), desc="evaluate", disable=not progress, leave=False):
            obs, r, _, _, info = env.step(controller.act_batch(obs, info))
            steps.append((info, r))
    else:
        episodes, initial = [], []
        for seed in tqdm(seeds, desc="evaluate", disable=not progress, leave=False):
            env = sim.ChillerPlantEnv(plant, scenario, reward)
            obs, info = env.reset(seed=seed)
            controller.reset(seed)
            initial.append(info["enabled"].copy())
            episode, truncated = [], False
            while not truncated:
                obs, r, _, truncated, info = env.step(controller.act(obs, info))
                episode.append((info, r))
            episodes.append(episode)
        # the same layout as the vector env's: per step, every key with a leading axis of episodes
        steps = [({key: np.array([e[t][0][key] for e in episodes]) for key in TRACED}
                  | {"reward_terms": {k: np.array([e[t][0]["reward_terms"][k] for e in episodes]) for k in TERMS}},
                  np.array([e[t][1] for e in episodes])) for t in range(len(episodes[0]))]
    traces = {key: np.stack([info[key] for info, _ in steps], axis=1) for key in TRACED}
    traces.update({f"reward_{k}": np.stack([info["reward_terms"][k] for info, _ in steps], axis=1) for k in TERMS})
    traces["reward"] = np.stack([r for _, r in steps], axis=1)
    traces["initial_enabled"] = np.asarray(initial)
    traces["enabled"] = traces["enabled"].astype(bool)
    return traces


def _runs(flags: np.ndarray):
    """Maximal runs of a boolean sequence: list of (value, start, end) with end exclusive."""
    runs, start = [], 0
    for t in range(1, len(flags) + 1):
        if t == len(flags) or flags[t] != flags[start]:
            runs.append((bool(flags[start]), start, t))
            start = t
    return runs


def episode_metrics(traces: dict, plant: sim.PlantConfig | None = None,
                    reward: sim.RewardConfig | None = None) -> dict:
    """Per-episode metrics (arrays of length E) from the traces of :func:`run_episodes`.

    energy_kwh, mean_power_kw         sum and mean of the plant power (paper: "average power used
                                      every 5 minutes")
    violation_steps                   steps outside 50..60 °F (paper: "number of temperature violations")
    violation_degree_hours            °F h outside 50..60 °F (BOPTEST's discomfort form)
    chiller_starts                    off -> on switches (the starting state counts as the step before)
    handovers                         changes of which chiller runs alone, between one-chiller spells
    avg_chiller_off_time_h            mean length of a chiller's off periods (paper Fig. 9). A period
                                      still open at the episode end counts up to the end (a lower
                                      bound; a chiller never used is off for 12 h); a period open at
                                      the start counts from the start. NaN if no chiller was ever off.
    short_cycles                      on or off periods shorter than 1 hour that start and end within
                                      the episode (bounded by two switches)
    zero_chiller_steps                steps with no chiller on
    wrong_count_steps                 steps with n_e != n_d
    task_return, return_<term>        sum of R(t) and of each of its four terms
    """
    plant = plant or sim.PlantConfig()
    reward = reward or sim.RewardConfig()
    step_h = plant.step_s / 3600.0
    temperature, power, enabled = traces["temperature_f"], traces["power_kw"], traces["enabled"]
    E, T, n = enabled.shape
    excess = np.maximum(0.0, np.maximum(temperature - reward.constraint_high_f, reward.constraint_low_f - temperature))
    with_start = np.concatenate([traces["initial_enabled"][:, None, :], enabled], axis=1)    # (E, T+1, n)
    out = {
        "energy_kwh": power.sum(axis=1) * step_h,
        "mean_power_kw": power.mean(axis=1),
        "violation_steps": (excess > 0).sum(axis=1),
        "violation_degree_hours": excess.sum(axis=1) * step_h,
        "chiller_starts": (with_start[:, 1:] & ~with_start[:, :-1]).sum(axis=(1, 2)),
        "zero_chiller_steps": (enabled.sum(axis=2) == 0).sum(axis=1),
        "wrong_count_steps": (enabled.sum(axis=2) != reward.n_desired).sum(axis=1),
        "task_return": traces["reward"].sum(axis=1),
    }
    out.update({f"return_{k}": traces[f"reward_{k}"].sum(axis=1) for k in TERMS})
    off_time, short, handovers = np.full(E, np.nan), np.zeros(E, dtype=np.int64), np.zeros(E, dtype=np.int64)
    hour = int(round(3600.0 / plant.step_s))
    for e in range(E):
        off_lengths = []
        for i in range(n):
            runs = _runs(with_start[e, :, i])
            for value, start, end in runs:
                # index 0 is the starting state, so a run's steps within the episode are max(start, 1)..end
                steps = end - max(start, 1)
                if not value and steps > 0:
                    off_lengths.append(steps * step_h)
                if start > 0 and end <= T and steps < hour:   # opened and closed by switches
                    short[e] += 1
        if off_lengths:
            off_time[e] = float(np.mean(off_lengths))
        alone = [int(np.flatnonzero(row)[0]) for row in with_start[e] if row.sum() == 1]
        handovers[e] = sum(a != b for a, b in zip(alone, alone[1:]))
    out.update(avg_chiller_off_time_h=off_time, short_cycles=short, handovers=handovers)
    return out


def evaluate(controller, seeds, plant=None, scenario=None, reward=None, progress: bool = False) -> dict:
    """Run one greedy episode per seed; per-episode metrics, their means, and the per-step traces.

    Returns {"episodes": {metric: (E,) array}, "mean": {metric: float}, "traces": {...}, "seeds": [...]}.
    The metrics are those of :func:`episode_metrics`.
    """
    traces = run_episodes(controller, seeds, plant, scenario, reward, progress)
    episodes = episode_metrics(traces, plant, reward)
    means = {k: float(np.nanmean(v)) if np.isfinite(v).any() else float("nan") for k, v in episodes.items()}
    return {"episodes": episodes, "mean": means, "traces": traces, "seeds": [int(s) for s in seeds]}


# ---------------------------------------------------------------------------
# Command line
# ---------------------------------------------------------------------------
def main(argv=None):
    parser = argparse.ArgumentParser(
        description="Train one agent of Wong et al. (2022) on the chiller-plant simulator, save it and its "
                    "training log, and evaluate it greedily.")
    parser.add_argument("--agent", choices=AGENTS, required=True,
                        help="hrl: high/low-level agents with learned step goals (paper §4.3); marl: the same "
                             "two agents, chillers decided every hour (§5.1); dmpo, ddpg, d4pg: flat agents")
    parser.add_argument("--steps", type=int, default=200_000,
                        help="building-steps of training experience (5 minutes each; default 200,000 = "
                             "694 days), rounded up to whole rounds of --envs buildings x 144 steps")
    parser.add_argument("--seed", type=int, default=0, help="seeds the learners and the scenarios (default 0)")
    parser.add_argument("--envs", type=int, default=AgentConfig.num_envs,
                        help=f"buildings simulated side by side while training (default {AgentConfig.num_envs})")
    parser.add_argument("--out", default="runs", help="folder for <agent>_seed<S>.npz (the controller) and "
                                                      "<agent>_seed<S>_log.json (default runs/)")
    parser.add_argument("--eval-seeds", type=int, default=20,
                        help="evaluation episodes after training, seeds 10,000.. (default 20; 0 skips)")
    args = parser.parse_args(argv)
    if args.steps < 1 or args.envs < 1 or args.eval_seeds < 0:
        parser.error("--steps and --envs must be >= 1, --eval-seeds >= 0")
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    agents.use_fast_allocator()
    config = default_config(args.agent, num_envs=args.envs)
    controller, log = train(args.agent, args.steps, args.seed, config)
    os.makedirs(args.out, exist_ok=True)
    stem = os.path.join(args.out, f"{args.agent}_seed{args.seed}")
    save_controller(controller, stem + ".npz")
    with open(stem + "_log.json.tmp", "w") as f:
        json.dump(log, f)
    os.replace(stem + "_log.json.tmp", stem + "_log.json")
    print(f"trained {args.agent} on {log['total_env_steps']:,} env steps in {log['wall_time_s']:.0f} s; "
          f"last episode return {log['episode_return'][-1]:.0f}; saved {stem}.npz")
    if args.eval_seeds:
        result = evaluate(controller, range(10_000, 10_000 + args.eval_seeds))
        for key, value in result["mean"].items():
            print(f"  {key:<26} {value:10.2f}")


if __name__ == "__main__":
    main()
