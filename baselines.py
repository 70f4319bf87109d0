"""Controllers that do not learn, the physical limit in energy, and the evaluation every controller gets.

Read in this order:

1. The controller protocol (:class:`Controller`, :class:`BatchController`): what every controller
   here and every trained agent in ``hvac_hrl.py`` provides.
2. :class:`HeuristicPolicy`: the paper's heuristic building-operator policy (HBP, §5.1).
3. :class:`FeedbackPolicy`: a velocity-form PI setpoint controller on a fixed chiller rotation,
   single-env and batched.
4. :func:`rotation_schedule`: which chillers run when, with equal run time (McNaughton's rule).
5. The physical limit in energy: :class:`EnergyOptimalController` and :func:`energy_lower_bound_kwh`
   (with :func:`loop_temperature_caps`, how warm the constraint lets the loop get).
6. Evaluation, the one definition every controller (these and the trained agents of ``hvac_hrl.py``)
   is measured by: :func:`run_episodes` (per-step traces), :func:`episode_metrics` (what a start, a
   hand-over, a short cycle and off time are), :func:`evaluate` (both, and the means).
7. The reference in return from fixed schedules: :func:`scripted_swap_study` and
   :func:`best_scripted_return` (the best periodic swap), :class:`ScheduledFeedback` and
   :func:`handover_schedules` (any schedule as a controller); the start-up sensitivity study
   :func:`startup_sensitivity` (docs/DEVIATIONS.md, deviation 4). The best schedule and setpoints found and
   an upper bound on the return of any controller, the reference "return / best found" divides by, are in
   ``optimum.py``.
8. :class:`LookaheadReference`: a 15-minute look-ahead controller (not optimal; kept to show why).

Actions follow the env (see ``sim.encode_action``): ``a[:n] > 0`` enables chiller i and
``a[n:]`` maps [-1, 1] to the setpoint range (38..46 °F by default).
"""
from __future__ import annotations

import copy
import dataclasses
import math
import sys
import time
from typing import Protocol, runtime_checkable

import numpy as np
from tqdm import tqdm

import checks
import sim


# ---------------------------------------------------------------------------
# 1. The controller protocol
# ---------------------------------------------------------------------------
@runtime_checkable
class Controller(Protocol):
    """One episode at a time, in a :class:`sim.ChillerPlantEnv`.

        controller.reset(seed=None)            # at the start of an episode (the env's seed)
        action = controller.act(obs, info)     # env action, shape (2n,), in [-1, 1]

    ``obs`` and ``info`` are what the env returned last (from ``reset`` or ``step``).
    Controllers with perfect knowledge (:class:`EnergyOptimalController`) need the env's
    seed in ``reset``; the others ignore it.
    """

    def reset(self, seed: int | None = None) -> None: ...

    def act(self, obs: np.ndarray, info: dict) -> np.ndarray: ...


@runtime_checkable
class BatchController(Protocol):
    """B episodes at once, in a :class:`sim.VecChillerPlantEnv` (the batched pair).

        controller.reset_batch(num_envs)         # B buildings start an episode
        actions = controller.act_batch(obs, info)  # (B, 2n); obs (B, obs_dim), info of (B, ...) arrays

    Building b's actions equal those of ``act`` on a single env with building b's seed.
    """

    def reset_batch(self, num_envs: int) -> None: ...

    def act_batch(self, obs: np.ndarray, info: dict) -> np.ndarray: ...


def make_action(enabled, setpoints_f, plant: sim.PlantConfig) -> np.ndarray:
    """Env action from enable flags (..., n) and setpoints (..., n) or a scalar in °F
    (= ``sim.encode_action``)."""
    return sim.encode_action(enabled, setpoints_f, plant)


def _from_info(info, key: str, who: str, shape: tuple = (), default: str | None = None) -> np.ndarray:
    """``info[key]`` (else ``info[default]``) as a float array of ``shape``: a ValueError naming ``who`` and
    the key unless ``info`` is a dict like the one the env returns (its ``reset`` and ``step``), with that
    entry finite numbers of that shape."""
    name = key if not isinstance(info, dict) or key in info or default is None else default
    try:
        value = np.asarray(info[name], dtype=float)
        if value.shape == shape and np.isfinite(value).all():
            return value
    except (TypeError, ValueError, KeyError, IndexError):
        pass
    # what is wrong, said only when something is (the message prints arrays, too slow for every step)
    what = f"{who} needs an info dict as sim.ChillerPlantEnv's reset and step return it, with info[{key!r}]"
    checks.check(isinstance(info, dict), f"{what}; got {type(info).__name__}")
    checks.check(name in info, f"{what}; it has {sorted(map(str, info))[:8]}")
    raise ValueError(f"{what} {f'of shape {shape}' if shape else 'a number'}, finite, got {info[name]!r}")


def _commanded(info, who: str, n: int) -> np.ndarray:
    """What the controller asked for in the last step: ``info["requested"]`` (a start held by a
    lockout stays requested), or ``info["enabled"]`` on a plant that does not report it."""
    return _from_info(info, "requested", who, (n,), default="enabled").astype(bool)


# ---------------------------------------------------------------------------
# 2. The heuristic building-operator policy (paper §5.1)
# ---------------------------------------------------------------------------
class HeuristicPolicy:
    """The heuristic building-operator policy (HBP) of paper §5.1.

    * Every running chiller holds a fixed setpoint of 41 °F (paper §5.2).
    * If the constrained temperature has been above the upper constraint (60 °F)
      for 10 minutes (2 consecutive steps), one more chiller is turned on: the
      one with the least on-time this episode (ties: the lowest index).
    * If it has been below the lower constraint (50 °F) for 15 minutes
      (3 consecutive steps), one chiller is turned off: the running one with the
      most on-time (ties: the lowest index). The last chiller can be turned off,
      as the paper's Figs. 5-7 show.
    * After acting, the timer restarts, so a second change needs another full
      10 or 15 minutes of violation.

    Anti-recycle lockouts (the "realistic" plant, ``sim.plant_preset``): HBP's
    10/15-minute timers are shorter than a chiller's start-to-start lockout
    (Trane: 20 min), so HBP can ask to restart a chiller it stopped a few minutes
    ago. The plant then holds the start: the chiller stays off and
    ``info["requested"]`` keeps it requested. HBP builds its next command from
    what it requested (``info["requested"]``), not from what runs, so a held start
    stays requested, as a start button pressed on a chiller panel stays queued,
    and the chiller starts by itself when its lockout ends. Meanwhile the
    temperature keeps rising; HBP's timer, restarted when it pressed start,
    counts again, and after another 10 minutes above 60 °F it starts one more
    chiller (the next with least on-time) if one is left. On a plant without
    lockouts ``requested`` equals ``enabled`` and nothing changes.

    Args:
        plant, reward: the env's configs (the constraint 50..60 °F comes from ``reward``).
        setpoint_f: °F, within the plant's setpoint range.
        on_after_min, off_after_min: minutes of violation before a chiller goes on / off.
    """

    def __init__(self, plant: sim.PlantConfig | None = None, reward: sim.RewardConfig | None = None,
                 setpoint_f: float = 41.0, on_after_min: float = 10.0, off_after_min: float = 15.0):
        self.plant = plant or sim.PlantConfig()
        self.reward = reward or sim.RewardConfig()
        self.setpoint_f = setpoint_f          # paper §5.2: "fixed temperature setpoint of 41 degrees"
        step_min = self.plant.step_s / 60.0
        self.on_after_steps = int(round(on_after_min / step_min))    # paper §5.1: 10 minutes
        self.off_after_steps = int(round(off_after_min / step_min))  # paper §5.1: 15 minutes
        self.reset()

    def reset(self, seed=None):
        self.steps_above = 0
        self.steps_below = 0

    def act(self, obs, info) -> np.ndarray:
        n = self.plant.n_chillers
        temperature = float(_from_info(info, "temperature_f", "HeuristicPolicy.act"))
        enabled = _commanded(info, "HeuristicPolicy.act", n)
        on_time = _from_info(info, "on_time_steps", "HeuristicPolicy.act", (n,))
        self.steps_above = self.steps_above + 1 if temperature > self.reward.constraint_high_f else 0
        self.steps_below = self.steps_below + 1 if temperature < self.reward.constraint_low_f else 0
        if self.steps_above >= self.on_after_steps and not enabled.all():
            off = np.flatnonzero(~enabled)
            enabled[off[np.argmin(on_time[off])]] = True
            self.steps_above = 0
        elif self.steps_below >= self.off_after_steps and enabled.any():
            on = np.flatnonzero(enabled)
            enabled[on[np.argmax(on_time[on])]] = False
            self.steps_below = 0
        return make_action(enabled, self.setpoint_f, self.plant)


# ---------------------------------------------------------------------------
# 3. A velocity-form PI setpoint controller on a fixed rotation
# ---------------------------------------------------------------------------
class FeedbackPolicy:
    """A velocity-form PI controller of the setpoint, on a fixed chiller rotation.

    Every step, with the error e_t = T_t - target of the constrained temperature,
    the setpoint moves by the velocity form of a PI law (the change of the output,
    not the output, is computed, so clipping at 38/46 °F needs no anti-windup):

        sp_t = clip(sp_{t-1} - gain * e_t - proportional * (e_t - e_{t-1}), 38, 46)

    ``gain`` is the integral action (°F of setpoint per °F of error per step) and
    ``proportional`` the proportional one. The first step starts bumplessly from the
    plant's setpoint with e_{-1} = 0.

    Chillers follow a fixed rotation: ``n_on`` of them run, and every ``swap_every``
    steps the group moves on by ``n_on`` (``None``: never). With ``overlap_steps`` = k
    the next group is switched on k steps before the rotation, so the two groups run
    together for k steps (the pre-start and soft-load of a real chiller, see
    :func:`handover_overlap_steps`). It shows that one chiller holds the building
    (invariant I2) and prices swaps (I4).

    Args:
        plant: the env's PlantConfig.
        n_on: chillers running at once, 0..n.
        swap_every: steps between rotations (>= 1), or None.
        target_f: the temperature it regulates to, °F (default: middle of the reward band).
        gain: integral gain, °F of setpoint per °F of error per step (>= 0).
        proportional: proportional gain, °F of setpoint per °F of error change (>= 0).
        overlap_steps: steps the next group runs before the old one stops, 0 <= k < swap_every.
        episode_steps: the episode length (None: ScenarioConfig's), so that no overlap starts
            for a rotation the episode does not reach.
    """

    def __init__(self, plant: sim.PlantConfig | None = None, n_on: int = 1, swap_every: int | None = None,
                 target_f: float = 55.0, gain: float = 1.0, proportional: float = 1.0, overlap_steps: int = 0,
                 episode_steps: int | None = None):
        self.plant = plant or sim.PlantConfig()
        self.episode_steps = (sim.ScenarioConfig().episode_steps if episode_steps is None
                              else int(episode_steps))
        if not (isinstance(n_on, (int, np.integer)) and 0 <= n_on <= self.plant.n_chillers):
            raise ValueError(f"n_on must be in 0..{self.plant.n_chillers}, got {n_on}")
        if swap_every is not None and not (isinstance(swap_every, (int, np.integer)) and swap_every >= 1):
            raise ValueError(f"swap_every must be None or an integer >= 1 step, got {swap_every}")
        if not (isinstance(overlap_steps, (int, np.integer)) and overlap_steps >= 0):
            raise ValueError(f"overlap_steps must be an integer >= 0, got {overlap_steps}")
        if overlap_steps and (swap_every is None or overlap_steps >= swap_every):
            raise ValueError(f"overlap_steps must be < swap_every ({swap_every}), got {overlap_steps}")
        for name, value in (("target_f", target_f), ("gain", gain), ("proportional", proportional)):
            if not (math.isfinite(value) and (name == "target_f" or value >= 0)):
                raise ValueError(f"{name} must be finite{'' if name == 'target_f' else ' and >= 0'}, "
                                 f"got {value}")
        self.n_on, self.swap_every, self.target_f = n_on, swap_every, target_f
        self.gain, self.proportional, self.overlap_steps = gain, proportional, int(overlap_steps)
        self.reset()

    def reset(self, seed=None):
        self.setpoint_f = 0.5 * (self.plant.setpoint_min_f + self.plant.setpoint_max_f)
        self.t = 0

    def _group(self, t: int) -> np.ndarray:
        n = self.plant.n_chillers
        shift = 0 if self.swap_every is None else (t // self.swap_every) * self.n_on
        enabled = np.zeros(n, dtype=bool)
        enabled[(np.arange(self.n_on) + shift) % n] = True
        return enabled

    def enabled_at(self, t: int) -> np.ndarray:
        """The chillers asked to run in step t, (n,) bool."""
        ahead = t + self.overlap_steps
        if self.overlap_steps and (ahead // self.swap_every) * self.swap_every < self.episode_steps:
            return self._group(t) | self._group(ahead)
        return self._group(t)

    def _pi_step(self, temperature):
        error = temperature - self.target_f
        step = self.gain * error + self.proportional * (error - self.last_error)
        self.last_error = error
        return error, step

    def act(self, obs, info) -> np.ndarray:
        n = self.plant.n_chillers
        temperature = float(_from_info(info, "temperature_f", "FeedbackPolicy.act"))
        if self.t == 0:   # bumpless start from the plant's setpoint
            self.setpoint_f = float(np.max(_from_info(info, "setpoints_f", "FeedbackPolicy.act", (n,))))
            self.last_error = 0.0
        _, step = self._pi_step(temperature)
        self.setpoint_f = float(np.clip(self.setpoint_f - step, self.plant.setpoint_min_f,
                                        self.plant.setpoint_max_f))
        enabled = self.enabled_at(self.t)
        self.t += 1
        return make_action(enabled, self.setpoint_f, self.plant)

    def reset_batch(self, num_envs: int):
        self.reset()
        self.num_envs = int(num_envs)

    def act_batch(self, obs, info) -> np.ndarray:
        """(B, 2n) actions; building b's equal :meth:`act`'s on a single env (same IEEE operations)."""
        B, n = len(obs), self.plant.n_chillers
        temperature = _from_info(info, "temperature_f", "FeedbackPolicy.act_batch", (B,))
        if self.t == 0:
            self.setpoint_f = np.max(_from_info(info, "setpoints_f", "FeedbackPolicy.act_batch", (B, n)),
                                     axis=1)
            self.last_error = np.zeros(len(self.setpoint_f))
        _, step = self._pi_step(temperature)
        self.setpoint_f = np.clip(self.setpoint_f - step, self.plant.setpoint_min_f,
                                  self.plant.setpoint_max_f)
        enabled = np.broadcast_to(self.enabled_at(self.t), (len(self.setpoint_f), self.plant.n_chillers))
        self.t += 1
        return make_action(enabled, np.repeat(self.setpoint_f[:, None], self.plant.n_chillers, axis=1),
                           self.plant)


def handover_overlap_steps(plant: sim.PlantConfig) -> int:
    """Whole steps a starting chiller needs before it carries its share alone, 0 on the paper plant.

    The new chiller runs alongside the old one for floor((prestart_s + soft_load_s) / step_s) steps:
    its pre-start (no cooling) and soft-load (capacity rising to full) fill those steps, and what
    is left of the soft-load (under one step) falls in its first step alone, as the paper plant's
    1-minute ramp does. Our choice for scripted swaps on soft-loading plants (docs/DEVIATIONS.md,
    deviation 4).
    """
    prestart = getattr(plant, "prestart_s", 0.0)
    soft_load = getattr(plant, "soft_load_s", getattr(plant, "ramp_s", 0.0))
    return int(math.floor((prestart + soft_load) / plant.step_s + 1e-9))


# ---------------------------------------------------------------------------
# 4. Which chillers run when: equal run time with the fewest starts
# ---------------------------------------------------------------------------
def rotation_schedule(n_chillers: int, n_desired: int, steps: int, handover: bool = True,
                      overlap_steps: int = 0) -> np.ndarray:
    """(steps, n) bool: n_d chillers at every step, each chiller's run time equal where possible.

    McNaughton's wrap-around rule (1959): lay the chillers' run times (n_d * steps / n
    each, the remainder spread one step each over the first chillers) end to end and
    cut the line into n_d rows of ``steps``; row j runs in slot j. A chiller is cut at
    most once, and its two pieces never overlap in time, so at every step exactly n_d
    distinct chillers run. The order on the line puts the chillers that run at the
    start (0..n_d-1, the env's starting state) at the heads of the rows.
    Examples: n = 2, n_d = 1: chiller 0 for steps 0..71, chiller 1 for 72..143 (one
    hand-over at mid-episode); n = 3, n_d = 2: on-time 96 each.

    ``overlap_steps`` = k switches every incoming chiller on k steps early (its
    pre-start and soft-load), so n_e = n_d + 1 for k steps at each hand-over.
    ``handover=False``: chillers 0..n_d-1 run throughout.
    """
    enabled = np.zeros((steps, n_chillers), dtype=bool)
    if not handover or n_desired in (0, n_chillers):
        enabled[:, :n_desired] = True
        return enabled
    total = n_desired * steps
    lengths = np.full(n_chillers, total // n_chillers)             # run time of the k-th chiller on the line
    lengths[: total % n_chillers] += 1
    ends = np.cumsum(lengths)
    heads = [int(np.searchsorted(ends, j * steps, side="right")) for j in range(n_desired)]  # at row starts
    others = iter(range(n_desired, n_chillers))
    # line position -> chiller
    order = [heads.index(k) if k in heads else next(others) for k in range(n_chillers)]
    line = np.concatenate([np.full(lengths[k], order[k]) for k in range(n_chillers)])
    rows = line.reshape(n_desired, steps)
    for j in range(n_desired):
        enabled[np.arange(steps), rows[j]] = True
    if overlap_steps:
        early = enabled.copy()
        for k in range(1, overlap_steps + 1):
            early[:-k] |= enabled[k:] & ~enabled[:-k]   # switch the incoming chiller on k steps early
        enabled = early
    return enabled


def _group_handover(n_chillers: int, n_desired: int, steps: int, at: int,
                    overlap_steps: int = 0) -> np.ndarray:
    """(steps, n) bool: chillers 0..n_d-1 until step ``at``, then the next n_d (mod n); overlap as in
    rotation_schedule."""
    enabled = np.zeros((steps, n_chillers), dtype=bool)
    enabled[:at, :n_desired] = True
    enabled[at:, (np.arange(n_desired) + n_desired) % n_chillers] = True
    for k in range(1, overlap_steps + 1):
        enabled[max(at - k, 0):at] |= enabled[at]
    return enabled


# ---------------------------------------------------------------------------
# 5. The physical limit in energy
# ---------------------------------------------------------------------------
SETPOINT_REPAIR_F = 0.01    # °F: the margin the constraint repair adds to each correction (see _repair)
REPAIR_WINDOW_STEPS = 3     # steps before a violation whose setpoint cap is lowered:
                            # 15 min, 1.5 supply-lag constants
HANDOVER_REFINE = 3         # hand-over times refined by the DP after screening (handover_search)
ENERGY_TIE_KWH = 0.02       # plans this close in energy are equal: the DP's resolution (halving its 0.05 °F
                            # grid moves the planned energy by at most this much; EnergyOptimalController)
REPAIR_STEP = 0.5           # share of the estimated correction applied per pass (under-correct, then iterate)
MAX_REPAIRS = 40            # repair passes before a candidate schedule is given up as infeasible


def _configs(plant, scenario, reward) -> tuple:
    """The validated (plant, scenario, reward) of an env built from them (None: the defaults)."""
    env = sim.ChillerPlantEnv(plant, scenario, reward)
    return env.plant, env.scenario, env.reward_config


def scenario_steps(seed, scenario: sim.ScenarioConfig, plant: sim.PlantConfig, options=None):
    """The episode's demand (kW) and condenser temperature (°F) of every step, (T,) each, as the env draws
    them."""
    params = sim.draw_scenario(np.random.default_rng(seed), scenario)
    for column, key in enumerate(sim.RESET_OPTIONS):      # the draws ``options`` fixes (checked by env.reset)
        if key in (options or {}):
            params[:, column] = float(options[key])
    minutes = (np.arange(scenario.episode_steps) * (plant.step_s / 60.0))[:, None]
    _, dry_bulb, demand = sim.scenario_at(params, minutes, scenario)
    return demand[:, 0], dry_bulb[:, 0] + plant.condenser_offset_f


def _least_power_kw(cooling_kw, capacity_kw, full_load_kw, n_run: int, plant: sim.PlantConfig):
    """Power of n_run chillers sharing ``cooling_kw`` equally at a setpoint (capacity limit relaxed), kW."""
    return n_run * sim.part_load_power_kw(cooling_kw / n_run, capacity_kw, full_load_kw, plant)


LOOP_CAP_GRID_F = 0.01     # °F: the grid on which loop_temperature_caps solves its supply inequalities
LOOP_CAP_WINDOW_STEPS = 24  # steps of supply-lag history it uses (the lag's weight a^24 < 1e-5)


def loop_temperature_caps(seed, plant=None, scenario=None, reward=None, options=None) -> np.ndarray:
    """(T+1,) °F: an upper bound on the loop temperature after t steps, t = 0..T, valid for every
    controller whose supply temperature stays within reward's constraint (50..60 °F) at every step.

    Only the constraint, the coil and the loop's heat balance are used (the sim's equations, any
    chillers, setpoints, capacities or start-ups):

    * W_0 is the env's starting loop temperature (exact).
    * Rise: W_{t+1} = W_t + (load_t - removed_t) dt / C with 0 <= load_t <= demand_t and
      removed_t >= 0, so W_{t+1} <= W_t + demand_t dt / C; and W_t >= W_min = min(W_0, setpoint_min_f)
      (the chillers never cool the loop below their mean setpoint).
    * Supply: S_t = a S_{t-1} + (1 - a) g_t(W_t), a = exp(-dt / supply_lag_s), g_t = the coil's
      ``coil_supply_f`` at the demand of step t-1. Unrolled over k steps,
      S_t = a^k S_{t-k} + (1 - a) sum_{j<k} a^j g_{t-j}(W_{t-j}) <= constraint_high_f, with
      S_{t-k} >= constraint_low_f (or the exact S_0 when t = k) and, by the rise bound,
      W_{t-j} >= max(W_t - sum of the rises of steps t-j..t-1, W_min). g is increasing in W
      (the coil's approach grows by less than 1 °F per °F of water while demand is below
      (return_air - coil_full_duty_water - coil_approach) / coil_approach_per_kw, 2,275 kW here;
      where it is not, the grid search below still finds the largest W that passes).
      Each k = 1..LOOP_CAP_WINDOW_STEPS gives a necessary condition on W_t; the cap is the largest
      W on a 0.01 °F grid that meets all of them, plus one grid step, and never more than the
      previous cap plus the rise bound.
    """
    plant, scenario, reward = _configs(plant, scenario, reward)
    demand, _ = scenario_steps(seed, scenario, plant, options)
    env = sim.ChillerPlantEnv(plant, scenario, reward)
    info = env.reset(seed=seed, options=options)[1]
    w0, s0 = float(info["chilled_water_f"]), float(info["temperature_f"])
    T, a = len(demand), math.exp(-plant.step_s / plant.supply_lag_s)
    rise = demand * plant.step_s / plant.loop_heat_capacity_kj_per_f          # °F per step, at most
    w_min = min(w0, plant.setpoint_min_f)
    grid = np.arange(w_min, plant.return_air_f + LOOP_CAP_GRID_F, LOOP_CAP_GRID_F)
    duty_per_f = 1.0 / (plant.return_air_f - plant.coil_full_duty_water_f)

    def supply(w, d):   # sim.Plant.coil_supply_f
        return w + (np.clip((plant.return_air_f - w) * duty_per_f, 0.0, 1.0)
                    * (plant.coil_approach_f + plant.coil_approach_f_per_kw * d))

    caps = np.empty(T + 1)
    caps[0] = w0
    for t in range(1, T + 1):
        ok = np.ones(len(grid), dtype=bool)
        lhs, drop = np.zeros(len(grid)), 0.0
        for k in range(1, min(t, LOOP_CAP_WINDOW_STEPS) + 1):
            # W_{t-j}: the water after step t-j-1, demand of that step
            j = k - 1
            lhs += (1.0 - a) * a ** j * supply(np.maximum(grid - drop, w_min), demand[t - j - 1])
            before = s0 if k == t else reward.constraint_low_f
            ok &= lhs + a ** k * before <= reward.constraint_high_f
            drop += rise[t - j - 1]
        top = grid[ok].max() + LOOP_CAP_GRID_F if ok.any() else w_min
        caps[t] = min(top, caps[t - 1] + rise[t - 1])
    return caps


def _water_filling(heat: float, capacity, full_load, n_d: int, plant: sim.PlantConfig) -> np.ndarray:
    """The cooling duties (T,) that remove ``heat`` over the steps at the least total power.

    min sum_t f_t(Q_t) s.t. sum_t Q_t >= heat, with f_t convex and nondecreasing (n_d chillers
    sharing Q_t on the EIRFPLR quadratic, flat below the minimum unloading duty): the optimum
    equalises the marginal power f_t'(Q_t) = lambda, found by bisection to 1e-12 relative.
    """
    floor = n_d * plant.min_unloading_kw
    c0, c1, c2 = plant.eirfplr

    def duty(lam):   # argmax_Q lambda Q - f_t(Q) (the largest one), (T,)
        # f_t'(Q) = full_load (c1 + 2 c2 Q / (n_d cap)) / cap above the floor, 0 below it
        q = (lam * capacity / full_load - c1) * (n_d * capacity) / (2.0 * c2)
        return np.maximum(q, floor)

    if np.sum(duty(0.0)) >= heat:
        return duty(0.0)
    low, high = 0.0, 1.0
    while np.sum(duty(high)) < heat:
        high *= 2.0
    while high - low > 1e-12 * high:
        mid = 0.5 * (low + high)
        low, high = (mid, high) if np.sum(duty(mid)) < heat else (low, mid)
    return duty(high)


def energy_lower_bound_kwh(seed, plant=None, scenario=None, reward=None, handover: bool = True,
                           options=None) -> float:
    """A lower bound on the episode energy (kWh) of any controller with zero violations of the
    supply constraint (reward's 50..60 °F) and n_e = n_d at every step.

    Assumptions (nothing else about the controller): at every step exactly n_d chillers run,
    every setpoint is within setpoint_min_f..setpoint_max_f (the env clips them there), and the
    supply temperature after every step is within the constraint. The relaxation (each step
    below gives up a constraint of the real problem, so its optimum is at most the real one):

    1. Setpoints: every running chiller sits at the highest setpoint (46 °F) at every step;
       at a fixed cooling duty power only falls as the setpoint rises (invariant I5), and
       the setpoint dynamics are dropped.
    2. Heat: the loop's heat balance (invariant I6) over the episode is exact:
       sum_t Q_t = sum_t load_t + C / dt (W_0 - W_T), load_t = demand_t duty(W_t). The loop
       temperatures are unknown, but :func:`loop_temperature_caps` bounds every W_t from above
       by W_t^max using only the supply constraint, the coil model (``coil_supply_f``, its duty
       and the supply lag) and the loop's largest rise per step; duty falls as W rises, so
       sum_t Q_t >= H = sum_t demand_t duty(W_t^max) + C / dt (W_0 - W_T^max).
       No assumption that the loop ends at or below 46 °F or stays at or below
       ``coil_full_duty_water_f`` (52 °F): a capacity-bound soft-load, or a hand-over in the
       last steps, may warm the loop past 46 °F, and the caps allow for it. Cooling may move
       freely between steps (dynamics relaxed) and capacity limits, soft-loading and
       pre-start are dropped.
    3. Chillers: n_d of them run at every step, sharing the duty equally (power is convex in
       the duty, so equal shares are cheapest); each adds its auxiliaries.
    4. Starts: with ``handover`` every chiller that is off at the start must start once:
       (n - n_d) starts of ``startup_energy_kwh``. Overlap during a hand-over is dropped.
       In the steps after a start the compressor runs only a share r_k of the step
       (``sim.start_up_profile``, the pre-start): each start may save at most
       sum_k (1 - r_k) P_full(46 °F) dt against step 3's power, and that is subtracted
       (0 on the paper plant, ~3.5 kWh a start on the realistic one).

    What is left is a convex resource allocation, min sum_t f_t(Q_t) s.t. sum_t Q_t >= H,
    Q_t >= 0, with f_t convex and nondecreasing (the EIRFPLR quadratic, flat below the
    minimum unloading duty). Its optimum equalises the marginal power f_t'(Q_t) = lambda
    over the steps ("water filling"); lambda is found by bisection to 1e-12 relative.
    Every controller meeting the assumptions gives a feasible point of this relaxation
    (its Q_t sum to at least H, and its power at each step is at least f_t(Q_t)), so its
    energy is at least the bound.

    Args:
        seed, options: the scenario, as for ``env.reset``.
        plant, scenario, reward: configs (None: defaults); ``reward.n_desired`` is n_d.
        handover: whether every chiller must run (True) or none needs to start (False).
    """
    plant, scenario, reward = _configs(plant, scenario, reward)
    n_d, step_h = reward.n_desired, plant.step_s / 3600.0
    starts = (plant.n_chillers - n_d) if (handover and 0 < n_d < plant.n_chillers) else 0
    start_kwh = starts * plant.startup_energy_kwh
    if n_d == 0:
        return float(start_kwh)
    demand, condenser = scenario_steps(seed, scenario, plant, options)
    caps = loop_temperature_caps(seed, plant, scenario, reward, options)
    loop_kw_per_f = plant.loop_heat_capacity_kj_per_f / plant.step_s
    duty_at_cap = np.clip((plant.return_air_f - caps[:-1])
                          / (plant.return_air_f - plant.coil_full_duty_water_f), 0.0, 1.0)
    heat = float(np.sum(demand * duty_at_cap)) + loop_kw_per_f * (caps[0] - caps[-1])
    capacity, full_load = sim.chiller_curves(plant.setpoint_max_f, condenser, plant)   # (T,) each
    cooling = _water_filling(heat, capacity, full_load, n_d, plant)
    power = _least_power_kw(cooling, capacity, full_load, n_d, plant)
    # A chiller in the k-th step after its start runs its compressor for a share r_k of the step
    # (pre-start): r_k P(Q / r_k) >= r_k P(Q), so it can save at most (1 - r_k) P(Q) <= (1 - r_k)
    # P_full(46 °F) against f_t (Q is at most its capacity, and capacity and power rise with the setpoint).
    compressor_profile = np.asarray(sim.start_up_profile(plant)[1], dtype=float)
    start_up_saving = starts * float(np.sum(1.0 - compressor_profile)) * float(np.max(full_load)) * step_h
    return float(np.sum(power) * step_h + start_kwh - start_up_saving)


DP_GRID_F = 0.05   # °F: the loop-temperature and setpoint grid of the dynamic programme


def _start_up_fractions(schedule: np.ndarray, plant: sim.PlantConfig):
    """Per step and chiller, (capacity fraction, compressor fraction) of the sim's start-up profile, (T, n)
    each."""
    capacity_profile, compressor_profile = (np.asarray(x, dtype=float) for x in sim.start_up_profile(plant))
    T, n = schedule.shape
    last = len(capacity_profile) - 1
    since = np.zeros((T, n), dtype=int)                  # whole steps since each chiller's start
    run = np.full(n, last)                               # the starting chillers are long past their start
    previous = schedule[0]                               # the env starts with chillers 0..n_d-1 on
    for t in range(T):
        started = schedule[t] & ~previous
        run = np.where(started, 0, np.minimum(run + 1, last))
        since[t], previous = run, schedule[t]
    return capacity_profile[since] * schedule, compressor_profile[since]


def _dp_values(seed, options, schedule, floors, caps, plant, scenario):
    """Backward dynamic programme over the loop temperature: V (T+1, G) kWh-to-go on ``states`` (G,),
    setpoints on ``setpoints`` (S,) (see :func:`_dp_grids`).

    Step model (the kernel's equations, sim.Plant.step): load = demand * duty(T_w); every running
    chiller at setpoint sp takes an equal share of the wanted cooling load + C/dt (T_w - sp) within
    its available capacity; T_w' = T_w + (load - removed) dt / C; power = sum_i r_i P_comp(Q_i / r_i)
    + P_aux. Actions: setpoints on the grid up to the step's cap. V_{t+1} is interpolated linearly.
    """
    demand, condenser = scenario_steps(seed, scenario, plant, options)
    capacity_fraction, compressor_fraction = _start_up_fractions(schedule, plant)
    water0 = float(
        sim.ChillerPlantEnv(plant, scenario).reset(seed=seed, options=options)[1]["chilled_water_f"])
    setpoints, states = _dp_grids(demand, condenser, schedule, capacity_fraction, compressor_fraction, plant,
                                  water0)
    T = len(demand)
    V = np.zeros((T + 1, len(states)))
    for t in range(T - 1, -1, -1):
        cost = _step_cost(states[:, None], setpoints[None, :], t, demand, condenser, schedule,
                          capacity_fraction, compressor_fraction, plant)
        cost = cost[0] + np.interp(cost[1], states, V[t + 1], right=np.inf)
        cost[:, (setpoints > caps[t] + 1e-9) | (setpoints < floors[t] - 1e-9)] = np.inf
        V[t] = cost.min(axis=1)
    return states, setpoints, V, (demand, condenser, capacity_fraction, compressor_fraction)


def _dp_grids(demand, condenser, schedule, capacity_fraction, compressor_fraction, plant, water0):
    """The DP's setpoint grid (38..46 °F) and loop-temperature grid, DP_GRID_F apart, (S,) and (G,).

    The loop-temperature grid runs from setpoint_min_f (or the starting loop temperature, if
    lower) up to the highest loop temperature the schedule can reach under the step model: a
    forward pass W_hi,t+1 = max over the setpoints of the next loop temperature from W_hi,t
    (the next temperature is nondecreasing in the current one: the chillers bring the loop to
    the setpoint, or, at full capacity, remove a fixed amount). Every trajectory stays on the
    grid, so treating what leaves it as infeasible (``right=np.inf``) loses nothing. A
    capacity-bound soft-load warms the loop past setpoint_max_f (47.5 °F on seed 10000 of the
    realistic plant); a grid cut at 46 °F forbade it (0.5 kWh more there).
    """
    setpoints = np.arange(plant.setpoint_min_f, plant.setpoint_max_f + 0.5 * DP_GRID_F, DP_GRID_F)
    high = top = float(water0)
    for t in range(len(demand)):
        top = float(np.max(_step_cost(top, setpoints, t, demand, condenser, schedule, capacity_fraction,
                                      compressor_fraction, plant)[1]))
        high = max(high, top)
    high = max(plant.setpoint_max_f, high)
    low = plant.setpoint_min_f - DP_GRID_F * math.ceil(max(0.0, plant.setpoint_min_f - water0) / DP_GRID_F)
    states = low + DP_GRID_F * np.arange(int(math.ceil((high - low) / DP_GRID_F - 1e-9)) + 1)
    return setpoints, states


def _step_cost(water, setpoint, t, demand, condenser, schedule, capacity_fraction, compressor_fraction,
               plant):
    """(power kWh of the step, next loop temperature °F) for loop ``water`` and ``setpoint`` (broadcast)."""
    loop_kw_per_f = plant.loop_heat_capacity_kj_per_f / plant.step_s
    duty = np.clip((plant.return_air_f - water) / (plant.return_air_f - plant.coil_full_duty_water_f),
                   0.0, 1.0)
    load = demand[t] * duty
    terms = sim.condenser_terms(condenser[t], plant)
    capacity, full_load = sim.curves_at(setpoint, terms, plant)
    on = np.flatnonzero(schedule[t])
    wanted = (load + loop_kw_per_f * (water - setpoint)) / max(len(on), 1)
    removed, power = 0.0 * wanted, 0.0 * wanted
    for i in on:
        cooling = np.minimum(np.maximum(wanted, 0.0), capacity * capacity_fraction[t, i])
        r = compressor_fraction[t, i]
        compressor = (sim.part_load_power_kw(cooling / r, capacity, full_load, plant)
                      - plant.aux_kw_per_chiller) if r > 0 else 0.0 * cooling
        power = power + r * compressor + plant.aux_kw_per_chiller
        removed = removed + cooling
    # the chillers would heat the loop: clipped in the sim, off the grid here
    infeasible = wanted < 0.0
    power = np.where(infeasible, np.inf, power)
    return power * (plant.step_s / 3600.0), water + (load - removed) / loop_kw_per_f


def _run_plan(seed, options, schedules, floors, caps, store, plant, scenario, reward, values=None):
    """Simulate B candidate plans of one scenario in a vector env, the setpoints kept within
    per-step ``floors`` .. ``caps`` (B, T) °F: the DP's choice where ``values`` has a value
    function, else ``caps``, or where ``store`` (B,) the highest setpoint that still removes
    the minimum unloading duty. Returns a dict: actions (B, T, 2n), observations (B, T+1, obs_dim),
    energy (B,) kWh, setpoints (B, T) °F, temperature (B, T) °F, held (B, T) bool (a lockout
    held a scheduled start, so the schedule did not run)."""
    B, T, n = schedules.shape
    env = sim.VecChillerPlantEnv(B, plant, scenario, reward)
    obs, info = env.reset(seed=[seed] * B, options=options)
    demand, _ = scenario_steps(seed, scenario, plant, options)
    loop_kw_per_f = plant.loop_heat_capacity_kj_per_f / plant.step_s
    duty_per_f = 1.0 / (plant.return_air_f - plant.coil_full_duty_water_f)
    out = {"actions": np.zeros((B, T, 2 * n)), "energy": np.zeros(B), "setpoints": np.zeros((B, T)),
           "temperature": np.zeros((B, T)), "held": np.zeros((B, T), dtype=bool)}
    observations = [obs]
    for t in range(T):
        water = np.asarray(info["chilled_water_f"], dtype=float)
        load = demand[t] * np.clip((plant.return_air_f - water) * duty_per_f, 0.0, 1.0)
        n_run = np.maximum(schedules[:, t].sum(axis=1), 1)
        # the highest setpoint at which the running chillers still remove their minimum
        # unloading duty (below it they false-load: the same power for less cooling)
        storing = water + (load - n_run * plant.min_unloading_kw) / loop_kw_per_f
        setpoint = np.where(store, np.minimum(caps[:, t], storing), caps[:, t])
        for b, value in enumerate(values or []):
            if value is None:
                continue
            states, grid, V, model = value
            cost, nxt = _step_cost(water[b], grid, t, *model[:2], schedules[b], *model[2:], plant)
            cost = cost + np.interp(nxt, states, V[t + 1], right=np.inf)
            cost[(grid > caps[b, t] + 1e-9) | (grid < floors[b, t] - 1e-9)] = np.inf
            if np.isfinite(cost).any():
                setpoint[b] = grid[int(np.argmin(cost))]
        setpoint = np.clip(np.maximum(setpoint, floors[:, t]), plant.setpoint_min_f, plant.setpoint_max_f)
        action = sim.encode_action(schedules[:, t], np.repeat(setpoint[:, None], n, axis=1), plant)
        obs, _, _, _, info = env.step(action)
        observations.append(obs)
        out["actions"][:, t], out["setpoints"][:, t] = action, setpoint
        out["energy"] += info["power_kw"] * (plant.step_s / 3600.0)
        out["temperature"][:, t] = info["temperature_f"]
        out["held"][:, t] = (np.asarray(info["enabled"], dtype=bool) != schedules[:, t]).any(axis=1)
    out["observations"] = np.stack(observations, axis=1)
    return out


def _repair(plan: dict, floors, caps, plant, reward) -> np.ndarray:
    """Tighten the setpoint bounds where the supply temperature left the constraint; which candidates
    changed (B,).

    For a violation of e °F at the end of step v, the setpoints of steps v-2..v move by
    e / (1 - lag^3) + SETPOINT_REPAIR_F below (too warm) or above (too cold) what they
    were: the supply temperature follows the loop through its first-order lag, so a
    3-step change of the loop reaches it by the factor 1 - lag^3.
    """
    lag = math.exp(-plant.step_s / plant.supply_lag_s)
    gain = 1.0 - lag ** REPAIR_WINDOW_STEPS
    warm = plan["temperature"] - reward.constraint_high_f
    cold = reward.constraint_low_f - plan["temperature"]
    changed = np.zeros(len(caps), dtype=bool)
    for b, v in zip(*np.nonzero((warm > 0) | (cold > 0))):
        window = slice(max(0, v - REPAIR_WINDOW_STEPS + 1), v + 1)
        if warm[b, v] > 0:
            caps[b, window] = np.minimum(caps[b, window], plan["setpoints"][b, window]
                                         - REPAIR_STEP * warm[b, v] / gain - SETPOINT_REPAIR_F)
        else:
            floors[b, window] = np.maximum(floors[b, window], plan["setpoints"][b, window]
                                           + REPAIR_STEP * cold[b, v] / gain + SETPOINT_REPAIR_F)
        changed[b] = True
    np.clip(caps, plant.setpoint_min_f, plant.setpoint_max_f, out=caps)
    np.clip(floors, plant.setpoint_min_f, caps, out=floors)
    return changed


class EnergyOptimalController:
    """The least episode energy at zero 50..60 °F violations and n_e = n_d: the physical limit.

    Perfect knowledge: at ``reset(seed)`` it plans the whole episode on its own copy of the
    plant (a vector env reset with the same seed, so bit for bit the env it will control);
    ``act`` replays the plan and checks that the env follows it (else RuntimeError).

    The plan:

    * Chillers: :func:`rotation_schedule` (``handover=True``: every chiller runs, equal run
      time, the fewest starts McNaughton's rule needs; False: the first n_d throughout).
      On a plant whose soft-load needs it, each incoming chiller is switched on k steps
      before the outgoing one stops; k is searched over 0..(pre-start + soft-load)/step + 1
      and the cheapest k with zero violations is kept (``overlap_steps``: steps with
      n_e > n_d).
    * Setpoints: dynamic programming over the loop temperature (the only state the setpoint
      changes that costs energy; the chillers' start-up state follows the fixed schedule).
      Grid: 0.05 °F for the setpoint, 38..46 °F, and for the loop temperature, from 38 °F up to
      the highest loop temperature the schedule can reach (:func:`_dp_grids`; above 46 °F where
      a soft-load or a hand-over leaves the chillers short of capacity); the step model is the
      kernel's equations (load, equal shares within available capacity, soft-load and
      compressor fractions, EIR power); the value to go is interpolated linearly. Executed in
      closed loop on the exact model: at every step the setpoint minimises step energy plus
      value to go from the model's actual loop temperature. The supply temperature (the
      50..60 °F constraint) is checked on the exact model: where it leaves the range, the
      setpoint bounds of the 3 steps up to the violation are tightened by half the
      estimated correction (:func:`_repair`) and the programme is solved again, until no
      violation is left (at most 40 passes). On the paper plant 46 °F holds the supply at or
      below ~59.5 °F at the highest demand, so the bounds never bind and one pass suffices.
      Two simple plans run alongside (46 °F throughout; 46 °F but never below the minimum
      unloading duty), and the cheapest feasible of all is kept.
    * On the realistic preset (10-min soft-load, 1-min pre-start) the cheapest feasible
      hand-over needs no overlap (``overlap_steps`` = 0 on seeds 0..19): the loop's thermal
      mass carries the building through the new chiller's soft-load.

    Runtime: planning 20 episodes (seeds 10000..10019) takes ~11-14 s on the paper plant and
    ~14-21 s on the realistic one, with or without ``handover_search`` (2 cores shared with a
    benchmark run; it was ~10 s for both with the loop grid cut at 46 °F).

    Why this is optimal, and to what resolution: for the fixed chiller schedule the only
    energy-relevant state is the loop temperature, and the DP is exact over setpoint
    sequences on the 0.05 °F grid up to the linear interpolation of the value to go (the
    loop-temperature grid covers every reachable state, 46 °F being no limit on it); it
    finds what the simple rules miss, spreading the cooling in time (power is convex in the
    duty: the loop's thermal mass is used to even it out). The tests check that no
    controller in the project (HBP, a sweep of feedback controllers, the look-ahead
    reference) beats it on 5 seeds of the paper plant and 3 of the realistic one, and that an
    exhaustive search over whole-degree setpoint
    sequences on a 4-step horizon finds nothing cheaper. :func:`energy_lower_bound_kwh`
    frames it from below: its relaxation moves cooling in time for free and lets the loop
    store heat up to the highest temperature the supply constraint allows, so the gap (seeds
    10000..10019: 3.5-4.9 %, mean 4.1 % on the paper plant; 3.9-5.2 %, mean 4.4 % on the
    realistic one, 3.2-5.0 % with ``handover_search``) bounds what any controller could gain.
    Resolution: halving the grid to 0.025 °F changes the planned energy by at most 0.02 kWh
    (seeds 0..3, paper plant). Where the constraint binds, the repaired bounds are an
    inner approximation of the feasible set, so the plan is feasible but may be a little
    conservative: with the upper constraint at 57.5 °F it still beats every feedback
    controller of a 24-point sweep on seeds 0..4 (by 0.2-1 %; a test checks two seeds).

    Args:
        plant, scenario, reward: the env's configs (None: defaults).
        handover: require every chiller to run (True) or not (False).
        handover_search: instead of equal run time, search the time of one hand-over of the
            whole group (chillers 0..n_d-1 -> the next n_d): every step and overlap screened
            with the 46 °F plan, the best few refined as above, the equal-run-time schedules
            kept among the candidates (so it never does worse). Needs n <= 2 n_d. Works on both
            presets and sets ``feasible`` per episode like the default. It shows what equal run
            time costs in energy: nothing on the paper plant (seeds 10000..10019: the same
            energy), 3-15 kWh (up to 0.8 %) on the realistic one (seeds 10000..10019), by a
            hand-over in the last steps, whose soft-load then falls partly after the episode end
            (the loop ends above 46 °F, which :func:`energy_lower_bound_kwh` allows for).
            ``reproduce.py`` uses ``handover_search=True`` for its energy-optimal rows.

    Ties: plans within ``ENERGY_TIE_KWH`` (0.02 kWh, the resolution above) of the cheapest are
    equal in energy, and of them the plan of the earliest schedule is kept: the equal-run-time
    ones first, then the searched hand-overs in the order of their screened energy. On the
    paper plant every hand-over step costs the same energy, so the step was picked by the DP's
    last digits (1.7e-4 kWh apart), and the return, whose balance term turns on it, moved with
    them: 924, 1,006 and 1,273 on the paper task's 20 evaluation seeds from the same code on
    three floating-point setups (docs/CROSS_CPU.md). Where the equal-run-time plan is among the
    ties, as on the paper plant, the plan kept no longer depends on them. Without the search
    the same rule keeps the smallest hand-over overlap among ties.
    Attributes (after reset):
        overlap_steps: steps with more than n_d chillers on (the hand-overs' overlap).
        planned_energy_kwh: the plan's episode energy.
        feasible: whether the plan has zero violations.
        schedule: (T, n) bool, the chillers it runs.
    """

    def __init__(self, plant=None, scenario=None, reward=None, handover: bool = True,
                 handover_search: bool = False):
        self.plant, self.scenario, self.reward = _configs(plant, scenario, reward)
        self.handover, self.handover_search = bool(handover), bool(handover_search)
        n, n_d = self.plant.n_chillers, self.reward.n_desired
        if self.handover_search and not (self.handover and 0 < n_d < n <= 2 * n_d):
            raise ValueError(f"handover_search needs handover=True and n_d < n <= 2 n_d (one group hand-over "
                             f"runs every chiller), got n = {n}, n_d = {n_d}")
        self._plan = None

    def plan(self, seed, options=None):
        """Plan one episode: (actions (T, 2n), observations (T+1, obs_dim), energy kWh, overlap steps,
        feasible)."""
        p, T = self.plant, self.scenario.episode_steps
        n, n_d = p.n_chillers, self.reward.n_desired
        overlaps = [0]
        if self.handover and 0 < n_d < n:
            overlaps = list(range(handover_overlap_steps(p) + 2))
        if not self.handover_search:
            return self._best_plan(seed, options,
                                   [rotation_schedule(n, n_d, T, True, k) if self.handover
                                    else rotation_schedule(n, n_d, T, False) for k in overlaps])
        # screen every hand-over step and overlap with the simplest plan (46 °F), refine the best few
        candidates = [_group_handover(n, n_d, T, h, k) for h in range(1, T) for k in overlaps]
        schedules = np.stack(candidates)
        plan = _run_plan(seed, options, schedules, np.full(schedules.shape[:2], p.setpoint_min_f),
                         np.full(schedules.shape[:2], p.setpoint_max_f), np.zeros(len(schedules), dtype=bool),
                         p, self.scenario, self.reward)
        outside = ((plan["temperature"] > self.reward.constraint_high_f)
                   | (plan["temperature"] < self.reward.constraint_low_f))
        order = np.argsort(np.where((outside | plan["held"]).any(axis=1), np.inf,
                                    plan["energy"]))[:HANDOVER_REFINE]
        equal = [rotation_schedule(n, n_d, T, True, k) for k in overlaps]     # so the search never does worse
        return self._best_plan(seed, options, equal + [candidates[i] for i in order])

    def _best_plan(self, seed, options, base: list):
        """The cheapest feasible plan over chiller schedules ``base`` x the three setpoint rules; plans within
        ENERGY_TIE_KWH of the cheapest are ties, of which the one of the earliest schedule in ``base`` is kept
        (the cheapest of its rules)."""
        p, n_d = self.plant, self.reward.n_desired
        schedules = np.stack(list(base) * 3)
        store = np.repeat([True, False, False], len(base))
        dp = np.repeat([False, False, True], len(base))
        caps = np.full(schedules.shape[:2], p.setpoint_max_f)
        floors = np.full(schedules.shape[:2], p.setpoint_min_f)
        values, changed = [None] * len(schedules), dp.copy()
        for _ in range(MAX_REPAIRS):
            values = [_dp_values(seed, options, schedules[b], floors[b], caps[b], p, self.scenario)
                      if changed[b] else values[b] for b in range(len(schedules))]
            plan = _run_plan(seed, options, schedules, floors, caps, store, p, self.scenario, self.reward,
                             values)
            changed = _repair(plan, floors, caps, p, self.reward) & dp
            if not changed.any():
                break
        outside = ((plan["temperature"] > self.reward.constraint_high_f)
                   | (plan["temperature"] < self.reward.constraint_low_f))
        feasible = ~(outside | plan["held"]).any(axis=1)
        energy = plan["energy"]
        cost = np.where(feasible, energy, np.inf)
        best = int(np.argmin(energy))
        if feasible.any():
            ties = np.flatnonzero(cost <= cost.min() + ENERGY_TIE_KWH)
            best = int(min(ties, key=lambda b: (b % len(base), cost[b])))
        actions, observations = plan["actions"], plan["observations"]
        self.schedule = schedules[best]
        overlap = int(np.sum(schedules[best].sum(axis=1) > n_d))
        return actions[best], observations[best], float(energy[best]), overlap, bool(feasible[best])

    def reset(self, seed=None, options=None):
        (self._actions, self._observations, self.planned_energy_kwh, self.overlap_steps,
         self.feasible) = self.plan(seed, options)
        self.t = 0
        self._plan = True

    def act(self, obs, info) -> np.ndarray:
        if self._plan is None:
            raise RuntimeError("EnergyOptimalController.reset(seed) must be called with the env's seed")
        if (self.t >= len(self._actions)
                or not np.allclose(self._observations[self.t], obs, rtol=0.0, atol=1e-9)):
            raise RuntimeError("EnergyOptimalController is out of sync with the env: reset it with the env's "
                               "seed and options, and feed every step through act()")
        action = self._actions[self.t]
        self.t += 1
        return action.copy()


# ---------------------------------------------------------------------------
# 6. Evaluation: episodes, traces and every metric (one definition, for controllers and learners)
# ---------------------------------------------------------------------------
TERMS = ("balance", "onoff", "power", "temperature")
TRACED = ("temperature_f", "power_kw", "startup_kw", "enabled", "setpoints_f")


def _configs_of(controller, plant=None, scenario=None, reward=None) -> tuple:
    """The sim configs to evaluate on: those passed, else the controller's own (its ``plant``,
    ``scenario``, ``reward`` attributes, kept in a trained controller's checkpoint), else the paper's."""
    def pick(given, name, cls):
        own = getattr(controller, name, None)
        return given if given is not None else own if isinstance(own, cls) else None
    return (pick(plant, "plant", sim.PlantConfig), pick(scenario, "scenario", sim.ScenarioConfig),
            pick(reward, "reward", sim.RewardConfig))


class ControllerError(RuntimeError, ValueError):
    """A controller failed while :func:`run_episodes` (and so :func:`evaluate`) ran it: it raised in ``reset``
    or ``act`` (any exception, ``SystemExit`` included: a ``sys.exit()`` inside ``act`` must not end the
    evaluating program as if it had finished), or the env refused the action it returned (a wrong shape, NaN).

    Attributes (the message says them too; the original exception is ``__cause__``):
        controller: the controller's class name.
        seed: the scenario seed of the episode (a batched controller acts for all of them at once: then the
            tuple of every seed).
        step: the env step (0-based) whose action it was computing, None if it failed in ``reset``.

    A ValueError too, so that a caller that catches bad input (a ``--controller`` of reproduce.py or of this
    module's command line) names it as before. KeyboardInterrupt (Ctrl-C, and SIGTERM as
    ``files.Terminated``) is not turned into this error: it stops the run as it does everywhere, with a note
    saying the controller, the seed and the step.
    """

    def __init__(self, message: str, controller: str, seed, step):
        super().__init__(message)
        self.controller, self.seed, self.step = controller, seed, step


def _copied(info: dict) -> dict:
    """A copy of an info dict of the env (its arrays and its dict of reward terms copied too), to hand a
    controller: nothing it does to it reaches the env or the traces the metrics come from."""
    return {key: value.copy() if isinstance(value, np.ndarray) else _copied(value) if isinstance(value, dict)
            else value for key, value in info.items()}


def _traced(info: dict) -> dict:
    """What the metrics are computed from, taken from an env step's ``info`` as the env returned it (the
    controller only ever sees a copy, :func:`_copied`): :data:`TRACED` and the reward terms."""
    return {key: info[key] for key in TRACED + ("reward_terms",)}


def _where(controller, method: str, seeds: list, step) -> str:
    """'controller X.act, at step 17 (0-based) of the episode of scenario seed 3': what a failure names."""
    episodes = (f"the episode of scenario seed {seeds[0]}" if len(seeds) == 1 else
                f"the episodes of scenario seeds {seeds[0]}..{seeds[-1]} (all {len(seeds)} at once)")
    return (f"controller {type(controller).__name__}.{method}, "
            f"{'in reset' if step is None else f'at step {step} (0-based)'} of {episodes}")


def _failed(what: str, controller, seeds: list, step) -> ControllerError:
    seed = seeds[0] if len(seeds) == 1 else tuple(seeds)
    return ControllerError(what, type(controller).__name__, seed, step)


def _controller_call(controller, method: str, seeds: list, step, *args):
    """``controller.<method>(*args)`` for the episodes of ``seeds`` at env step ``step`` (None: reset); what
    it raises comes out as a :class:`ControllerError` that says so (KeyboardInterrupt passes, with a note)."""
    try:
        return getattr(controller, method)(*args)
    except KeyboardInterrupt as stop:        # Ctrl-C or SIGTERM: the run stops, as it does everywhere
        stop.add_note(f"stopped in {_where(controller, method, seeds, step)}")
        raise
    except (Exception, SystemExit) as error:
        raise _failed(f"{_where(controller, method, seeds, step)} failed: {type(error).__name__}: {error}",
                      controller, seeds, step) from error


def _step(env, controller, seeds: list, obs, info) -> tuple:
    """One env step, with the action the controller (``act`` or ``act_batch``) chose from copies of ``obs``
    and ``info``: (obs, reward, truncated, info) as the env returned them. An action the env refuses is the
    controller's :class:`ControllerError`."""
    method, step = ("act_batch" if isinstance(env, sim.VecChillerPlantEnv) else "act"), env.t
    action = _controller_call(controller, method, seeds, step, obs.copy(), _copied(info))
    try:
        obs, reward, _, truncated, info = env.step(action)
    except (ValueError, TypeError) as refused:
        raise _failed(f"{_where(controller, method, seeds, step)}: the env refused its action ({refused})",
                      controller, seeds, step) from refused
    return obs, reward, truncated, info


def run_episodes(controller, seeds, plant=None, scenario=None, reward=None, progress: bool = False) -> dict:
    """One greedy episode per seed; per-step traces, (E, T) or (E, T, n) arrays.

    Controllers with the batched pair (``reset_batch``/``act_batch``, :class:`BatchController`)
    run all seeds together in one vector env (building i is identical to a single env reset
    with seeds[i]); the others (:class:`Controller`: ``reset``/``act``) run one single env per
    seed. The sim configs are those passed, else the controller's own (see ``evaluate``).

    The controller is handed copies of obs and info, and the traces keep what the env returned: a controller
    cannot change what is measured (nor the env's state, which a vector env's info arrays are). One that
    fails (raises, exits, returns an action the env refuses) raises :class:`ControllerError` naming the seed
    and the step.

    Args:
        seeds: a non-empty sequence of scenario seeds, integers >= 0 (ValueError otherwise).
    """
    seeds = checks.check_seeds("seeds", seeds)
    plant, scenario, reward = _configs_of(controller, plant, scenario, reward)
    if hasattr(controller, "act_batch"):
        env = sim.VecChillerPlantEnv(len(seeds), plant, scenario, reward)
        obs, info = env.reset(seed=seeds)
        _controller_call(controller, "reset_batch", seeds, None, len(seeds))
        initial, steps = info["enabled"].copy(), []
        for _ in tqdm(range(env.scenario.episode_steps), desc="evaluate", disable=not progress, leave=False):
            obs, r, _, info = _step(env, controller, seeds, obs, info)
            steps.append((_traced(info), r))
    else:
        episodes, initial = [], []
        for seed in tqdm(seeds, desc="evaluate", disable=not progress, leave=False):
            env = sim.ChillerPlantEnv(plant, scenario, reward)
            obs, info = env.reset(seed=seed)
            _controller_call(controller, "reset", [seed], None, seed)
            initial.append(info["enabled"].copy())
            episode, truncated = [], False
            while not truncated:
                obs, r, truncated, info = _step(env, controller, [seed], obs, info)
                episode.append((_traced(info), r))
            episodes.append(episode)
        # the same layout as the vector env's: per step, every key with a leading axis of episodes
        steps = [({key: np.array([e[t][0][key] for e in episodes]) for key in TRACED}
                  | {"reward_terms": {k: np.array([e[t][0]["reward_terms"][k] for e in episodes])
                                      for k in TERMS}},
                  np.array([e[t][1] for e in episodes])) for t in range(len(episodes[0]))]
    traces = {key: np.stack([info[key] for info, _ in steps], axis=1) for key in TRACED}
    traces.update({f"reward_{k}": np.stack([info["reward_terms"][k] for info, _ in steps], axis=1)
                   for k in TERMS})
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


def _switching_metrics(with_start: np.ndarray, step_h: float, hour: int, n_desired: int) -> tuple:
    """One episode's (avg_chiller_off_time_h, short_cycles, handovers) from its (T+1, n) enable states.

    Row 0 is the starting state, so a run's steps within the episode are max(start, 1)..end.
    """
    T, n = with_start.shape[0] - 1, with_start.shape[1]
    off_lengths, short = [], 0
    for i in range(n):
        for value, start, end in _runs(with_start[:, i]):
            steps = end - max(start, 1)
            if not value and steps > 0:
                off_lengths.append(steps * step_h)
            if start > 0 and end <= T and steps < hour:   # opened and closed by switches
                short += 1
    off_time = float(np.mean(off_lengths)) if off_lengths else float("nan")
    # hand-overs: changes of WHICH n_d chillers run, between spells of exactly n_d running chillers
    # (steps with another count are skipped); for n_d = 1, changes of which chiller runs alone
    spells = [tuple(np.flatnonzero(row)) for row in with_start if row.sum() == n_desired]
    handovers = sum(a != b for a, b in zip(spells, spells[1:]))
    return off_time, short, handovers


def starts_per_chiller(traces: dict) -> np.ndarray:
    """(E, n) off -> on switches of each chiller per episode: the one definition of a start (the
    starting state ``initial_enabled`` counts as the step before the first)."""
    # (E, T+1, n)
    with_start = np.concatenate([traces["initial_enabled"][:, None, :], traces["enabled"]], axis=1)
    return (with_start[:, 1:] & ~with_start[:, :-1]).sum(axis=1)


def episode_metrics(traces: dict, plant: sim.PlantConfig | None = None,
                    reward: sim.RewardConfig | None = None) -> dict:
    """Per-episode metrics (arrays of length E) from the traces of :func:`run_episodes`.

    energy_kwh, mean_power_kw         sum and mean of the plant power (paper: "average power used
                                      every 5 minutes")
    violation_steps                   steps outside 50..60 °F (paper: "number of temperature violations")
    violation_degree_hours            °F h outside 50..60 °F (BOPTEST's discomfort form)
    chiller_starts                    off -> on switches (the starting state counts as the step before)
    handovers                         changes of which n_d chillers run, between spells of exactly n_d
                                      running chillers (steps with another count are skipped); for
                                      n_d = 1: changes of which chiller runs alone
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
    E = enabled.shape[0]
    excess = np.maximum(0.0, np.maximum(temperature - reward.constraint_high_f,
                                        reward.constraint_low_f - temperature))
    with_start = np.concatenate([traces["initial_enabled"][:, None, :], enabled], axis=1)    # (E, T+1, n)
    out = {
        "energy_kwh": power.sum(axis=1) * step_h,
        "mean_power_kw": power.mean(axis=1),
        "violation_steps": (excess > 0).sum(axis=1),
        "violation_degree_hours": excess.sum(axis=1) * step_h,
        "chiller_starts": starts_per_chiller(traces).sum(axis=1),
        "zero_chiller_steps": (enabled.sum(axis=2) == 0).sum(axis=1),
        "wrong_count_steps": (enabled.sum(axis=2) != reward.n_desired).sum(axis=1),
        "task_return": traces["reward"].sum(axis=1),
    }
    out.update({f"return_{k}": traces[f"reward_{k}"].sum(axis=1) for k in TERMS})
    hour = int(round(3600.0 / plant.step_s))
    switching = [_switching_metrics(with_start[e], step_h, hour, reward.n_desired) for e in range(E)]
    out.update(avg_chiller_off_time_h=np.array([s[0] for s in switching], dtype=float),
               short_cycles=np.array([s[1] for s in switching], dtype=np.int64),
               handovers=np.array([s[2] for s in switching], dtype=np.int64))
    return out


def evaluate(controller, seeds, plant=None, scenario=None, reward=None, progress: bool = False) -> dict:
    """Run one greedy episode per seed; per-episode metrics, their means, and the per-step traces.

    ``plant``, ``scenario``, ``reward``: the sim configs; each one not passed is the controller's
    own (a trained controller keeps those it was trained on, in its checkpoint too), else the paper's.
    Returns {"episodes": {metric: (E,) array}, "mean": {metric: float}, "traces": {...}, "seeds": [...]}.
    The metrics are those of :func:`episode_metrics`.
    """
    seeds = checks.check_seeds("seeds", seeds)
    plant, scenario, reward = _configs_of(controller, plant, scenario, reward)
    traces = run_episodes(controller, seeds, plant, scenario, reward, progress)
    episodes = episode_metrics(traces, plant, reward)
    means = {k: float(np.nanmean(v)) if np.isfinite(v).any() else float("nan") for k, v in episodes.items()}
    return {"episodes": episodes, "mean": means, "traces": traces, "seeds": seeds}


# ---------------------------------------------------------------------------
# 7. The reference in return: the best scripted swap schedule under R(t)
# ---------------------------------------------------------------------------
EPISODE_STEPS = sim.ScenarioConfig().episode_steps
SWAP_PERIODS = (1, 2, 3, 6, 12, 24, 48, 72, EPISODE_STEPS)   # steps: 5 min .. 12 h (the last: never swap)
# The balance weight closest to a task whose scripted optimum on sim.plant_preset("realistic") is a 2-4 h swap
# (docs/HISTORY.md, "Where the hierarchy helps"). Once instant hand-overs (overlap 0) are in the family, NO
# alpha_h has a 2-4 h optimum with a clear margin: scripted_swap_study over seeds 0-4, best over overlaps, at
# alpha_h 10 / 3 / 2 the optimum is 1 h; at 1 it is 2 h by 1 return (507 vs 506 at 1 h); at 0.5 it is 2 h with
# 456 against 445 at 1 h, 447 at 4 h and 418 never (seeds 10000-10019: 457, 441, 449, 419); at 0.1 it moves to
# 4-6 h with the curve flat (416-421). 0.5 is the pinned value (tests/test_baselines.py);
# `reproduce.py --plant realistic --reward alpha_h=0.5`.
LONG_SWAP_ALPHA_H = 0.5
STUDY_METRICS = ("task_return", "return_balance", "return_power", "return_temperature", "energy_kwh",
                 "chiller_starts", "short_cycles", "violation_steps")


def scripted_swap_study(seeds, periods=SWAP_PERIODS, plant=None, scenario=None, reward=None,
                        overlap_steps: int | None = None) -> list:
    """What R(t) prefers: n_d chillers on, rotated every k steps, one FeedbackPolicy for the setpoint.

    No learning. Row per (overlap, period k in ``periods``, steps): overlap_steps, swap_every_min and the
    episode means of :data:`STUDY_METRICS`, ordered by overlap then period. At each swap the incoming
    chillers overlap the outgoing ones for ``overlap_steps`` steps (None: every overlap 0 ..
    :func:`handover_overlap_steps`, so 0 alone on the paper plant; on a soft-loading plant 0 is an instant
    hand-over, the incoming chiller pre-starting and soft-loading while the outgoing one is already off);
    a period not longer than the overlap cannot be run and is left out. Under anti-recycle lockouts a swap
    inside the lockout is held by the plant, and the row shows what that costs.
    """
    plant, scenario, reward = _configs(plant, scenario, reward)
    overlaps = range(handover_overlap_steps(plant) + 1) if overlap_steps is None else [int(overlap_steps)]
    cases = [(o, int(k)) for o in overlaps for k in periods if k > o or k >= scenario.episode_steps]
    policies = [FeedbackPolicy(plant, n_on=reward.n_desired, swap_every=k, overlap_steps=o if k > o else 0,
                               episode_steps=scenario.episode_steps) for o, k in cases]
    seeds = checks.check_seeds("seeds", seeds)
    m = episode_metrics(run_episodes(StackedBatch(policies, len(seeds)), seeds * len(cases), plant, scenario,
                                     reward), plant, reward)
    E = len(seeds)
    return [{"overlap_steps": o, "swap_every_min": k * plant.step_s / 60.0,
             **{key: float(np.mean(m[key][i * E:(i + 1) * E])) for key in STUDY_METRICS}}
            for i, (o, k) in enumerate(cases)]


class StackedBatch:
    """Several batch controllers side by side in one vector env, controller i on buildings
    i*per .. (i+1)*per - 1 (so one env step serves them all; a :class:`BatchController`)."""

    def __init__(self, controllers, per: int):
        self.controllers, self.per = controllers, per

    def reset_batch(self, num_envs: int):
        for c in self.controllers:
            c.reset_batch(self.per)

    def act_batch(self, obs, info) -> np.ndarray:
        parts = []
        for i, c in enumerate(self.controllers):
            rows = slice(i * self.per, (i + 1) * self.per)
            parts.append(c.act_batch(obs[rows], {k: v[rows] for k, v in info.items() if k != "reward_terms"
                                                  and np.ndim(v) >= 1}))
        return np.concatenate(parts)


def best_scripted_return(seeds, periods=SWAP_PERIODS, plant=None, scenario=None, reward=None,
                         overlap_steps: int | None = None) -> dict:
    """The row of :func:`scripted_swap_study` with the highest mean task return over periods and overlaps."""
    rows = scripted_swap_study(seeds, periods, plant, scenario, reward, overlap_steps)
    return max(rows, key=lambda row: row["task_return"])


# ---------------------------------------------------------------------------
# 7b. Any chiller schedule as a controller (the schedules of optimum.py run through these)
# ---------------------------------------------------------------------------
class ScheduledFeedback(FeedbackPolicy):
    """:class:`FeedbackPolicy`'s setpoint law on an explicit chiller schedule.

    ``schedules`` is a (T, n) bool table for one env (:meth:`act`) or every building alike, or a
    (B, T, n) table for B buildings (:meth:`act_batch`): building b asks for chillers
    ``schedules[b, t]`` in step t; every building keeps its own PI state. None: chiller 0 alone for
    an episode of ``sim.ScenarioConfig().episode_steps``.
    """

    def __init__(self, plant: sim.PlantConfig | None = None, schedules: np.ndarray | None = None, **pi):
        plant = plant or sim.PlantConfig()
        if schedules is None:
            schedules = np.zeros((sim.ScenarioConfig().episode_steps, plant.n_chillers), dtype=bool)
            schedules[:, 0] = True
        self.schedules = np.asarray(schedules, dtype=bool)
        if self.schedules.ndim not in (2, 3) or self.schedules.shape[-1] != plant.n_chillers:
            raise ValueError(f"schedules must be (T, {plant.n_chillers}) or (B, T, {plant.n_chillers}) bool, "
                             f"got shape {self.schedules.shape}")
        super().__init__(plant, n_on=1, swap_every=None, episode_steps=self.schedules.shape[-2], **pi)

    def enabled_at(self, t: int) -> np.ndarray:
        return self.schedules[..., t, :]


def handover_schedules(starts: list, steps: int, overlap_steps) -> np.ndarray:
    """(steps, 2) bool: chiller 0 first; at each step u in ``starts`` the idle chiller is asked to start,
    both run for k steps (u .. u + k - 1), then the started one runs alone until the next start.

    ``overlap_steps`` is k for every hand-over (an int) or one k per start (a list as long as ``starts``,
    in the order of ``starts``): the DP chooses each hand-over's overlap."""
    ks = ([int(overlap_steps)] * len(starts) if np.ndim(overlap_steps) == 0
          else [int(k) for k in overlap_steps])
    if len(ks) != len(starts):
        raise ValueError(f"overlap_steps must be an int or one per start ({len(starts)}), got {len(ks)}")
    pairs = sorted(zip((int(u) for u in starts), ks))
    enabled = np.zeros((steps, 2), dtype=bool)
    begins = [0] + [u for u, _ in pairs]
    ends = [u + k for u, k in pairs] + [steps]
    for j, (begin, end) in enumerate(zip(begins, ends)):
        enabled[begin:min(end, steps), j % 2] = True
    return enabled


def startup_sensitivity(seeds, startup_energies_kwh=(5.0, 10.0, 25.0, 50.0, 100.0, 200.0),
                        soft_loads_s=(60.0, 300.0, 600.0, 900.0), lockouts=(False, True),
                        alpha_h_values=(30.0, 10.0, 3.0, 1.0, 0.3, 0.1, 0.03, 0.01), periods=SWAP_PERIODS,
                        base_plant=None, scenario=None, reward=None) -> dict:
    """The reward's optimum as a function of start-up physics and of the balance weight
    (docs/DEVIATIONS.md, deviation 4, Fig. 10).

    No learning. For every cell, :func:`best_scripted_return` over ``periods``:

    * plant grid: start-up energy (kWh) x soft-load time (s) x lockouts off/on, all else
      ``base_plant`` (None: the paper plant). Lockouts on take the start-to-start and
      stop-to-start times of ``sim.plant_preset("realistic")``; off sets them to 0.
      Soft-loading plants overlap the incoming chiller by :func:`handover_overlap_steps`.
    * weight grid: alpha_h over ``alpha_h_values`` on ``base_plant``, other weights fixed.

    Returns a dict: the grids, ``best_swap_min`` (E, S, L) and ``best_return`` (E, S, L)
    for the plant grid, ``alpha_best_swap_min`` and ``alpha_best_return`` (A,), the
    lockout times used (s) and ``seconds`` (wall time).
    """
    start = time.perf_counter()
    plant0, scenario, reward = _configs(base_plant, scenario, reward)
    # the manufacturers' lockout times (docs/startup_sources.md)
    realistic = sim.plant_preset("realistic")
    lock = {k: getattr(realistic, k) for k in ("min_start_to_start_s", "min_stop_to_start_s")}
    shape = (len(startup_energies_kwh), len(soft_loads_s), len(lockouts))
    best_swap, best_return = np.full(shape, np.nan), np.full(shape, np.nan)
    for i, energy in enumerate(startup_energies_kwh):
        for j, soft in enumerate(soft_loads_s):
            for k, locked in enumerate(lockouts):
                changes = {"startup_energy_kwh": energy, "soft_load_s": soft}
                changes.update({key: (value if locked else 0.0) for key, value in lock.items()})
                # a bad value raises ValueError naming the field
                plant = dataclasses.replace(plant0, **changes)
                row = best_scripted_return(seeds, periods, plant, scenario, reward)
                best_swap[i, j, k], best_return[i, j, k] = row["swap_every_min"], row["task_return"]
    alpha_swap, alpha_return = np.full(len(alpha_h_values), np.nan), np.full(len(alpha_h_values), np.nan)
    for a, alpha in enumerate(alpha_h_values):
        row = best_scripted_return(seeds, periods, plant0, scenario,
                                   dataclasses.replace(reward, alpha_h=alpha))
        alpha_swap[a], alpha_return[a] = row["swap_every_min"], row["task_return"]
    return {"startup_energies_kwh": list(startup_energies_kwh), "soft_loads_s": list(soft_loads_s),
            "lockouts": list(lockouts), "alpha_h_values": list(alpha_h_values),
            "periods_min": [p * plant0.step_s / 60.0 for p in periods], "lockout_s": lock,
            "best_swap_min": best_swap, "best_return": best_return,
            "alpha_best_swap_min": alpha_swap, "alpha_best_return": alpha_return,
            "seconds": time.perf_counter() - start}


# ---------------------------------------------------------------------------
# 8. A look-ahead controller (not optimal; kept to show what a short look-ahead misses)
# ---------------------------------------------------------------------------
class LookaheadReference:
    """A 15-minute look-ahead setpoint controller with perfect knowledge. Not optimal.

    It keeps its own copy of the plant, reset with the same seed as the real one and fed
    the same actions (an observation that differs from its model's raises RuntimeError).
    Chillers follow :func:`rotation_schedule` (equal run time). Setpoint: the highest one
    whose look-ahead of ``horizon`` steps, holding it, keeps the temperature at or below
    ``upper_f``, by bisection to ``tolerance_f``; 38 °F if none does.

    What it teaches: aiming at 56.5 °F, inside the reward band, is what R(t)'s temperature
    term asks for, but it is not the energy optimum. :class:`EnergyOptimalController`, which
    only holds the 50..60 °F constraint, uses less energy (docs/HISTORY.md, "What we found"), and so does
    a plain FeedbackPolicy aimed near 60 °F. This was ``ModelPredictiveReference``.

    Args:
        plant, scenario, reward: configs of the env it will control.
        horizon: look-ahead steps (3 = 15 min, the supply lag's 1.5 time constants).
        upper_f: the temperature the look-ahead may reach, °F.
        tolerance_f: bisection tolerance on the setpoint, °F.
    """

    def __init__(self, plant=None, scenario=None, reward=None, horizon: int = 3, upper_f: float = 56.5,
                 tolerance_f: float = 0.05):
        self.model = sim.ChillerPlantEnv(plant, scenario, reward)
        self.plant = self.model.plant
        self.horizon, self.upper_f, self.tolerance_f = horizon, upper_f, tolerance_f
        self.schedule = rotation_schedule(self.plant.n_chillers, self.model.reward_config.n_desired,
                                          self.model.scenario.episode_steps)
        self._started = False

    def reset(self, seed=None, options=None):
        self._model_obs = self.model.reset(seed=seed, options=options)[0]
        self.t = 0
        self._started = True

    def enabled_at(self, t: int) -> np.ndarray:
        return self.schedule[min(t, len(self.schedule) - 1)]

    def _peak_temperature(self, setpoint_f: float) -> float:
        env = copy.deepcopy(self.model)
        peak = -np.inf
        for k in range(self.horizon):
            if env.t >= env.scenario.episode_steps:
                break
            info = env.step(make_action(self.enabled_at(self.t + k), setpoint_f, self.plant))[4]
            peak = max(peak, info["temperature_f"])
        return peak

    def act(self, obs, info) -> np.ndarray:
        if not self._started:
            raise RuntimeError("LookaheadReference.reset(seed) must be called with the env's seed")
        if not np.allclose(self._model_obs, obs, rtol=0.0, atol=1e-9):
            raise RuntimeError("LookaheadReference is out of sync with the env: reset it with the "
                               "env's seed and options, and feed every step through act()")
        low, high = self.plant.setpoint_min_f, self.plant.setpoint_max_f
        if self._peak_temperature(high) <= self.upper_f:
            setpoint = high
        elif self._peak_temperature(low) > self.upper_f:
            setpoint = low
        else:
            while high - low > self.tolerance_f:
                mid = 0.5 * (low + high)
                if self._peak_temperature(mid) <= self.upper_f:
                    low = mid
                else:
                    high = mid
            setpoint = low
        action = make_action(self.enabled_at(self.t), setpoint, self.plant)
        self._model_obs = self.model.step(action)[0]
        self.t += 1
        return action


# ---------------------------------------------------------------------------
# 9. Bring your own controller: a module:factory name made into a checked controller
# ---------------------------------------------------------------------------
class PolicyController:
    """A plain policy function of the observation, ``policy(obs) -> action``, as a :class:`Controller`."""

    def __init__(self, policy):
        self.policy = policy

    def reset(self, seed=None):
        pass

    def act(self, obs, info) -> np.ndarray:
        return self.policy(obs)


def _factory_arguments(factory, plant, scenario, reward) -> dict:
    """The task's configs among ``plant``, ``scenario``, ``reward`` that ``factory`` takes by name."""
    import inspect
    try:
        parameters = inspect.signature(factory).parameters
    except (TypeError, ValueError):
        return {}
    given = {"plant": plant, "scenario": scenario, "reward": reward}
    return {name: value for name, value in given.items() if name in parameters}


def controller_from(name: str, plant=None, scenario=None, reward=None):
    """The controller ``module:factory`` names, checked before any work (``--controller`` of reproduce.py and
    of this module's command line).

    ``module`` is imported (the current folder first, as ``python -m`` would); ``factory`` is called with the
    task's ``plant``, ``scenario`` and ``reward`` configs that it takes by name (none, some or all). What it
    returns must be a controller with ``reset(seed)`` and ``act(obs, info)`` (:class:`Controller`; the batched
    pair is used if present), or a plain policy function ``policy(obs) -> action``. One step of the task's env
    checks that the action has the env's shape (2n,) and is finite. Raises ValueError saying what is wrong.
    """
    import importlib
    module_name, sep, factory_name = str(name).partition(":")
    if not sep or not module_name or not factory_name:
        raise ValueError(f"--controller takes MODULE:FACTORY (e.g. my_controllers:make), got {name!r}")
    if "" not in sys.path and "." not in sys.path:
        sys.path.insert(0, "")
    try:
        module = importlib.import_module(module_name)
    except Exception as error:       # an import runs the module's own code: any failure is the user's to see
        raise ValueError(f"--controller {name}: cannot import {module_name!r} "
                         f"({type(error).__name__}: {error})") from None
    factory = getattr(module, factory_name, None)
    if not callable(factory):
        raise ValueError(f"--controller {name}: module {module_name!r} has no callable {factory_name!r}")
    plant, scenario, reward = _configs(plant, scenario, reward)
    try:
        made = factory(**_factory_arguments(factory, plant, scenario, reward))
    except Exception as error:
        raise ValueError(f"--controller {name}: {factory_name}() failed "
                         f"({type(error).__name__}: {error})") from None
    if not (callable(getattr(made, "reset", None)) and callable(getattr(made, "act", None))):
        if not callable(made):
            raise ValueError(f"--controller {name}: {factory_name}() returned {type(made).__name__}, which "
                             "has neither reset(seed) and act(obs, info) (a controller) nor is a policy "
                             "function of the observation")
        made = PolicyController(made)
    _check_one_step(made, name, plant, scenario, reward)
    return made


def _check_one_step(controller, name: str, plant, scenario, reward):
    """ValueError unless ``controller``'s first action in the task's env has the env's shape and is finite."""
    env = sim.ChillerPlantEnv(plant, scenario, reward)
    obs, info = env.reset(seed=0)
    try:
        controller.reset(0)
        action = np.asarray(controller.act(obs, info), dtype=float)
    except Exception as error:
        raise ValueError(f"--controller {name}: its first action failed "
                         f"({type(error).__name__}: {error})") from None
    must = (f"--controller {name}: its actions must be {env.action_dim} finite numbers (enable flags then "
            "setpoints, sim.encode_action), got")
    if action.shape != (env.action_dim,):
        raise ValueError(f"{must} shape {action.shape}")
    if not np.isfinite(action).all():
        raise ValueError(f"{must} {action.tolist()} on the first step")


def _demo(seeds, plant=None, own=None):
    """Print what each non-learning controller (and ``own``: (name, controller)) does on a few scenario
    seeds."""
    print(f"{'controller':<34}{'energy kWh':>11}{'violations':>11}{'starts':>8}{'return':>9}")
    made = [("HBP (paper §5.1)", HeuristicPolicy(plant)), ("feedback, one chiller", FeedbackPolicy(plant)),
            ("15-min look-ahead", LookaheadReference(plant)),
            ("energy-optimal", EnergyOptimalController(plant))]
    for name, controller in made + ([own] if own else []):
        try:
            means = evaluate(controller, seeds, plant=plant)["mean"]
        except (Exception, SystemExit) as error:       # your controller's sys.exit() too: not a silent 0
            if own is None or controller is not own[1]:
                raise
            sys.exit(f"baselines.py: error: --controller {name} failed during its evaluation on the scenario "
                     f"seeds 0..{max(seeds)} after its first step passed ({type(error).__name__}: {error})")
        e, v, s, r = (means[k] for k in ("energy_kwh", "violation_steps", "chiller_starts", "task_return"))
        print(f"{name:<34}{e:>11.0f}{v:>11.1f}{s:>8.1f}{r:>9.0f}", flush=True)


MAX_DEMO_SEEDS = 1000       # the demo's --seeds: a typo guard (each seed is one episode of every controller)


def main(argv=None):
    """``python baselines.py``: what the controllers that do not learn do (see --help). Its printed table is
    the result: a reader gone early (``| head -1``) ends it quietly, a stdout that cannot be written
    (``> /dev/full``) with one line and status 1 (files.guard_streams)."""
    import argparse

    import files
    files.guard_streams("exit")
    parser = argparse.ArgumentParser(description="Print energy, violations, starts and task return of the "
                                                 "non-learning controllers on a few scenario seeds.")
    checks.add_once(parser, "--seeds", type=int, default=5,
                    help=f"scenario seeds 0..N-1, 1..{MAX_DEMO_SEEDS} (default 5)")
    checks.add_once(parser, "--plant", choices=sim.PLANT_PRESETS, default="paper",
                    help="plant preset (default paper)")
    checks.add_once(parser, "--controller", default=None, metavar="MODULE:FACTORY",
                    help="also your own controller (see controller_from): MODULE is imported, FACTORY() "
                         "returns a controller with reset(seed) and act(obs, info), or a policy function")
    args = parser.parse_args(argv)
    if not 1 <= args.seeds <= MAX_DEMO_SEEDS:
        parser.error(f"--seeds must be in 1..{MAX_DEMO_SEEDS}, got {args.seeds}")
    plant = sim.plant_preset(args.plant)
    own = None
    if args.controller is not None and not args.controller.strip():
        parser.error(f"--controller takes MODULE:FACTORY (e.g. my_controllers:make), got {args.controller!r}")
    if args.controller:
        try:
            own = (args.controller, controller_from(args.controller, plant))
        except ValueError as error:
            parser.error(str(error))
    _demo(range(args.seeds), plant, own)
    sys.stdout.flush()
    return files.exit_status()


if __name__ == "__main__":
    sys.exit(main())
