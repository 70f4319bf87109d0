"""The optimum in task return from both sides: the best schedule and setpoints found, and a bound.

Every "return / best found" in this project divides by :func:`best_schedule_return`, the best chiller
schedule and setpoints this module finds on the simulator for each scenario seed (a lower bound on the
optimum: a controller that does what it found gets that return); :func:`return_upper_bound` is at least the
return of any controller on the same seed. Their ratio (best found / bound) says how well the optimum is
known. Read in this order:

1. Hand-over times: :func:`_schedule_dp`, a dynamic programme over when the chillers hand over under R(t),
   given each hand-over's cost; :func:`schedule_model` measures those costs under the PI setpoint law of
   ``baselines.ScheduledFeedback``.
2. Setpoints for a schedule: :func:`optimise_setpoints`, a dynamic programme over the loop and supply
   temperatures on the simulator's own kernel, replayed by :class:`ScheduledSetpoints`;
   :func:`setpoint_schedule_model`, the hand-over costs under those setpoints.
3. :func:`return_upper_bound`: what no controller can beat, each relaxed term named in its docstring.
4. :func:`best_schedule_return`: every candidate schedule (the DP's under three spacing rules and a repair,
   and the periodic family of ``baselines.scripted_swap_study``) run on the simulator with both setpoint
   laws; each seed's best.

The controllers that do not learn, and :func:`baselines.evaluate`, the one measure every controller and
agent is judged by, are in ``baselines.py``; this module only adds to them.
"""
from __future__ import annotations

import math
import time

import numpy as np

import baselines
import checks
import sim


# ---------------------------------------------------------------------------
# 1. Hand-over times: a dynamic programme over the chiller schedule under R(t)
# ---------------------------------------------------------------------------
def _balance_table(reward: sim.RewardConfig, size: int) -> np.ndarray:
    """B[a, b] = alpha_h h^lambda_h for on-times (a, b) of two chillers, (size, size): sim's balance term."""
    a, b = np.meshgrid(np.arange(size), np.arange(size), indexing="ij")
    return reward.alpha_h * sim.balance_entropy(np.stack([a, b], axis=-1)) ** reward.lambda_h


def _shift(x: np.ndarray, da: int, db: int) -> np.ndarray:
    """y[a, b] = x[a + da, b + db], -inf where that falls outside x."""
    y = np.full_like(x, -np.inf)
    n = x.shape[0]
    y[:n - da, :n - db] = x[da:, db:]
    return y


class _HandoverModes:
    """The rules of :func:`_schedule_dp` on its modes (w, d, p) (see there): when a start is allowed, how a
    mode moves on by one kept step, and the chain of forced keeps from a mode to the next one that may start.

    Args:
        start_lock, stop_lock: anti-recycle lockouts in steps.
        spacing: (K+1,) steps a hand-over of overlap k must precede the next start by, or None.
        kinds: K+1, the overlaps 0..K a hand-over may have.
        steps: T, the episode length.
    """

    def __init__(self, start_lock: int, stop_lock: int, spacing, kinds: int, steps: int):
        self.S, self.L, self.T, self.kinds = start_lock, max(stop_lock, 1), steps, kinds
        self.space = [0] * kinds if spacing is None else [int(s) for s in spacing]
        self.DC = max([self.S, self.L + kinds - 1] + self.space)   # d beyond which no rule depends on d or p

    def allowed(self, w, d, p) -> bool:
        return w >= self.S and d - max(p, 0) >= self.L and d >= (self.space[p] if p >= 0 else 0)

    def norm(self, w, d, p) -> tuple:
        S, DC = self.S, self.DC
        d = min(d, DC)
        w = S if d >= S else min(w, S)        # the idle chiller started before the running one
        if self.allowed(w, d, p) and d >= S:  # allowed from now on whatever follows: one mode
            return (S, DC, -1)
        return (w, d, p)

    def keep(self, m) -> tuple:
        """The mode after one more step of the running chiller alone."""
        return self.norm(m[0] + 1, m[1] + 1, m[2])

    def entry(self, m, k: int) -> tuple:
        """The alone mode after a hand-over of overlap k from mode m (roles swapped)."""
        return self.norm(m[1] + k, k, k)

    def first(self) -> tuple:
        """The decision mode of the episode's start (chiller 0 alone, long past its start)."""
        return self.chain(self.norm(self.S, self.DC, -1))[1]

    def chain(self, m) -> tuple:
        """(keep-steps from mode m to the first mode that may start, that mode); (T + 1, None) if never."""
        for n in range(self.T + 1):
            if self.allowed(*m):
                return n, m
            m = self.keep(m)
        return self.T + 1, None

    def decision_modes(self) -> tuple:
        """(modes, index, nxt, longest): the sorted modes that may start (those between a hand-over and the
        next allowed start are a chain of forced keeps, summed in one go, which keeps the DP fast under long
        spacings), their index, the index of each one's kept successor, and the longest run of forced
        keeps + 1."""
        modes, todo = [], [self.first()]
        while todo:
            m = todo.pop()
            if m is not None and m not in modes:
                modes.append(m)
                todo += [self.keep(m)] + [self.chain(self.entry(m, k))[1] for k in range(self.kinds)]
        modes.sort()
        index = {m: j for j, m in enumerate(modes)}
        nxt = [index[self.keep(m)] for m in modes]
        longest = max([self.chain(self.entry(m, k))[0] for m in modes for k in range(self.kinds)]
                      + [self.kinds]) + 1
        return modes, index, nxt, min(longest, self.T + 1)


def _balance_runs(reward: sim.RewardConfig, size: int, longest: int) -> tuple:
    """(B, cum_alone, cum_both): the balance table (:func:`_balance_table`) and its sums over runs of
    n = 0..longest steps, cum_alone[n][a, b] = sum_{i<n} B[a+i+1, b] (one chiller) and
    cum_both[n][a, b] = sum_{i<n} B[a+i+1, b+i+1] (both), -inf off the table."""
    B = _balance_table(reward, size)
    cum_alone, cum_both = [np.zeros((size, size))], [np.zeros((size, size))]
    for n in range(1, longest + 1):
        cum_alone.append(cum_alone[-1] + _shift(B, n, 0))
        cum_both.append(cum_both[-1] + _shift(B, n, n))
    return B, cum_alone, cum_both


def _schedule_dp(base_nb: np.ndarray, start_cost: np.ndarray, reward: sim.RewardConfig, start_lock: int,
                 stop_lock: int, spacing=None) -> tuple:
    """The hand-overs (start step, overlap) that maximise the modelled return of one episode.

    Args:
        base_nb: (T,) the non-balance reward per step of one chiller alone all episode.
        start_cost: (K+1, T): [k, u] the change of the episode's non-balance return when one hand-over
            with an overlap of k steps starts at step u (:func:`setpoint_schedule_model`, or the PI law's
            :func:`schedule_model`); each hand-over picks its k.
        start_lock, stop_lock: anti-recycle lockouts in steps (a start within them is never chosen).
        spacing: (K+1,) steps a hand-over of overlap k must precede the next hand-over's start by (None:
            no such rule): :func:`best_schedule_return` solves it with the rules of SCHEDULE_DP_RULES, one of
            which keeps every hand-over out of the previous one's transient, where costs do not add.

    Backward recursion over steps t = T-1 .. 0 on arrays indexed by the on-times (a, b) of the running and
    the idle chiller (a, b in 0..T+1; -inf where a step would leave the table), one array per mode:
        alone (w, d, p): w steps since the idle chiller last started (capped at start_lock), d steps since
            the running one started (capped), p the overlap of the last hand-over (-1: none that binds);
        overlap (k, i, w'): i of the k overlap steps done, w' the w after it.
        V_t = max( B[a+1, b] + base_t + V_{t+1}(next mode)[a+1, b],                      keep
                   start_cost[k, t] + k steps of both (B[a+i, b+i]) + V(swapped roles)  for each allowed k )
    where B is the balance term of sim's reward; a start is allowed outside both lockouts (w >= start_lock,
    the idle chiller off >= max(stop_lock, 1) steps) and at least spacing[p] steps after the last start.
    "Swapped" is the alone mode after the hand-over with the roles (a, b) exchanged (the array transposed).
    The forward pass from (t, a, b) = (0, 0, 0), chiller 0 alone, reads the decisions back.

    Returns (start steps, overlaps (one per start), modelled return).
    """
    start_cost = np.atleast_2d(start_cost)
    rules = _HandoverModes(start_lock, stop_lock, spacing, *start_cost.shape)
    modes, index, nxt, longest = rules.decision_modes()
    tables = _balance_runs(reward, rules.T + 2, longest)
    choice, value = _schedule_backward(base_nb, start_cost, rules, (modes, index, nxt, longest), tables)
    starts, overlaps = _schedule_forward(choice, rules, modes, index, nxt)
    return starts, overlaps, value


def _schedule_backward(base_nb, start_cost, rules: _HandoverModes, decision: tuple, tables: tuple) -> tuple:
    """The backward recursion of :func:`_schedule_dp`: (choice (T, modes, T+2, T+2) int8, the overlap started
    at (t, mode, a, b), -1 to keep; the modelled return from the episode's start).

    Fast path: V_t is held on on-times 0..t only (no chiller has run longer before step t), so a shift of the
    table is a slice of it and never leaves it; the values there are the full table's (the brute-force tests
    of :func:`_schedule_dp` check the schedules and values)."""
    modes, index, nxt, longest = decision
    B, cum_alone, cum_both = tables
    kinds, T = start_cost.shape
    base_sum = np.concatenate([[0.0], np.cumsum(base_nb)])
    # t -> [V_t per decision mode], (t+1, t+1) each
    history = {}
    value_at = lambda t, j, size: history[t][j] if t < T else np.zeros((size, size))

    def alone_run(t, m):
        """Value from step t in (non-decision or decision) mode m: its forced keeps, then the decision
        mode."""
        n, r = rules.chain(m)
        n = min(n, T - t)
        tail = (value_at(t + n, index[r], t + n + 1) if (t + n < T and r is not None)
                else np.zeros((t + n + 1,) * 2))
        return cum_alone[n][:t + 1, :t + 1] + (base_sum[t + n] - base_sum[t]) + tail[n:n + t + 1, :t + 1]

    choice = np.full((T, len(modes), T + 2, T + 2), -1, dtype=np.int8)
    for t in range(T - 1, -1, -1):
        m_ = t + 1
        # a hand-over's value depends on m only by its entry
        values, swaps = [], {}
        for j, m in enumerate(modes):
            best = B[1:m_ + 1, :m_] + base_nb[t] + value_at(t + 1, nxt[j], m_ + 1)[1:m_ + 1, :m_]
            pick = np.full((m_, m_), -1, dtype=np.int8)
            for k in range(kinds):
                done = min(k, T - t)                                   # overlap steps inside the episode
                key = (k, rules.entry(m, k))
                if key not in swaps:
                    after = alone_run(t + done, key[1]) if t + done < T else np.zeros((m_ + done,) * 2)
                    swaps[key] = (start_cost[k, t] + cum_both[done][:m_, :m_]
                                  + (base_sum[t + done] - base_sum[t])
                                  + after.T[done:done + m_, done:done + m_])   # roles swap after the overlap
                better = swaps[key] > best
                pick[better], best = k, np.where(better, swaps[key], best)
            choice[t, j, :m_, :m_] = pick
            values.append(best)
        history[t] = values
        history.pop(t + longest + 1, None)
    return choice, float(history[0][index[rules.first()]][0, 0])


def _schedule_forward(choice: np.ndarray, rules: _HandoverModes, modes: list, index: dict,
                      nxt: list) -> tuple:
    """The forward pass of :func:`_schedule_dp` from (t, a, b) = (0, 0, 0), chiller 0 alone: (starts,
    overlaps)."""
    T = rules.T
    mode, a, b, t, starts, overlaps = rules.first(), 0, 0, 0, [], []
    while t < T:
        k = int(choice[t, index[mode], a, b])
        if k < 0:
            a, t, mode = a + 1, t + 1, modes[nxt[index[mode]]]
            continue
        starts.append(t), overlaps.append(k)
        done = min(k, T - t)
        a, b, t = b + done, a + done, t + done                        # k steps of both, then the roles swap
        n, mode = rules.chain(rules.entry(mode, k))
        n = min(n, T - t)
        a, t = a + n, t + n                                           # the forced keeps to the next decision
    return starts, overlaps


def schedule_model(seeds, plant, scenario, reward, transient_f: float = 0.01) -> tuple:
    """The schedule DP's model of the non-balance reward under :class:`baselines.FeedbackPolicy`'s PI law, per
    seed (what :func:`best_schedule_return` used before it optimised the setpoints;
    :func:`setpoint_schedule_model` is the model under the supply DP's setpoints).

    Returns (base_nb (E, T): the power, on/off and temperature terms per step of one feedback-controlled
    chiller alone all episode; start_cost (E, K+1, T): [e, k, u] the change of the episode's sum of those
    terms when one hand-over (:func:`baselines.handover_schedules`) with an overlap of k steps starts at step
    u, k in 0..K = :func:`baselines.handover_overlap_steps`; transient (K+1,) steps: the longest time, over
    seeds and start steps, from a hand-over's start to the last step whose temperature or setpoint differs
    from the one-chiller run's by more than ``transient_f`` °F). Configs must be validated already.
    """
    seeds = checks.check_seeds("seeds", seeds)
    E, T, K = len(seeds), scenario.episode_steps, baselines.handover_overlap_steps(plant)
    tables = np.stack([baselines.handover_schedules([], T, 0)] + [baselines.handover_schedules([u], T, k)
                                                        for k in range(K + 1) for u in range(T)])
    runs = baselines.run_episodes(baselines.ScheduledFeedback(plant, np.repeat(tables, E, axis=0)),
                                  seeds * len(tables), plant, scenario, reward)
    nb = (runs["reward"] - runs["reward_balance"]).reshape(len(tables), E, T)
    cost = (nb[1:].sum(axis=2) - nb[0].sum(axis=1)[None, :]).reshape(K + 1, T, E).transpose(2, 0, 1)
    state = np.stack([runs["temperature_f"], runs["setpoints_f"].max(axis=-1)],
                     axis=-1).reshape(len(tables), E, T, 2)
    off = (np.abs(state[1:] - state[:1]) > transient_f).any(axis=-1).reshape(K + 1, T, E, T)   # [k, u, e, t]
    steps = np.arange(T)
    last = np.where(off, steps, -1).max(axis=(2, 3))                                        # [k, u]
    transient = np.maximum(last - steps[None, :] + 1, 0).max(axis=1)
    return nb[0], cost, transient


def schedule_model_return(starts, base_nb, start_cost, reward, overlap_steps) -> float:
    """The model's return of one episode's hand-overs (what :func:`_schedule_dp` maximises).

    ``start_cost`` (K+1, T) as :func:`schedule_model`'s (a (T,) row: k = overlap_steps for every start);
    ``overlap_steps``: an int or one per start."""
    ks = ([int(overlap_steps)] * len(starts) if np.ndim(overlap_steps) == 0
          else [int(k) for k in overlap_steps])
    cost = np.asarray(start_cost)
    schedule = baselines.handover_schedules(starts, len(base_nb), ks)
    on_time = np.cumsum(schedule, axis=0)
    balance = reward.alpha_h * sim.balance_entropy(on_time) ** reward.lambda_h
    pick = (lambda u, k: cost[u]) if cost.ndim == 1 else (lambda u, k: cost[k, u])
    return float(balance.sum() + base_nb.sum() + sum(pick(u, k) for u, k in zip(starts, ks)))


# ---------------------------------------------------------------------------
# 2. Setpoints optimised for a chiller schedule: a DP over the loop and supply temperatures
# ---------------------------------------------------------------------------
SUPPLY_DP_GRID_F = 0.5          # °F: the DP's loop and supply grids and its setpoint actions, for every
                                # candidate
SUPPLY_DP_FINE_GRID_F = 0.25    # °F: the same for each seed's best schedule, kept where it does better.
                                # Measured on the realistic plant's best schedules, seeds 10000-10004:
                                # 0.5 / 0.4 / 0.25 / 0.1 °F give 4621.2 / 4621.7 / 4622.1 / 4622.3
                                # (+0.3..+2.5 a seed from 0.5 to 0.1), in 1 / 1 / 1.8 / 18 times the time
LOOP_GRID_ABOVE_F = 4.0         # °F above setpoint_max_f where the loop grid ends (50 °F; warmer takes the
                                # edge's value)
SUPPLY_GRID_SPAN_F = (1.0, 2.0)  # °F below band_low_f and above constraint_high_f where the supply grid ends
                                 # (52..62 °F)
SETPOINT_SEARCH_F = (0.1, 0.01)  # °F: the closed loop tries setpoints 0.1 °F apart, then 0.01 °F apart around
                                 # the best
PRECOOL_WINDOW_STEPS = 9         # steps before a hand-over whose setpoints the start-cost model re-plans
                                 # (45 min): the loop is pre-cooled for a soft-load, longest at peak demand;
                                 # with 6 steps the modelled cost of a hand-over there was up to 1.2 off the
                                 # simulator's, with 9 up to 0.13 (realistic plant, seed 10004, one instant
                                 # hand-over at steps 20, 23, .., 38)
PLAN_CHUNK = 48                  # schedules planned at once (the value function holds (T+1) x 48 x 25 x 21
                                 # floats on SUPPLY_DP_GRID_F, 29 MB; four times that on the fine grid)


def _start_up_stages(enabled: np.ndarray, plant: sim.PlantConfig, n_desired: int) -> tuple:
    """(stage (B, T, n) int, starts (B, T) int) of schedules as run (B, T, n) bool: whole steps since each
    chiller started, capped at K (``sim.start_up_steps``; the index into ``sim.start_up_profile``, as
    ``sim.Plant.sequence`` counts them), and the starts in each step; the env starts with chillers 0..n_d-1
    on, long past their start."""
    B, T, n = enabled.shape
    K = sim.start_up_steps(plant)
    stage, starts = np.zeros((B, T, n), dtype=int), np.zeros((B, T), dtype=int)
    since, previous = np.full((B, n), K), np.broadcast_to(np.arange(n) < n_desired, (B, n))
    for t in range(T):
        started = enabled[:, t] & ~previous
        since = np.where(started, 0, np.minimum(since + 1, K))
        stage[:, t], starts[:, t], previous = since, started.sum(axis=1), enabled[:, t]
    return stage, starts


class _ScheduleModel:
    """B schedules' episodes as the setpoint DP sees them: per candidate b and step t, the scenario and what
    runs.

    The step is the simulator's own: a ``sim.Plant`` whose state is set to the grid (``loop_heat_balance``,
    ``coil_supply_f`` and sim's reward terms on broadcast arrays), so the model is the kernel's equations.

    Args:
        seeds: B scenario seeds; enabled: (B, T, n) bool, what runs (a lockout's held start included).
        plant, scenario, reward: validated configs.
    """

    def __init__(self, seeds, enabled, plant, scenario, reward):
        self.plant, self.reward = plant, reward
        draws = {s: baselines.scenario_steps(s, scenario, plant) for s in set(seeds)}
        self.demand = np.array([draws[s][0] for s in seeds])                   # (B, T) kW
        self.condenser = np.array([draws[s][1] for s in seeds])                # (B, T) °F
        self.enabled = np.asarray(enabled, dtype=bool)
        self.stage, starts = _start_up_stages(self.enabled, plant, reward.n_desired)
        self.startup_kw = starts * (plant.startup_energy_kwh * 3600.0 / plant.step_s)
        self.kernel = sim.Plant(1, True, plant, scenario, reward)

    def _at(self, x, idx, dims: int):
        return x[idx].reshape((len(idx),) + (1,) * dims)

    def step(self, idx, t: int, water, setpoint, dims: int) -> tuple:
        """(power kW with start-ups, next loop °F) of candidates ``idx`` at step t, from loop ``water`` at
        setpoint ``setpoint`` (every running chiller's); arrays broadcast against (len(idx),) + ``dims``
        axes."""
        k, n = self.kernel, self.plant.n_chillers
        demand = self._at(self.demand[:, t], idx, dims)
        k.now = sim.ScenarioStep(None, None, demand,
                                 sim.condenser_terms(self._at(self.condenser[:, t], idx, dims), self.plant),
                                 None)
        k.t_water = water
        seq = sim.Sequencing([self._at(self.enabled[:, t, i], idx, dims) for i in range(n)], None, None,
                             [self._at(self.stage[:, t, i], idx, dims) for i in range(n)], None, None)
        load, removed, chillers_kw, _ = k.loop_heat_balance(seq, [setpoint] * n)
        return (chillers_kw + self._at(self.startup_kw[:, t], idx, dims),
                water + (load - removed) * (1.0 / k.loop_kw_per_f))

    def supply(self, idx, t: int, next_water, supply, dims: int):
        """The supply temperature °F after step t (sim's first-order lag toward ``coil_supply_f``)."""
        target = self.kernel.coil_supply_f(next_water, self._at(self.demand[:, t], idx, dims))
        return target + (supply - target) * self.kernel.lag

    def terms(self, power_kw, temperature_f):
        """R(t)'s power and temperature terms (sim's definitions), elementwise."""
        n = self.plant.n_chillers
        terms = sim._reward_terms([False] * n, [0] * n, power_kw, temperature_f, self.reward, sim.ARRAY_OPS)
        return terms["power"], terms["temperature"]


class _SupplyGrid:
    """The DP's grids, ``grid_f`` °F apart: loop W from setpoint_min_f (no chiller cools below its setpoint)
    to setpoint_max_f + LOOP_GRID_ABOVE_F, supply S over the reward band widened by SUPPLY_GRID_SPAN_F, and
    the setpoint actions: the loop grid's points up to setpoint_max_f (a chiller within its capacity brings
    the loop to its setpoint in one step, so these actions land on the grid)."""

    def __init__(self, plant: sim.PlantConfig, reward: sim.RewardConfig, grid_f: float):
        h = self.h = grid_f
        top = plant.setpoint_max_f + LOOP_GRID_ABOVE_F
        self.W = plant.setpoint_min_f + h * np.arange(math.ceil((top - plant.setpoint_min_f) / h - 1e-9) + 1)
        low, high = (reward.band_low_f - SUPPLY_GRID_SPAN_F[0],
                     reward.constraint_high_f + SUPPLY_GRID_SPAN_F[1])
        self.S = low + h * np.arange(math.ceil((high - low) / h - 1e-9) + 1)
        self.actions = round((plant.setpoint_max_f - plant.setpoint_min_f) / h) + 1
        self.A = self.W[:self.actions]

    def locate(self, x, grid: np.ndarray) -> tuple:
        """(lower index, weight of the upper one) of x on ``grid`` for linear interpolation, clamped to its
        ends."""
        f = np.clip((x - grid[0]) / self.h, 0.0, len(grid) - 1 - 1e-9)
        i = f.astype(int)
        return i, f - i


def _supply_dp_step(V_next: np.ndarray, model: _ScheduleModel, idx, t: int, grid: _SupplyGrid) -> np.ndarray:
    """V_t (b, GW, GS) from V_{t+1} (b, GW, GS): the best power + temperature terms to go from each (loop,
    supply).

    Q(W', S) = temperature term of S' + V_{t+1}(W', S'), S' the supply after the step (linear in S on the
    grid); V_t(W, S) = max over actions of the power term + Q(W'(W, sp), S). Actions on the grid land on the
    grid (W' = sp); the two that need not are interpolated in W' (most cooling: a capacity-bound chiller
    leaves the loop above its setpoint; least cooling: above the loop's temperature without cooling, the
    setpoint leaves it below).
    """
    rows = np.arange(len(idx))
    power, W2 = model.step(idx, t, grid.W[None, :, None], grid.A[None, None, :], 2)      # (b, GW, GA)
    gain = model.terms(power, 0.5 * (model.reward.band_low_f + model.reward.band_high_f))[0]
    S2 = model.supply(idx, t, grid.W[None, :, None], grid.S[None, None, :], 2)          # (b, GW', GS)
    i, w = grid.locate(S2, grid.S)
    b, m = rows[:, None, None], np.arange(len(grid.W))[None, :, None]
    Q = model.terms(0.0, S2)[1] + V_next[b, m, i] * (1 - w) + V_next[b, m, i + 1] * w    # (b, GW', GS)
    on_grid = np.abs(W2 - grid.A) < 1e-9
    best = (np.where(on_grid, gain, -np.inf)[..., None] + Q[:, None, :grid.actions, :]).max(axis=2)
    for pick in (np.argmin(W2, axis=2), np.argmax(W2, axis=2)):
        w2, g2 = (np.take_along_axis(x, pick[..., None], 2)[..., 0] for x in (W2, gain))
        m, u = grid.locate(w2, grid.W)
        Q_w2 = Q[rows[:, None], m] * (1 - u)[..., None] + Q[rows[:, None], m + 1] * u[..., None]
        best = np.maximum(best, g2[..., None] + Q_w2)
    return best


def _supply_dp_values(model: _ScheduleModel, grid: _SupplyGrid, steps: int) -> np.ndarray:
    """V (T+1, B, GW, GS): the DP's value to go of every candidate of ``model`` (V_T = 0)."""
    idx = np.arange(len(model.demand))
    V = np.zeros((steps + 1, len(idx), len(grid.W), len(grid.S)))
    for t in range(steps - 1, -1, -1):
        V[t] = _supply_dp_step(V[t + 1], model, idx, t, grid)
    return V


def _bilinear(V: np.ndarray, W, S, grid: _SupplyGrid) -> np.ndarray:
    """V[b] (B, GW, GS) interpolated at (W[b, ...], S[b, ...]) °F, linearly in both."""
    m, u = grid.locate(W, grid.W)
    i, w = grid.locate(S, grid.S)
    b = np.arange(len(V)).reshape((-1,) + (1,) * (np.ndim(W) - 1))
    return ((V[b, m, i] * (1 - w) + V[b, m, i + 1] * w) * (1 - u)
            + (V[b, m + 1, i] * (1 - w) + V[b, m + 1, i + 1] * w) * u)


class _SupplyDPPolicy:
    """The DP's setpoints in closed loop on B schedules (a :class:`baselines.BatchController` for
    ``run_episodes``).

    Every step, from the env's loop and supply temperatures, the setpoint (every running chiller's) that
    maximises the step's exact power and temperature terms (the sim's kernel) plus the value to go V_{t+1}
    interpolated there, searched on SETPOINT_SEARCH_F. Records the setpoints and the states it saw.
    """

    def __init__(self, model: _ScheduleModel, schedules: np.ndarray, V: np.ndarray, grid: _SupplyGrid):
        self.model, self.schedules, self.V, self.grid = model, schedules, V, grid

    def reset_batch(self, num_envs: int):
        self.t = 0
        self.setpoints = np.zeros(self.schedules.shape[:2])
        self.states = np.zeros(self.schedules.shape[:2] + (2,))       # (loop, supply) °F at each step's start

    def _score(self, t, W, S, setpoints):
        power, W2 = self.model.step(np.arange(len(W)), t, W[:, None], setpoints, 1)
        S2 = self.model.supply(np.arange(len(W)), t, W2, S[:, None], 1)
        gain, temperature = self.model.terms(power, S2)
        return gain + temperature + _bilinear(self.V[t + 1], W2, S2, self.grid)

    def act_batch(self, obs, info) -> np.ndarray:
        p, t = self.model.plant, self.t
        W, S = (np.asarray(info[key], dtype=float) for key in ("chilled_water_f", "temperature_f"))
        self.states[:, t, 0], self.states[:, t, 1] = W, S
        coarse, fine = SETPOINT_SEARCH_F
        grid = np.linspace(p.setpoint_min_f, p.setpoint_max_f,
                           round((p.setpoint_max_f - p.setpoint_min_f) / coarse) + 1)[None, :]
        best = grid[0, np.argmax(self._score(t, W, S, grid), axis=1)]
        near = np.clip(best[:, None] + fine * np.arange(-round(coarse / fine), round(coarse / fine) + 1),
                       p.setpoint_min_f, p.setpoint_max_f)
        setpoint = near[np.arange(len(W)), np.argmax(self._score(t, W, S, near), axis=1)]
        self.setpoints[:, t] = setpoint
        self.t += 1
        return sim.encode_action(self.schedules[:, t], np.repeat(setpoint[:, None], p.n_chillers, axis=1), p)


class ScheduledSetpoints:
    """Replays chiller schedules and setpoints: the plans :func:`best_schedule_return` returns, for
    ``evaluate``.

    Args:
        plant: the env's PlantConfig.
        schedules: (T, n) bool, the chillers asked to run in step t, for one env (:meth:`act`) or every
            building alike, or (B, T, n) for B buildings (:meth:`act_batch`).
        setpoints_f: (T,) or (B, T) °F (the shape of ``schedules`` but its last axis), every running chiller's
            setpoint in step t.
    """

    def __init__(self, plant: sim.PlantConfig, schedules, setpoints_f):
        self.plant = plant
        self.schedules, self.setpoints_f = (np.asarray(schedules, dtype=bool),
                                            np.asarray(setpoints_f, dtype=float))
        if (self.schedules.ndim not in (2, 3) or self.schedules.shape[:-1] != self.setpoints_f.shape
                or self.schedules.shape[-1] != plant.n_chillers):
            raise ValueError(f"schedules (T, {plant.n_chillers}) or (B, T, {plant.n_chillers}) and "
                             f"setpoints_f (T,) or (B, T) must match, got {self.schedules.shape} and "
                             f"{self.setpoints_f.shape}")

    def reset(self, seed=None):
        self.t = 0

    def reset_batch(self, num_envs: int):
        self.t, self.num_envs = 0, int(num_envs)

    def _action(self) -> np.ndarray:
        t, n = self.t, self.plant.n_chillers
        self.t += 1
        setpoints = np.repeat(self.setpoints_f[..., t, None], n, axis=-1)
        return sim.encode_action(self.schedules[..., t, :], setpoints, self.plant)

    def act(self, obs, info) -> np.ndarray:
        if self.schedules.ndim != 2:
            raise ValueError("act needs one schedule (T, n); use act_batch for (B, T, n)")
        return self._action()

    def act_batch(self, obs, info) -> np.ndarray:
        return np.broadcast_to(self._action(), (self.num_envs, 2 * self.plant.n_chillers)).copy()


def optimise_setpoints(seeds, schedules, plant, scenario, reward, enabled=None, keep_values: bool = False,
                       grid_f: float = SUPPLY_DP_GRID_F) -> dict:
    """Setpoints optimised for each (seed, schedule) by the supply DP, run in closed loop on the simulator.

    Args:
        seeds: B scenario seeds; schedules: (B, T, n) bool, the chillers asked to run.
        plant, scenario, reward: validated configs.
        enabled: (B, T, n) bool, what runs (differs from ``schedules`` where a lockout holds a start; None:
            the same).
        keep_values: also return the value functions (one chunk of at most PLAN_CHUNK schedules only).
        grid_f: °F, the DP's grid (:class:`_SupplyGrid`).
    Returns a dict: traces (``run_episodes``'), setpoints_f (B, T) °F, states (B, T, 2) the (loop, supply) °F
    at each step's start, and values (T+1, B, GW, GS) and grid with ``keep_values``.
    """
    seeds, schedules = checks.check_seeds("seeds", seeds), np.asarray(schedules, dtype=bool)
    enabled = schedules if enabled is None else np.asarray(enabled, dtype=bool)
    grid, parts = _SupplyGrid(plant, reward, grid_f), []
    if keep_values and len(seeds) > PLAN_CHUNK:
        raise ValueError(f"keep_values needs at most {PLAN_CHUNK} schedules, got {len(seeds)}")
    for c in range(0, len(seeds), PLAN_CHUNK):
        rows = slice(c, c + PLAN_CHUNK)
        model = _ScheduleModel(seeds[rows], enabled[rows], plant, scenario, reward)
        V = _supply_dp_values(model, grid, scenario.episode_steps)
        policy = _SupplyDPPolicy(model, schedules[rows], V, grid)
        parts.append((baselines.run_episodes(policy, seeds[rows], plant, scenario, reward), policy.setpoints,
                      policy.states))
    out = {"traces": {key: np.concatenate([part[0][key] for part in parts]) for key in parts[0][0]},
           "setpoints_f": np.concatenate([part[1] for part in parts]),
           "states": np.concatenate([part[2] for part in parts])}
    if keep_values:
        out.update(values=V, grid=grid)
    return out


def _model_signature(model: _ScheduleModel) -> np.ndarray:
    """(B, T, n): what the setpoint DP's step depends on in the schedule, with the chillers' identities
    dropped (they are alike): each chiller's start-up stage where it runs, -1 where it is off, sorted per
    step."""
    return np.sort(np.where(model.enabled, model.stage, -1), axis=2)


def _windowed_value_changes(model: _ScheduleModel, V: np.ndarray, grid: _SupplyGrid, states: np.ndarray,
                            begins, ends) -> np.ndarray:
    """(C,) the change of the DP's value from step begins[c] on when candidate c's schedule replaces the
    base's.

    Candidate c differs from the base in steps < ends[c] only, so its value function equals the base's V from
    step ends[c] on; the DP is rerun back to begins[c] from there, and both value functions are read at the
    base run's state there (``states`` (T, 2), its (loop, supply) °F): the base's setpoints are assumed
    unchanged before begins[c]. All windows are run together, step by step."""
    T, C = V.shape[0] - 1, len(begins)
    values, change = np.zeros((C,) + V.shape[1:]), np.zeros(C)
    for t in range(T - 1, -1, -1):
        values[ends == t + 1] = V[t + 1]
        active = np.flatnonzero((begins <= t) & (t < ends))
        if len(active):
            values[active] = _supply_dp_step(values[active], model, active, t, grid)
        done = np.flatnonzero(begins == t)
        if len(done):
            W, S = np.full(len(done), states[t, 0]), np.full(len(done), states[t, 1])
            change[done] = (_bilinear(values[done], W, S, grid)
                            - _bilinear(np.repeat(V[t][None], len(done), 0), W, S, grid))
    return change


def setpoint_schedule_model(seed, plant, scenario, reward) -> dict:
    """The hand-over model of :func:`_schedule_dp` for one scenario seed, under setpoints optimised by the
    supply DP.

    The base is the schedule that never swaps (chiller 0 alone), planned by :func:`optimise_setpoints` and run
    on the simulator: base_nb is its power, on/off and temperature terms per step. A hand-over (u, k)
    (:func:`baselines.handover_schedules`) changes the DP's step only in steps u .. ends - 1 (the overlap and
    the new chiller's start-up); its setpoints are re-planned from PRECOOL_WINDOW_STEPS before u (the
    pre-cooling of the loop for the soft-load) by :func:`_windowed_value_changes`, and start_cost[k, u] is
    that change of the power and temperature terms plus the overlap's on/off terms. Costs add as long as
    hand-overs are ``extent + PRECOOL_WINDOW_STEPS`` steps apart (their windows do not overlap).

    Args:
        seed: the scenario seed; plant, scenario, reward: validated configs (two chillers, n_d = 1).
    Returns a dict: base_nb (T,), start_cost (K+1, T) for k = 0..K = :func:`baselines.handover_overlap_steps`,
    extent (K+1,) the most steps from u to the end of a hand-over's change, never_swap
    (:func:`optimise_setpoints`'s result for the base, with its value function).
    """
    T, K, n_d = scenario.episode_steps, baselines.handover_overlap_steps(plant), reward.n_desired
    base = baselines.handover_schedules([], T, 0)[None]
    never = optimise_setpoints([seed], base, plant, scenario, reward, keep_values=True)
    cases = [(u, k) for k in range(K + 1) for u in range(T)]
    tables = np.stack([baselines.handover_schedules([u], T, k) for u, k in cases])
    model = _ScheduleModel([seed] * len(cases), tables, plant, scenario, reward)
    base_model = _ScheduleModel([seed], base, plant, scenario, reward)
    differs = (_model_signature(model) != _model_signature(base_model)).any(axis=2)
    differs |= model.startup_kw != base_model.startup_kw
    starts = np.array([u for u, _ in cases])
    ends = T - np.argmax(differs[:, ::-1], axis=1)                     # one past the last step that differs
    begins = np.maximum(starts - PRECOOL_WINDOW_STEPS, 0)
    change = _windowed_value_changes(model, never["values"][:, 0], never["grid"], never["states"][0], begins,
                                     ends)
    onoff = -reward.alpha_o * (tables.sum(axis=2) != n_d).sum(axis=1)
    traces = never["traces"]
    return {"base_nb": (traces["reward"] - traces["reward_balance"])[0],
            "start_cost": (change + onoff).reshape(K + 1, T),
            "extent": (ends - starts).reshape(K + 1, T).max(axis=1), "never_swap": never}


# ---------------------------------------------------------------------------
# 3. An upper bound on the return of any controller
# ---------------------------------------------------------------------------
# °F: the setpoint sub-intervals on which compressor_floor_kw bounds the compressor's power
FLOOR_GRID_F = 0.01


def _quadratic_min_on(a, b, c, low, high):
    """Elementwise least value of a + b x + c x² over low <= x <= high: one of the ends, or the vertex if it
    is inside and the parabola opens upward (the array form of ``sim._quadratic_min``)."""
    ends = np.minimum(a + (b + c * low) * low, a + (b + c * high) * high)
    up = c > 0.0
    vertex = -b / (2.0 * np.where(up, c, 1.0))
    inside = up & (vertex > low) & (vertex < high)
    return np.where(inside, np.minimum(ends, a - b * b / (4.0 * np.where(up, c, 1.0))), ends)


def compressor_floor_kw(condenser_f, plant: sim.PlantConfig) -> np.ndarray:
    """A lower bound on the power of a running compressor at any setpoint, kW, per condenser temperature.

    A running compressor draws P_full EIRFPLR(PLR) (``sim.compressor_power_kw``) with P_full = Q_avail
    EIRFT / COP_ref, Q_avail = Q_ref CAPFT, and PLR = max(Q / r, Q_min) / Q_avail: at least Q_min / Q_avail
    (below the minimum unloading duty Q_min it false-loads), at most max(1, Q_min / Q_avail) (its cooling Q
    is within the share r of the step it runs at its available capacity). On each FLOOR_GRID_F-wide
    sub-interval of the setpoint range (38..46 °F) the three factors are bounded exactly (each is a
    quadratic in the leaving-water temperature at a fixed condenser temperature, and all are positive there:
    ``sim.check_curves``): CAPFT by its least and greatest value, EIRFT by its least, EIRFPLR by its least
    over the PLR range those allow; their product bounds P_full EIRFPLR on the sub-interval from below,
    and the least over the sub-intervals bounds it on the whole range.

    Args:
        condenser_f: entering condenser water, °F, any shape.
        plant: the PlantConfig (curves, Q_ref, COP_ref, Q_min, setpoint range).
    Returns:
        kW, the shape of ``condenser_f``.
    """
    y = sim._f_to_c(np.asarray(condenser_f, dtype=float))[..., None]
    edges = np.append(np.arange(plant.setpoint_min_f, plant.setpoint_max_f, FLOOR_GRID_F),
                      plant.setpoint_max_f)
    low, high = sim._f_to_c(edges[:-1]), sim._f_to_c(edges[1:])
    cap, eir, q_ref = plant.capft, plant.eirft, plant.rated_capacity_kw
    zero = 0.0 * y
    cap_abc = (q_ref * (cap[0] + (cap[3] + cap[4] * y) * y), q_ref * (cap[1] + cap[5] * y),
               q_ref * cap[2] + zero)
    least_capacity = _quadratic_min_on(*cap_abc, low, high)
    most_capacity = -_quadratic_min_on(*(-x for x in cap_abc), low, high)
    least_eir = _quadratic_min_on(eir[0] + (eir[3] + eir[4] * y) * y, eir[1] + eir[5] * y, eir[2] + zero, low,
                                  high) / plant.rated_cop
    plr_low = plant.min_unloading_kw / most_capacity
    plr_high = np.maximum(1.0, plant.min_unloading_kw / least_capacity)
    least_plr = _quadratic_min_on(*(c + 0.0 * plr_low for c in plant.eirfplr), plr_low, plr_high)
    return (least_capacity * least_eir * least_plr).min(axis=-1)


def _step_reward_bound(running: np.ndarray, shares: np.ndarray, starts, floor_kw, plant: sim.PlantConfig,
                       reward: sim.RewardConfig) -> np.ndarray:
    """-alpha_o 1(n_e != n_d) + an upper bound on alpha_p p^lambda_p for one step, from what runs,
    elementwise.

    Args:
        running: (..., n) bool, chiller i runs in the step.
        shares: (..., n), the share of the step each one's compressor runs (``sim.start_up_profile``'s second
            list).
        starts: (...), chillers started at the step's beginning (each adds its start-up energy over the step).
        floor_kw: (...), :func:`compressor_floor_kw` at the step's condenser temperature.
    The power is at least sum_i running_i (P_aux + r_i floor) + E_start * starts / dt, and
    p = (w / 1000 + 1)^-1 falls as w grows, so the power term at that power bounds the step's power term from
    above (sim's terms).
    """
    running = np.asarray(running, dtype=bool)
    power = np.sum(running * (plant.aux_kw_per_chiller + shares * np.asarray(floor_kw)[..., None]), axis=-1)
    power = power + np.asarray(starts) * (plant.startup_energy_kwh * 3600.0 / plant.step_s)
    n = running.shape[-1]
    terms = sim._reward_terms([running[..., i] for i in range(n)], [0] * n, power, reward.band_low_f, reward,
                              sim.ARRAY_OPS)
    return terms["onoff"] + terms["power"]


def _bound_transitions(P: int) -> list:
    """For each request pattern (q0, q1) of two chillers: (q0, q1, next stage of chiller 0 and of chiller 1
    per current stage (P + 2,), starts (P + 2, P + 2)). Stages 0..P: on, with that index into the start-up
    profile in the last step (P: past the pre-start); P + 1: off."""
    off = P + 1
    stages = np.arange(P + 2)
    after = lambda q: np.where(stages == off, 0, np.minimum(stages + 1, P)) if q else np.full(P + 2, off)
    return [(q0, q1, after(q0), after(q1), q0 * (stages[:, None] == off) + q1 * (stages[None, :] == off))
            for q0 in (0, 1) for q1 in (0, 1)]


def _upper_bound_one(seed, plant: sim.PlantConfig, scenario: sim.ScenarioConfig,
                     reward: sim.RewardConfig) -> float:
    """The bound of :func:`return_upper_bound` for one scenario seed: the dynamic programme over request
    patterns."""
    T = scenario.episode_steps
    share = np.asarray(sim.start_up_profile(plant)[1], dtype=float)
    # profile index from which the compressor runs whole steps
    P = int(np.argmax(share >= 1.0))
    off = P + 1
    floor = compressor_floor_kw(baselines.scenario_steps(seed, scenario, plant)[1], plant)
    balance = _balance_table(reward, T + 2)
    moves, steps = _bound_transitions(P), []
    for q0, q1, next0, next1, starts in moves:        # each pattern's on/off and power terms, (T, P+2, P+2)
        running = np.broadcast_to(np.array([q0, q1], dtype=bool), (T,) + starts.shape + (2,))
        shares = np.stack(np.broadcast_arrays(share[np.minimum(next0, P)][:, None],
                                              share[np.minimum(next1, P)][None, :]), axis=-1)
        steps.append(_step_reward_bound(running, shares, starts, floor[:, None, None], plant, reward))
    V = np.zeros((off + 1, off + 1, T + 1, T + 1))   # V_T[stage 0, stage 1, on-time a, on-time b]
    for t in range(T - 1, -1, -1):
        size = t + 1                                  # on-times before step t are at most t
        best = None
        for (q0, q1, next0, next1, _), step in zip(moves, steps):
            value = (V[next0[:, None], next1[None, :], q0:q0 + size, q1:q1 + size]
                     + balance[q0:q0 + size, q1:q1 + size] + step[t, :, :, None, None])
            best = value if best is None else np.maximum(best, value)
        V = best
    start = [P if i < reward.n_desired else off for i in range(2)]   # the env's start: chillers 0..n_d-1 on
    return float(V[start[0], start[1], 0, 0])


def return_upper_bound(seeds, plant=None, scenario=None, reward=None) -> dict:
    """An upper bound on the task return R = sum_t R(t) (paper §3.2) of any controller, per scenario seed.

    An exact dynamic programme over which chillers run at each step (none, chiller 0, chiller 1, both) on
    their cumulative on-times, from the env's starting state (chillers 0..n_d-1 on, long past their start,
    zero on-time), with each term of R(t) taken exactly or bounded from above:

    * balance alpha_h h^lambda_h: exact (``sim.balance_entropy`` of the on-times, which the DP carries);
    * on/off -alpha_o 1(n_e != n_d): exact (n_e is the pattern's count);
    * power alpha_p p^lambda_p, p = (w / 1000 + 1)^-1: bounded from above by the power term of a lower bound
      on the step's power w (p falls as w grows): P_aux for each running chiller, plus for each running
      compressor its false-load floor (:func:`compressor_floor_kw`: the least P_full EIRFPLR(Q_min / Q_avail)
      over the setpoint range at the step's condenser temperature) times the share of the step it runs
      (below 1 only in the step of a start on a plant with a pre-start; the DP carries each chiller's place
      on ``sim.start_up_profile``), plus startup_energy_kwh per start, spread over the step as the sim does;
    * temperature -alpha_c c^lambda_c: at most 0.

    Relaxed: the anti-recycle lockouts (every pattern is allowed at every step, so held starts are covered),
    the soft-load and the pre-start's missing capacity, and all of the loop's and the air's physics (cooling,
    capacity, setpoints). Why it holds for every controller: whatever it does, the chillers that ran in its
    episode are one sequence of patterns the DP considers; along that sequence its balance and on/off terms
    equal the DP's, its power at each step is at least the DP's lower bound (so its power term is at most
    the DP's), and its temperature term is at most 0; the DP maximises over all sequences.

    Args:
        seeds: scenario seeds (one episode each).
        plant, scenario, reward: the task (None: defaults). Two chillers only.
    Returns a dict: returns (per seed), task_return (their mean), seconds (wall time).
    """
    started = time.perf_counter()
    plant, scenario, reward = sim.validate_configs((plant, scenario, reward))
    if plant.n_chillers != 2:
        raise ValueError(f"return_upper_bound needs PlantConfig.n_chillers = 2, got {plant.n_chillers}")
    returns = [_upper_bound_one(seed, plant, scenario, reward)
               for seed in checks.check_seeds("seeds", seeds)]
    return {"returns": returns, "task_return": float(np.mean(returns)),
            "seconds": time.perf_counter() - started}


# ---------------------------------------------------------------------------
# 4. The return reference: the best chiller schedule and setpoints found, on the simulator
# ---------------------------------------------------------------------------
# the spacing rules the schedule DP is solved with (_dp_spacing)
SCHEDULE_DP_RULES = ("dp", "dp-near", "dp-close")


def best_schedule_return(seeds, plant=None, scenario=None, reward=None) -> dict:
    """The best chiller schedule and setpoints for the task reward R(t), evaluated on the simulator: the
    return reference.

    What it optimises: which chiller runs at each step and every step's setpoint, for a plant of two chillers
    and n_d = 1 (paper §5.2). A schedule is a list of hand-overs (u, k): the idle chiller is asked to start at
    u, both run for k steps, k in 0..K = :func:`baselines.handover_overlap_steps` (K = 0 on the paper plant;
    on a soft-loading plant k = 0 is an instant hand-over, the new chiller pre-starting and soft-loading
    alone), then it runs alone. The periodic schedules of :func:`baselines.scripted_swap_study` of every
    overlap are such lists.

    1. Setpoints for a given schedule (:func:`optimise_setpoints`): a dynamic programme over the loop and the
       supply temperatures, the two states through which a setpoint acts on R(t), maximising its power and
       temperature terms (the sim's kernel on a SUPPLY_DP_GRID_F grid), run in closed loop on the exact model.
       Unlike :class:`baselines.FeedbackPolicy`'s PI law it never saturates at 38 °F when a chiller is
       capacity-bound (a colder setpoint only lowers CAPFT there), stores cold in the loop ahead of peak
       demand and pre-cools it ahead of a soft-load, and keeps the supply at the top of the reward band
       (57 °F) otherwise.
    2. Hand-over times under those setpoints: the dynamic programme :func:`_schedule_dp` on the model of
       :func:`setpoint_schedule_model` (the never-swap run, plus each hand-over's measured cost), solved with
       three spacing rules: "dp" (hand-overs PRECOOL_WINDOW_STEPS past the last start-up, where the model's
       costs add and match the simulator), "dp-near" (one step past it) and "dp-close" (only the lockouts;
       near peak demand close hand-overs drain the loop's stored cold faster than one chiller restores it,
       which the additive model does not see, so these can be far worse on the simulator), and "dp-repaired"
       ("dp-close" re-solved with starts penalised where its run drained the loop,
       :func:`_repaired_schedules`).
    3. Candidates: the four DP schedules and the periodic family, each run on the simulator with the PI law
       (the previous reference) and with the DP's setpoints; the DP plans a periodic schedule only if an upper
       bound on its return (:func:`_schedule_bounds`: balance and on/off exact, power bounded by the
       compressor's floor) beats the seed's best so far, so the skipped ones cannot be the best. Each seed's
       best schedule is planned once more on the finer SUPPLY_DP_FINE_GRID_F grid. Each seed's best run on the
       simulator is the reference: every number returned is the simulator's for the returned schedule and
       setpoints. Not searched: no chiller or both outside a hand-over's overlap, different setpoints for two
       running chillers, and schedules that neither a DP rule nor the periodic family gives (no single move of
       a hand-over by a step, deletion, or one added mid-gap, with its setpoints re-planned, did better on
       seeds 10000-10004 of the realistic plant, alpha_h = 30 and 0.5).

    Args:
        seeds: scenario seeds (one episode each).
        plant, scenario, reward: the task (None: defaults). Requires n_chillers = 2 and n_desired = 1.

    Returns a dict (per seed: lists in the order of ``seeds``):
        task_return: the mean over seeds of the best return found; returns: per seed.
        kinds: per seed "dp", "dp-near", "dp-close", "dp-repaired" or "periodic"; setpoint_laws: per seed
            "dp" (the supply DP's setpoints) or "pi" (FeedbackPolicy's law); starts, overlaps: per seed, the
            hand-over start steps and their overlaps (steps); swap_times_min: the starts in minutes;
            setpoints_f: per seed, T setpoints °F (every running chiller's): ``ScheduledSetpoints(plant,
            handover_schedules(starts, T, overlaps), setpoints_f)`` replays the episode exactly.
        model_returns: per seed, the schedule DP's modelled return of the chosen schedule (None if periodic).
        dp_return, dp_model_error: the spaced DP ("dp") alone with the DP's setpoints: simulator mean, and
            max over seeds of |model - simulator|; dp_near_return, dp_close_return, dp_repaired_return: the
            same means for the other rules; dp_starts: the spaced DP's mean number of hand-overs.
        never_swap_return: mean over seeds of the best return found for the schedule that never swaps
            (chiller 0 alone, its setpoints optimised alike): best / never swapping is the value of swapping.
        transient_steps: per overlap k, the spacing "dp" uses (the longest change of a hand-over + the
            window).
        chiller_starts and the other :data:`STUDY_METRICS` (means over seeds of the chosen episodes).
        held_steps: steps (not cells) at which a lockout held a start of the chosen schedules.
        planned: the candidate episodes whose setpoints the DP planned on SUPPLY_DP_GRID_F (of len(seeds) x
            candidates; each seed's best is planned on SUPPLY_DP_FINE_GRID_F besides).
        seconds: wall time.
    """
    started = time.perf_counter()
    plant, scenario, reward = sim.validate_configs((plant, scenario, reward))
    if plant.n_chillers != 2 or reward.n_desired != 1:
        raise ValueError("best_schedule_return needs PlantConfig.n_chillers = 2 and "
                         f"RewardConfig.n_desired = 1, got {plant.n_chillers} and {reward.n_desired}")
    seeds = checks.check_seeds("seeds", seeds)
    E, T = len(seeds), scenario.episode_steps
    locks = (sim._steps_to_cover(plant.min_start_to_start_s, plant.step_s),
             sim._steps_to_cover(plant.min_stop_to_start_s, plant.step_s))
    models = [setpoint_schedule_model(s, plant, scenario, reward) for s in seeds]
    candidates, made = _schedule_candidates(seeds, models, reward, locks, scenario, plant)
    names = list(candidates)
    schedules = np.stack([baselines.handover_schedules(s, T, ks)
                          for n in names for s, ks, _ in candidates[n]])
    pi, pi_setpoints, planned, fine = _candidate_runs(seeds, names, schedules, models, made, plant, scenario,
                                                      reward)
    out = _best_of_runs(seeds, names, candidates, schedules, pi, pi_setpoints, (planned, fine), plant, reward)
    dp_values = {n: np.array([planned[names.index(n) * E + e][0] for e in range(E)])
                 for n in SCHEDULE_DP_RULES + ("dp-repaired",)}
    model_dp = np.array([v for _, _, v in candidates["dp"]])
    out.update(dp_return=float(dp_values["dp"].mean()),
               dp_model_error=float(np.abs(model_dp - dp_values["dp"]).max()),
               dp_near_return=float(dp_values["dp-near"].mean()),
               dp_close_return=float(dp_values["dp-close"].mean()),
               dp_repaired_return=float(dp_values["dp-repaired"].mean()),
               dp_starts=float(np.mean([len(s) for s, _, _ in candidates["dp"]])),
               transient_steps=(np.max([m["extent"] for m in models], axis=0)
                                + PRECOOL_WINDOW_STEPS).tolist(),
               planned=len(planned), seconds=time.perf_counter() - started)
    return out


class _RecordSetpoints:
    """A :class:`baselines.FeedbackPolicy`'s batched actions, recording its commanded setpoint (°F) at every
    step, so that :class:`ScheduledSetpoints` can replay them action for action."""

    def __init__(self, controller: baselines.FeedbackPolicy, steps: int):
        self.controller, self.steps = controller, steps

    def reset_batch(self, num_envs: int):
        self.controller.reset_batch(num_envs)
        self.t, self.setpoints = 0, np.zeros((num_envs, self.steps))

    def act_batch(self, obs, info) -> np.ndarray:
        action = self.controller.act_batch(obs, info)
        self.setpoints[:, self.t] = self.controller.setpoint_f
        self.t += 1
        return action


def _schedule_bounds(seeds, enabled: np.ndarray, plant, scenario, reward) -> np.ndarray:
    """(B,) an upper bound on the return of each schedule as run (B, T, n) bool, whatever the setpoints: the
    balance and on/off terms exact, the power term bounded as in :func:`return_upper_bound`, temperature
    <= 0."""
    stage, starts = _start_up_stages(enabled, plant, reward.n_desired)
    share = np.asarray(sim.start_up_profile(plant)[1], dtype=float)[stage]
    floors = {s: compressor_floor_kw(baselines.scenario_steps(s, scenario, plant)[1], plant)
              for s in set(seeds)}
    floor = np.array([floors[s] for s in seeds])
    steps = _step_reward_bound(enabled, share, starts, floor, plant, reward)
    balance = reward.alpha_h * sim.balance_entropy(np.cumsum(enabled, axis=1)) ** reward.lambda_h
    return (steps + balance).sum(axis=1)


def _dp_spacing(rule: str, model: dict):
    """The schedule DP's spacing (K+1,) for a rule of SCHEDULE_DP_RULES on one seed's
    setpoint_schedule_model."""
    if rule == "dp":
        return model["extent"] + PRECOOL_WINDOW_STEPS     # windows apart: the model's costs add
    if rule == "dp-near":
        return model["extent"] + 1                        # one step past the last hand-over's start-up
    return None                                           # "dp-close": any spacing the lockouts allow


def _schedule_candidates(seeds, models: list, reward, locks: tuple, scenario, plant) -> tuple:
    """(name -> per seed (starts, overlaps, model value or None), runs already made): the schedule DP with
    each spacing rule on each seed's :func:`setpoint_schedule_model`, the "dp-repaired" rule
    (:func:`_repaired_schedules`, whose runs of "dp-close" and "dp-repaired" are returned), and the periodic
    family of every overlap (as scripted_swap_study's)."""
    T, K = scenario.episode_steps, baselines.handover_overlap_steps(plant)
    candidates = {name: [_schedule_dp(m["base_nb"], m["start_cost"], reward, *locks,
                                      spacing=_dp_spacing(name, m))
                         for m in models] for name in SCHEDULE_DP_RULES}
    candidates["dp-repaired"], runs = _repaired_schedules(seeds, models, candidates["dp-close"], locks, plant,
                                                          scenario, reward)
    for k in range(K + 1):
        for period in baselines.SWAP_PERIODS:
            if period > k or period >= T:
                starts = list(range(period - k, T, period)) if period < T else []
                candidates[("periodic", k, period)] = [(starts, [k] * len(starts), None)] * len(models)
    return candidates, runs


REPAIR_TERM = 0.5      # a step whose temperature term is below -0.5 marks where close hand-overs
                       # drained the loop
REPAIR_PENALTY = 2.0   # the return a start there is charged in the first repair round, doubled every round
REPAIR_ROUNDS = 5      # rounds at most (penalties 2 .. 32). Seeds 10000-10019 of the realistic plant:
                       # alpha_h = 30, 9 seeds re-solved in up to 4 rounds, the 8 where "dp-close" ran
                       # 1584..4477 to 4588..4622; alpha_h = 10, 6 seeds in up to 5 rounds,
                       # from -162..1175 to 1769..1788


def _repaired_schedules(seeds, models: list, close: list, locks: tuple, plant, scenario, reward) -> tuple:
    """The "dp-repaired" rule: each seed's "dp-close" schedule, re-solved where its run drained the loop.

    Where the closed-loop run of a seed's "dp-close" schedule (the supply DP's setpoints) has steps whose
    temperature term is below -REPAIR_TERM, the additive model was wrong there: close hand-overs at peak
    demand drain the loop's stored cold faster than one chiller restores it. Every start in those steps and
    the PRECOOL_WINDOW_STEPS before them is charged REPAIR_PENALTY, doubled each round, and the schedule DP
    solved again, until a run has no such step or REPAIR_ROUNDS have passed; the best of the re-solved runs
    on the simulator is the seed's "dp-repaired" schedule ("dp-close"'s where nothing failed).
    Returns (plans per seed (starts, overlaps, the unpenalised model's return), runs {(rule, seed index):
    (return, traces row, setpoints)} of "dp-close" and "dp-repaired")."""
    E, T = len(seeds), scenario.episode_steps
    region, runs, best = np.zeros((E, T), dtype=bool), {}, {}
    current, todo = dict(enumerate(close)), list(range(E))
    for round_ in range(REPAIR_ROUNDS + 1):
        if not todo:
            break
        tables = np.stack([baselines.handover_schedules(current[e][0], T, current[e][1]) for e in todo])
        plan = optimise_setpoints([seeds[e] for e in todo], tables, plant, scenario, reward)
        following = []
        for j, e in enumerate(todo):
            run = (float(plan["traces"]["reward"][j].sum()), {k: v[j] for k, v in plan["traces"].items()},
                   plan["setpoints_f"][j])
            if round_ == 0:
                runs[("dp-close", e)] = run
            elif e not in best or run[0] > best[e][1][0]:
                best[e] = (current[e], run)
            failed = np.flatnonzero(run[1]["reward_temperature"] < -REPAIR_TERM)
            if len(failed) and round_ < REPAIR_ROUNDS:
                for t in failed:
                    region[e, max(t - PRECOOL_WINDOW_STEPS, 0):t + 1] = True
                cost = models[e]["start_cost"] - REPAIR_PENALTY * 2 ** round_ * region[e]
                current[e], following = (_schedule_dp(models[e]["base_nb"], cost, reward, *locks),
                                         following + [e])
        todo = following
    plans = list(close)
    for e, ((starts, overlaps, _), _run) in best.items():
        plans[e] = (starts, overlaps, schedule_model_return(starts, models[e]["base_nb"],
                                                            models[e]["start_cost"], reward, overlaps))
    runs.update({("dp-repaired", e): best[e][1] if e in best else runs[("dp-close", e)] for e in range(E)})
    return plans, runs


def _planned_runs(seeds, schedules, enabled, todo, plant, scenario, reward, known=None,
                  grid_f: float = SUPPLY_DP_GRID_F) -> dict:
    """The supply DP's closed-loop runs of the candidates ``todo`` (indices into seeds/schedules), by
    :func:`optimise_setpoints` on a ``grid_f`` grid; ``known`` maps a candidate to a run already made
    (never-swap). Returns {candidate: (return, traces row dict, setpoints (T,))}."""
    out = dict(known or {})
    todo = [i for i in todo if i not in out]
    if todo:
        plan = optimise_setpoints([seeds[i] for i in todo], schedules[todo], plant, scenario, reward,
                                  enabled[todo], grid_f=grid_f)
        for j, i in enumerate(todo):
            out[i] = (float(plan["traces"]["reward"][j].sum()), {k: v[j] for k, v in plan["traces"].items()},
                      plan["setpoints_f"][j])
    return out


def _candidate_runs(seeds, names, schedules, models, made: dict, plant, scenario, reward) -> tuple:
    """Every candidate (names x seeds, schedules (N*E, T, 2)) run with the PI law, and with the supply DP's
    setpoints (``made``: {(name, seed index): run} those already run) where that can still win: the DP
    schedules and never swapping always, the others if their :func:`_schedule_bounds` beats the seed's best
    so far; then each seed's best schedule re-planned on the
    SUPPLY_DP_FINE_GRID_F grid. Returns (pi traces, pi setpoints (N*E, T), the DP runs {candidate: (return,
    traces row, setpoints)}, the re-planned runs alike)."""
    E, T = len(seeds), schedules.shape[1]
    cases = seeds * len(names)
    recorder = _RecordSetpoints(baselines.ScheduledFeedback(plant, schedules), T)
    pi = baselines.run_episodes(recorder, cases, plant, scenario, reward)
    never = [i for i in range(len(cases)) if not schedules[i, :, 1].any()]
    known = {i: (float(models[i % E]["never_swap"]["traces"]["reward"][0].sum()),
                 {k: v[0] for k, v in models[i % E]["never_swap"]["traces"].items()},
                 models[i % E]["never_swap"]["setpoints_f"][0]) for i in never}
    known.update({names.index(name) * E + e: run for (name, e), run in made.items()})
    first = [i for i in range(len(cases)) if isinstance(names[i // E], str)] + never
    planned = _planned_runs(cases, schedules, pi["enabled"], first, plant, scenario, reward, known)
    best = pi["reward"].sum(axis=1).reshape(len(names), E).max(axis=0)
    for i, (value, _, _) in planned.items():
        best[i % E] = max(best[i % E], value)
    bounds = _schedule_bounds(cases, pi["enabled"], plant, scenario, reward)
    rest = [i for i in range(len(cases)) if i not in planned and bounds[i] > best[i % E]]
    planned = _planned_runs(cases, schedules, pi["enabled"], rest, plant, scenario, reward, planned)
    returns = np.maximum(pi["reward"].sum(axis=1), [planned[i][0] if i in planned else -np.inf
                                                    for i in range(len(cases))])
    leaders = [e + E * int(np.argmax(returns[e::E])) for e in range(E)]
    fine = _planned_runs(cases, schedules, pi["enabled"], leaders, plant, scenario, reward,
                         grid_f=SUPPLY_DP_FINE_GRID_F)
    return pi, recorder.setpoints, planned, fine


def _best_of_runs(seeds, names, candidates, schedules, pi, pi_setpoints, dp_runs: tuple, plant,
                  reward) -> dict:
    """Each seed's best candidate and setpoint law on the simulator, of the PI runs and the DP runs
    (``dp_runs``: :func:`_candidate_runs`' two dicts), and what :func:`best_schedule_return` reports of it
    (its keys but the DP summaries and the timing)."""
    E = len(seeds)
    pi_returns = pi["reward"].sum(axis=1)
    chosen, laws, rows, setpoints = [], [], [], []
    for e in range(E):
        runs = [(pi_returns[i], "pi", i, ({k: v[i] for k, v in pi.items()}, pi_setpoints[i]))
                for i in range(e, len(pi_returns), E)]
        runs += [(run[i][0], "dp", i, run[i][1:]) for run in dp_runs for i in range(e, len(pi_returns), E)
                 if i in run]
        # the first of equals: PI, DP, re-planned
        _, law, i, (row, setpoint) = max(runs, key=lambda run: run[0])
        chosen.append(i), laws.append(law), rows.append(row), setpoints.append(setpoint)
    pick = {key: np.stack([row[key] for row in rows]) for key in rows[0]}
    m = baselines.episode_metrics(pick, plant, reward)
    plans = [candidates[names[i // E]][i % E] for i in chosen]
    never = [i for i in range(len(pi_returns)) if not schedules[i, :, 1].any()]
    never_best = [max([pi_returns[i] for i in never if i % E == e]
                      + [run[i][0] for run in dp_runs for i in never if i % E == e and i in run])
                  for e in range(E)]
    minutes = plant.step_s / 60.0
    return {"task_return": float(np.mean(m["task_return"])), "returns": m["task_return"].tolist(),
            "kinds": [names[i // E] if isinstance(names[i // E], str) else "periodic" for i in chosen],
            "setpoint_laws": laws,
            "setpoints_f": [np.asarray(s).tolist() for s in setpoints],
            "model_returns": [value for _, _, value in plans], "starts": [s for s, _, _ in plans],
            "overlaps": [ks for _, ks, _ in plans],
            "swap_times_min": [[u * minutes for u in s] for s, _, _ in plans],
            "never_swap_return": float(np.mean(never_best)),
            **{key: float(np.mean(m[key])) for key in baselines.STUDY_METRICS if key != "task_return"},
            # steps (not cells) at which a lockout changed the chosen schedule
            "held_steps": int((pick["enabled"] != schedules[chosen]).any(axis=-1).sum())}
