"""Controllers that do not learn: the paper's heuristic (HBP), a feedback controller and a model-based reference.

Every controller here, and every trained agent later, has the same interface:

    controller.reset(seed=None)            # at the start of an episode
    action = controller.act(obs, info)     # env action, shape (2n,), in [-1, 1]

``info`` is the dict the env returned with ``obs``. Actions follow the env:
``a[:n] > 0`` enables chiller i and ``a[n:]`` maps [-1, 1] to 38..46 °F.
"""
from __future__ import annotations

import copy

import numpy as np

import sim


def setpoint_to_action(setpoint_f, plant: sim.PlantConfig):
    """Setpoint in °F -> the env's [-1, 1] setpoint action (inverse of the env's linear map)."""
    mid = 0.5 * (plant.setpoint_min_f + plant.setpoint_max_f)
    half = 0.5 * (plant.setpoint_max_f - plant.setpoint_min_f)
    return np.clip((np.asarray(setpoint_f, dtype=float) - mid) / half, -1.0, 1.0)


def make_action(enabled, setpoints_f, plant: sim.PlantConfig) -> np.ndarray:
    """Env action from enable flags (n,) and setpoints (n,) in °F."""
    flags = np.where(np.asarray(enabled, dtype=bool), 1.0, -1.0)
    return np.concatenate([flags, np.broadcast_to(setpoint_to_action(setpoints_f, plant), flags.shape)])


class HeuristicPolicy:
    """The heuristic building-operator policy (HBP) of paper §5.1.

    * Every running chiller holds a fixed setpoint of 41 °F (paper §5.3).
    * If the constrained temperature has been above the upper constraint (60 °F)
      for 10 minutes (2 consecutive steps), one more chiller is turned on: the
      one with the least on-time this episode (ties: the lowest index).
    * If it has been below the lower constraint (50 °F) for 15 minutes
      (3 consecutive steps), one chiller is turned off: the running one with the
      most on-time (ties: the lowest index). The last chiller can be turned off,
      as the paper's Figs. 5-7 show.
    * After acting, the timer restarts, so a second change needs another full
      10 or 15 minutes of violation.
    """

    def __init__(self, plant: sim.PlantConfig | None = None, reward: sim.RewardConfig | None = None,
                 setpoint_f: float = 41.0, on_after_min: float = 10.0, off_after_min: float = 15.0):
        self.plant = plant or sim.PlantConfig()
        self.reward = reward or sim.RewardConfig()
        self.setpoint_f = setpoint_f          # paper §5.3: "fixed temperature setpoint of 41 degrees"
        step_min = self.plant.step_s / 60.0
        self.on_after_steps = int(round(on_after_min / step_min))    # paper §5.1: 10 minutes
        self.off_after_steps = int(round(off_after_min / step_min))  # paper §5.1: 15 minutes
        self.reset()

    def reset(self, seed=None):
        self.steps_above = 0
        self.steps_below = 0

    def act(self, obs, info) -> np.ndarray:
        temperature = info["temperature_f"]
        enabled = np.array(info["enabled"], dtype=bool)
        on_time = np.asarray(info["on_time_steps"])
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


class FeedbackPolicy:
    """A simple integral controller of the setpoint, on a fixed chiller schedule.

    The setpoint moves against the error of the constrained temperature,
    ``sp <- clip(sp - gain * (T - target), 38, 46)``, every step. The chillers
    follow a fixed rotation: ``n_on`` of them run, and every ``swap_every``
    steps the group moves on by ``n_on`` (``None``: never). It shows that one
    chiller holds the building (invariant I2) and prices swaps (I4).

    Args:
        n_on: chillers running at once, 0..n.
        swap_every: steps between rotations, or None.
        target_f: the temperature it regulates to, °F (middle of the reward band).
        gain: °F of setpoint per °F of error per step.
    """

    def __init__(self, plant: sim.PlantConfig | None = None, n_on: int = 1, swap_every: int | None = None,
                 target_f: float = 55.0, gain: float = 1.0, proportional: float = 1.0):
        self.plant = plant or sim.PlantConfig()
        if not 0 <= n_on <= self.plant.n_chillers:
            raise ValueError(f"n_on must be in 0..{self.plant.n_chillers}, got {n_on}")
        if swap_every is not None and swap_every < 1:
            raise ValueError(f"swap_every must be None or >= 1 step, got {swap_every}")
        self.n_on, self.swap_every, self.target_f = n_on, swap_every, target_f
        self.gain, self.proportional = gain, proportional
        self.reset()

    def reset(self, seed=None):
        self.setpoint_f = 0.5 * (self.plant.setpoint_min_f + self.plant.setpoint_max_f)
        self.t = 0

    def enabled_at(self, t: int) -> np.ndarray:
        n = self.plant.n_chillers
        shift = 0 if self.swap_every is None else (t // self.swap_every) * self.n_on
        enabled = np.zeros(n, dtype=bool)
        enabled[(np.arange(self.n_on) + shift) % n] = True
        return enabled

    def act(self, obs, info) -> np.ndarray:
        if self.t == 0:
            self.setpoint_f = float(np.max(info["setpoints_f"]))  # bumpless start from the plant's setpoint
            self.last_error = 0.0
        error = info["temperature_f"] - self.target_f
        step = self.gain * error + self.proportional * (error - self.last_error)
        self.last_error = error
        self.setpoint_f = float(np.clip(self.setpoint_f - step, self.plant.setpoint_min_f, self.plant.setpoint_max_f))
        enabled = self.enabled_at(self.t)
        self.t += 1
        return make_action(enabled, self.setpoint_f, self.plant)


class ModelPredictiveReference:
    """A controller with the simulator's perfect knowledge: the best energy we know how to reach.

    It keeps its own copy of the plant, reset with the same seed as the real one
    and fed the same actions, so the two stay identical (an observation that
    differs from its model's raises RuntimeError). At every step it looks ahead on deep copies of that model:

    * chillers: n_d of them run; at mid-episode it hands over to the next ones
      (one start per chiller, equal run time, h = 1 at the end);
    * setpoint: the highest one (least power, invariant I5) whose look-ahead of
      ``horizon`` steps, holding it, keeps the temperature at or below
      ``upper_f`` (just inside the reward band's top); found by bisection to
      ``tolerance_f``. If even 38 °F cannot, it uses 38 °F.

    Args:
        env_kwargs: plant, scenario, reward configs of the env it will control.
        horizon: look-ahead steps (3 = 15 min, the supply lag's 1.5 time constants).
        upper_f: the temperature the look-ahead may reach, °F.
        tolerance_f: bisection tolerance on the setpoint, °F.
    """

    def __init__(self, plant=None, scenario=None, reward=None, horizon: int = 3, upper_f: float = 56.5,
                 tolerance_f: float = 0.05):
        self.model = sim.ChillerPlantEnv(plant, scenario, reward)
        self.plant = self.model.plant
        self.horizon, self.upper_f, self.tolerance_f = horizon, upper_f, tolerance_f
        self.handover_step = self.model.scenario.episode_steps // 2
        self._started = False

    def reset(self, seed=None, options=None):
        self._model_obs = self.model.reset(seed=seed, options=options)[0]
        self.t = 0
        self._started = True

    def enabled_at(self, t: int) -> np.ndarray:
        n, n_d = self.plant.n_chillers, self.model.reward_cfg.n_desired
        first = 0 if t < self.handover_step else n_d
        enabled = np.zeros(n, dtype=bool)
        enabled[(np.arange(n_d) + first) % n] = True
        return enabled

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
            raise RuntimeError("ModelPredictiveReference.reset(seed) must be called with the env's seed")
        if not np.allclose(self._model_obs, obs, rtol=0.0, atol=1e-9):
            raise RuntimeError("ModelPredictiveReference is out of sync with the env: reset it with the "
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


def _demo(seeds=range(5)):
    """Print what each non-learning controller does on a few scenario seeds."""
    print(f"{'controller':<34}{'energy kWh':>11}{'violations':>11}{'starts':>8}{'return':>9}")
    for name, make in (("HBP (paper §5.1)", HeuristicPolicy), ("feedback, one chiller", FeedbackPolicy),
                       ("model-based reference", ModelPredictiveReference)):
        rows = []
        for seed in seeds:
            env, controller = sim.ChillerPlantEnv(), make()
            obs, info = env.reset(seed=seed)
            controller.reset(seed)
            energy, violations, starts, total, truncated = 0.0, 0, 0, 0.0, False
            while not truncated:
                before = info["enabled"]
                obs, reward, _, truncated, info = env.step(controller.act(obs, info))
                energy += info["power_kw"] * env.plant.step_s / 3600.0
                violations += not 50.0 <= info["temperature_f"] <= 60.0
                starts += int(np.sum(info["enabled"] & ~before))
                total += reward
            rows.append((energy, violations, starts, total))
        e, v, s, r = np.mean(rows, axis=0)
        print(f"{name:<34}{e:>11.0f}{v:>11.1f}{s:>8.1f}{r:>9.0f}")


if __name__ == "__main__":
    _demo()
