"""The chiller-plant task of Wong et al. (2022, arXiv:2209.08112) behind Gymnasium's API, optional.

``sim.py`` holds the physics, the scenario and the reward, and needs only NumPy. This module puts a
Gymnasium face on its two envs, without a second copy of anything they compute:

* :class:`ChillerPlantGymEnv` (a ``gymnasium.Env``) steps one ``sim.ChillerPlantEnv``;
* :class:`VecChillerPlantGymEnv` (a ``gymnasium.vector.VectorEnv``) steps one ``sim.VecChillerPlantEnv``
  of B buildings, with Gymnasium's next-step autoreset.

Both take the task as keyword arguments (:func:`task_configs`): ``plant`` (a ``sim.plant_preset`` name or
a ``sim.PlantConfig``), ``reward`` (overrides written as ``reproduce.py --reward KEY=VALUE`` takes them,
or a ``sim.RewardConfig``), ``n_desired``, ``scenario``, and ``render_mode``. Their spaces are Boxes with
the env's true bounds, derived from the configs and the physics in :func:`observation_bounds`.

Gymnasium is needed here and nowhere else (``pip install -r requirements-gym.txt``)::

    import gymnasium as gym, sim
    sim.register_gymnasium()                       # the id sim.GYM_ENV_ID, "hvac-hrl/ChillerPlant-v0"
    env = gym.make("hvac-hrl/ChillerPlant-v0", plant="realistic", reward={"alpha_h": 10})
    envs = gym.make_vec("hvac-hrl/ChillerPlant-v0", num_envs=8, vectorization_mode="vector_entry_point")

Importing this module registers the id too, so ``gym.make("gym_env:hvac-hrl/ChillerPlant-v0")`` works.

Reading order: the task's keyword arguments (:func:`task_configs`), the spaces (:func:`observation_bounds`,
:func:`observation_space`, :func:`action_space`), the single env, the vector env, then small helpers.
"""
from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

import sim

RENDER_MODES = ("ansi",)   # render() returns one line of text per building
# For playback only (Gymnasium asks every env that renders for a rate): 4 steps, 20 simulated minutes, a
# second.
RENDER_FPS = 4
# reset() without a seed draws the scenario seed in 0 .. 2**63 - 1 from the env's np_random: any seed
# sim.ChillerPlantEnv takes, drawn from a range wide enough that two episodes of a long training never
# share a scenario by a collision of seeds.
SEED_BOUND = 2 ** 63
# The observation bounds are widened by this share of (1 + |bound|): every entry is a few float64 operations
# (sums of products, scalings), so it may pass its mathematical bound by a few units in the last place (the
# scenario's sines come by angle addition: sin a cos b + cos a sin b is 1 + 2.2e-16 for about 1 % of the
# pairs of phases with a + b = pi / 2); 1e-9 is ~10^7 such units at the observation's O(1) scale and far
# below any physical difference.
ROUNDING_SLACK = 1e-9


# ---------------------------------------------------------------------------
# The task's keyword arguments -> sim's configs
# ---------------------------------------------------------------------------
def task_configs(plant="paper", reward=None, n_desired: int | None = None, scenario=None) -> tuple:
    """(PlantConfig, ScenarioConfig, RewardConfig) from the envs' keyword arguments, each checked.

    Args:
        plant: a ``sim.plant_preset`` name (``"paper"``, ``"realistic"``) or a ``sim.PlantConfig``.
        reward: None (the paper's reward, §5.3), a dict ``{RewardConfig field: number}``, a list of
            ``"KEY=VALUE"`` strings (exactly what ``reproduce.py --reward`` takes), or a ``sim.RewardConfig``.
        n_desired: n_d, the number of chillers the reward wants on (paper §5.2: 1), 0..n_chillers;
            None keeps the RewardConfig's own (1 unless ``reward`` is a RewardConfig that says otherwise).
        scenario: None (paper §5.2), a ``sim.ScenarioConfig`` or a dict of its fields.
    Raises:
        ValueError naming the argument: an unknown preset, field or key; a value that is not a number or is
        out of its range (NaN included); configs that do not fit together (n_desired > n_chillers).
    """
    if isinstance(plant, str):
        plant = sim.plant_preset(plant)               # ValueError naming the presets
    _check(isinstance(plant, sim.PlantConfig),
           f"plant must be a sim.plant_preset name {list(sim.PLANT_PRESETS)} or a sim.PlantConfig, "
           f"got {plant!r}")
    configs = (plant, _scenario_config(scenario), reward_config(reward, n_desired))
    return sim.validate_configs(configs)


def reward_config(reward=None, n_desired: int | None = None) -> sim.RewardConfig:
    """The ``reward`` and ``n_desired`` arguments of :func:`task_configs` -> a ``sim.RewardConfig``.

    Overrides follow the rules of ``sim.reward_overrides``, the one parser of ``--reward``: a field of
    RewardConfig other than n_desired, a number, each key once, then the config's own range checks.
    """
    if isinstance(reward, sim.RewardConfig):
        return reward if n_desired is None else dataclasses.replace(reward, n_desired=n_desired)
    if reward is None:
        items = []
    elif isinstance(reward, str):
        items = [reward]
    elif isinstance(reward, Mapping):
        items = [f"{key}={_number_text(value)}" for key, value in reward.items()]
    elif isinstance(reward, (list, tuple)):
        items = list(reward)
    else:
        raise ValueError(f"reward must be None, a dict {{RewardConfig field: number}}, a list of 'KEY=VALUE' "
                         f"strings or a sim.RewardConfig, got {reward!r}")
    n_d = sim.RewardConfig.n_desired if n_desired is None else n_desired
    try:
        changes = sim.reward_overrides(items, n_d)
    except ValueError as error:     # the command line's rules, named by this face's arguments
        raise ValueError(str(error).replace("--reward", "reward")
                         .replace("--n-desired", "the n_desired argument")) from None
    return sim.RewardConfig(n_desired=n_d, **changes)


def _scenario_config(scenario) -> sim.ScenarioConfig:
    """None, a ScenarioConfig or a dict of its fields -> a ScenarioConfig (its own checks run on build)."""
    if scenario is None or isinstance(scenario, sim.ScenarioConfig):
        return scenario if scenario is not None else sim.ScenarioConfig()
    _check(isinstance(scenario, Mapping),
           f"scenario must be None, a sim.ScenarioConfig or a dict of its fields, got {scenario!r}")
    fields = [f.name for f in dataclasses.fields(sim.ScenarioConfig)]
    unknown = [key for key in scenario if key not in fields]
    _check(not unknown,
           f"scenario: unknown ScenarioConfig fields {unknown}; the fields are {', '.join(fields)}")
    return sim.ScenarioConfig(**scenario)


def check_render_mode(render_mode):
    """``render_mode`` if it is None or one of :data:`RENDER_MODES`, else a ValueError naming them."""
    _check(render_mode is None or render_mode in RENDER_MODES,
           f"render_mode must be None or one of {list(RENDER_MODES)}, got {render_mode!r}")
    return render_mode


# ---------------------------------------------------------------------------
# The spaces: the true range of every observed quantity
# ---------------------------------------------------------------------------
def observation_bounds(plant: sim.PlantConfig, scenario: sim.ScenarioConfig,
                       reward: sim.RewardConfig) -> tuple:
    """(low, high), float64 arrays of ``len(sim.observation_names(n))``: bounds every observation obeys.

    Per entry of the table in ``sim.ChillerPlantEnv`` (A = ScenarioConfig.dry_bulb_amplitude_max_f, the
    largest dry-bulb amplitude; reset rejects a larger one in ``options``, see :func:`check_reset_options`):

    * time_fraction, n_enabled_fraction and every per-chiller entry but setpoint_i: 0..1 (counts over their
      maximum, or clipped there); setpoint_i and the velocity phase's sin and cos: -1..1.
    * demand: base + velocity terms at the velocity's ends -+ load_kw_per_f * A, over power_scale_kw.
    * dry_bulb and the dry-bulb wave: -A..A over A (so -1..1).
    * chilled_water: the loop stays in setpoint_min_f..return_air_f: a chiller cools it no lower than its
      setpoint, and one step of the largest demand cannot carry it past the return air (sim.validate_configs).
    * temperature (AHU supply): a first-order lag toward the coil's target, water + duty * approach, which
      rises with the water (approach <= return air - full-duty water, sim.validate_configs): at least the
      target at setpoint_min_f and the least demand, at most the return air.
    * power: every chiller at its largest full-load power over the setpoints and the condenser water of the
      dry bulb's range, times the largest EIRFPLR (a start-up ramp only lowers it), with its auxiliaries,
      plus a start of each in the step; a valid bound, not a tight one.
    If the scenario's least demand is negative (heat leaving the building), the water and supply
    temperatures have no lower bound we can argue, and theirs is -inf. Finite bounds are then widened by
    :data:`ROUNDING_SLACK` for floating-point rounding.
    """
    s, n = sim.observation_scales(plant, scenario, reward), plant.n_chillers
    amplitude = scenario.dry_bulb_amplitude_max_f
    demand = _demand_range_kw(scenario)
    water_low, supply_low = _temperature_lows_f(plant, demand[0])
    ranges = {
        "time_fraction": (0.0, 1.0),
        "demand": (demand[0] * s.per_kw, demand[1] * s.per_kw),
        "dry_bulb": (-amplitude * s.per_dry_bulb_f, amplitude * s.per_dry_bulb_f),
        "velocity_phase_sin": (-1.0, 1.0), "velocity_phase_cos": (-1.0, 1.0),
        "dry_bulb_wave_sin": (-amplitude * s.per_dry_bulb_f, amplitude * s.per_dry_bulb_f),
        "dry_bulb_wave_cos": (-amplitude * s.per_dry_bulb_f, amplitude * s.per_dry_bulb_f),
        "temperature": ((supply_low - s.temperature_mid_f) * s.per_temperature_f,
                        (plant.return_air_f - s.temperature_mid_f) * s.per_temperature_f),
        "chilled_water": ((water_low - s.setpoint_mid_f) * s.per_setpoint_f,
                          (plant.return_air_f - s.setpoint_mid_f) * s.per_setpoint_f),
        "power": (0.0, _max_power_kw(plant, scenario) * s.per_kw),
        "n_enabled_fraction": (0.0, 1.0),
    }
    per_chiller = {name: (0.0, 1.0) for name in sim.OBS_PER_CHILLER}
    per_chiller["setpoint"] = (-1.0, 1.0)
    bounds = [ranges[name] for name in sim.OBS_NAMES_FIXED]
    bounds += [per_chiller[name] for name in sim.OBS_PER_CHILLER for _ in range(n)]
    low, high = np.array(bounds, dtype=np.float64).T
    return low - ROUNDING_SLACK * (1.0 + np.abs(low)), high + ROUNDING_SLACK * (1.0 + np.abs(high))


def _demand_range_kw(scenario: sim.ScenarioConfig) -> tuple:
    """(least, largest) building demand in kW over any episode (the demand of sim.scenario_values)."""
    velocity_low = scenario.velocity_mean_m_s - scenario.velocity_amplitude_m_s
    velocity_high = scenario.velocity_mean_m_s + scenario.velocity_amplitude_m_s
    weather = scenario.load_kw_per_f * scenario.dry_bulb_amplitude_max_f
    return (scenario.load_base_kw + scenario.load_kw_per_m_s * velocity_low - weather,
            scenario.load_base_kw + scenario.load_kw_per_m_s * velocity_high + weather)


def _temperature_lows_f(plant: sim.PlantConfig, least_demand_kw: float) -> tuple:
    """(least chilled water, least AHU supply) in °F; -inf for both when the demand can be negative."""
    if least_demand_kw < 0.0:
        return -np.inf, -np.inf
    duty = min(1.0, (plant.return_air_f - plant.setpoint_min_f)
               / (plant.return_air_f - plant.coil_full_duty_water_f))
    approach = plant.coil_approach_f + plant.coil_approach_f_per_kw * least_demand_kw
    return plant.setpoint_min_f, plant.setpoint_min_f + duty * approach


def _max_power_kw(plant: sim.PlantConfig, scenario: sim.ScenarioConfig) -> float:
    """An upper bound of the plant's power over one step, kW (see :func:`observation_bounds`)."""
    to_c = lambda t_f: (t_f - 32.0) / sim.F_PER_K
    amplitude, offset = scenario.dry_bulb_amplitude_max_f, plant.condenser_offset_f
    setpoints_c = (to_c(plant.setpoint_min_f), to_c(plant.setpoint_max_f))
    condenser_c = (to_c(scenario.dry_bulb_mean_f - amplitude + offset),
                   to_c(scenario.dry_bulb_mean_f + amplitude + offset))
    largest = lambda coefficients, x, y: -sim.biquadratic_min([-c for c in coefficients], x, y)
    full_load_kw = (plant.rated_capacity_kw * largest(plant.capft, setpoints_c, condenser_c)
                    * largest(plant.eirft, setpoints_c, condenser_c) / plant.rated_cop)
    # Part-load ratios reach max(1, Q_min / the least capacity) (sim.compressor_power_kw); EIRFPLR as a
    # biquadratic in PLR alone, so that biquadratic_min finds its largest value there.
    least_capacity_kw = plant.rated_capacity_kw * sim.biquadratic_min(plant.capft, setpoints_c, condenser_c)
    top = max(1.0, plant.min_unloading_kw / least_capacity_kw)
    eirfplr = (*plant.eirfplr, 0.0, 0.0, 0.0)
    per_chiller_kw = full_load_kw * largest(eirfplr, (0.0, top), (0.0, 0.0)) + plant.aux_kw_per_chiller
    start_kw = plant.startup_energy_kwh * 3600.0 / plant.step_s        # a start's energy spread over its step
    return plant.n_chillers * (per_chiller_kw + start_kw)


def observation_space(plant: sim.PlantConfig, scenario: sim.ScenarioConfig,
                      reward: sim.RewardConfig) -> spaces.Box:
    """The Box of one building's observation: :func:`observation_bounds`, float64 as sim's envs return it
    (a float32 space would round every observation; ``gymnasium.wrappers.DtypeObservation`` does that
    for who wants it)."""
    low, high = observation_bounds(plant, scenario, reward)
    return spaces.Box(low=low, high=high, dtype=np.float64)


def action_space(plant: sim.PlantConfig) -> spaces.Box:
    """The Box of one building's action, [-1, 1]^(2n) (paper §3.2: n enable flags, then n setpoints).

    float32, the dtype SB3 and most learners sample: every float32 is a float64, which the env reads exactly.
    """
    return spaces.Box(low=-1.0, high=1.0, shape=(2 * plant.n_chillers,), dtype=np.float32)


def check_reset_options(options, scenario: sim.ScenarioConfig) -> None:
    """ValueError if ``options`` fixes a dry-bulb amplitude above the scenario's largest, whose range the
    observation space is derived from (sim's envs allow up to sim.MAX_DRY_BULB_AMPLITUDE_F); sim's env
    checks everything else."""
    value = options.get("dry_bulb_amplitude_f") if isinstance(options, Mapping) else None
    if _is_number(value) and value > scenario.dry_bulb_amplitude_max_f:
        raise ValueError(f"options['dry_bulb_amplitude_f'] must be <= "
                         f"ScenarioConfig.dry_bulb_amplitude_max_f "
                         f"({scenario.dry_bulb_amplitude_max_f:g} °F), the range observation_space is "
                         f"built for; got {value!r} (make the env with "
                         f"scenario={{'dry_bulb_amplitude_max_f': ...}} instead)")


# ---------------------------------------------------------------------------
# One building
# ---------------------------------------------------------------------------
class ChillerPlantGymEnv(gymnasium.Env):
    """A chiller plant of ``n`` chillers cooling one building (the paper's task), as a ``gymnasium.Env``.

    ## Description
    Wong et al. (2022, arXiv:2209.08112), §3.2 and §5: every 5 minutes switch chillers on and off and set
    their chilled-water setpoints, to keep the AHU supply temperature in its band with n_d chillers on,
    run time spread evenly, on little power. The physics is ``sim.ChillerPlantEnv`` (attribute ``native``):
    this class adds Gymnasium's spaces, seeding and rendering, and computes nothing else.

    ## Observation
    ``Box(low, high, (11 + 6n,), float64)``: the table of ``sim.ChillerPlantEnv`` (names in
    ``sim.observation_names(n)``), unchanged; the bounds are derived in :func:`observation_bounds`.

    ## Action
    ``Box(-1, 1, (2n,), float32)``: ``a[:n] > 0`` asks chiller i to run, ``a[n:]`` maps linearly to the
    setpoints setpoint_min_f..setpoint_max_f (38..46 °F); any real dtype is read in float64.

    ## Reward
    R(t) = alpha_h h^lambda_h - alpha_o 1(n_e != n_d) + alpha_p p^lambda_p - alpha_c c^lambda_c (paper
    §3.2, constants §5.3); ``info["reward_terms"]`` holds the four terms, which sum to the reward.

    ## Starting state
    As ``sim.ChillerPlantEnv``: the first n_d chillers on at the setpoint that holds 55 °F; the scenario
    (velocity phase, dry-bulb amplitude and phase) is random. ``reset(seed=s)`` gives exactly
    ``sim.ChillerPlantEnv.reset(seed=s)``'s episode and seeds ``np_random``; ``reset()`` without a seed
    draws the scenario seed from ``np_random`` (kept in ``scenario_seed``, so any episode can be replayed
    on the native env). ``options`` fixes scenario draws as sim's reset does (``sim.RESET_OPTIONS``).

    ## Episode end
    ``terminated`` is never True. ``truncated`` is True after ScenarioConfig.episode_steps steps (144, 12 h):
    a time limit, not a terminal state, so a learner should bootstrap through it.

    ## Arguments
    plant, reward, n_desired, scenario: the task (:func:`task_configs`; defaults: the paper's).
    render_mode: None or ``"ansi"`` (``render()`` returns one line of text of the state).
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": RENDER_FPS}

    def __init__(self, plant="paper", reward=None, n_desired: int | None = None, scenario=None,
                 render_mode: str | None = None):
        self.render_mode = check_render_mode(render_mode)
        self.native = sim.ChillerPlantEnv(*task_configs(plant, reward, n_desired, scenario))
        self.observation_space = observation_space(self.native.plant, self.native.scenario,
                                                   self.native.reward_config)
        self.action_space = action_space(self.native.plant)
        self.scenario_seed = None   # the seed of the current episode's scenario
        self._last = None           # (info, reward) of the last reset or step, for render()

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode. ``seed``: None (draw one from ``np_random``) or an integer >= 0; ``options``:
        scenario draws fixed by hand (see ``sim.VecChillerPlantEnv.reset``). Returns (obs, info)."""
        check_reset_options(options, self.native.scenario)
        scenario_seed = _draw_seed(self.np_random) if seed is None else seed
        obs, info = self.native.reset(seed=scenario_seed, options=options)   # checks the seed and options
        if seed is not None:
            super().reset(seed=int(scenario_seed))                          # Gymnasium's np_random from it
        self.scenario_seed, self._last = int(scenario_seed), (info, None)
        return obs, info

    def step(self, action):
        """One 5-minute step; ``action`` of shape (2n,).
        Returns (obs, reward, terminated, truncated, info)."""
        obs, reward, terminated, truncated, info = self.native.step(action)
        self._last = (info, reward)
        return obs, reward, terminated, truncated, info

    def render(self):
        """``"ansi"``: one line of text of the state after the last reset or step; None without a mode."""
        if not _can_render(self.render_mode, self._last):
            return None
        info, reward = self._last
        return _ansi_line(info, reward, self.native.scenario.episode_steps)


# ---------------------------------------------------------------------------
# B buildings: sim.VecChillerPlantEnv behind gymnasium.vector.VectorEnv
# ---------------------------------------------------------------------------
class VecChillerPlantGymEnv(VectorEnv):
    """B buildings stepped together, as a ``gymnasium.vector.VectorEnv`` (``gymnasium.make_vec`` with
    ``vectorization_mode="vector_entry_point"``).

    One ``sim.VecChillerPlantEnv`` (attribute ``native``) steps every building; spaces are those of
    :class:`ChillerPlantGymEnv` batched. All buildings start and end together: sim's vector env runs every
    building the same ScenarioConfig.episode_steps steps.

    Autoreset (``metadata["autoreset_mode"]`` is ``AutoresetMode.NEXT_STEP``, Gymnasium's default): the step
    that ends the episode returns its last observation with ``truncated`` True; the next ``step`` ignores
    its actions, starts a new episode in every building (scenario seed drawn from ``np_random``) and returns
    its first observation, rewards 0, ``terminated`` and ``truncated`` False, and the reset's info.

    Seeds follow sim's vector env: ``reset(seed=s)`` (an int) draws every building's scenario from one
    stream seeded by s, exactly ``sim.VecChillerPlantEnv.reset(seed=s)``; ``reset(seed=[s_0, ..])`` gives
    building i the episode of ``sim.ChillerPlantEnv.reset(seed=s_i)``. ``info`` is sim's: a dict of arrays
    with a leading batch axis (every key present for every building, so no ``_key`` masks).

    Args:
        num_envs: B, the number of buildings (>= 1).
        plant, reward, n_desired, scenario: the task (:func:`task_configs`).
        render_mode: None or ``"ansi"`` (``render()`` returns B lines of text).
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": RENDER_FPS,
                "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, plant="paper", reward=None, n_desired: int | None = None,
                 scenario=None, render_mode: str | None = None):
        self.render_mode = check_render_mode(render_mode)
        self.native = sim.VecChillerPlantEnv(num_envs, *task_configs(plant, reward, n_desired, scenario))
        self.num_envs = self.native.num_envs
        configs = (self.native.plant, self.native.scenario, self.native.reward_config)
        self.single_observation_space = observation_space(*configs)
        self.single_action_space = action_space(self.native.plant)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.scenario_seed = None   # the seed (an int, or B of them) of the current episodes' scenarios
        self._autoreset = False     # the last step ended the episodes: the next step starts new ones
        self._last = None

    def reset(self, *, seed=None, options: dict | None = None):
        """Start new episodes in every building. ``seed``: None (one drawn from ``np_random``), an integer
        >= 0, or B of them (see the class docstring); ``options`` as :class:`ChillerPlantGymEnv`'s."""
        check_reset_options(options, self.native.scenario)
        scenario_seed = _draw_seed(self.np_random) if seed is None else seed
        obs, info = self.native.reset(seed=scenario_seed, options=options)   # checks the seeds and options
        if seed is not None and np.ndim(seed) == 0:
            super().reset(seed=int(seed))
        elif seed is not None:      # B seeds: Gymnasium's seeding takes one int, NumPy's takes a list
            self.np_random = np.random.default_rng([int(s) for s in seed])
        self.scenario_seed = (int(scenario_seed) if np.ndim(scenario_seed) == 0
                              else [int(s) for s in scenario_seed])
        self._autoreset, self._last = False, (info, None)
        return obs, info

    def step(self, actions):
        """One 5-minute step in every building; ``actions`` of shape (B, 2n). Returns (obs, rewards,
        terminations, truncations, info), each with a leading axis of B (next-step autoreset: see the
        class)."""
        if self._autoreset:     # the episodes ended last step: this one starts the next, ignoring actions
            obs, info = self.reset()
            zeros = np.zeros(self.num_envs, dtype=bool)
            return obs, np.zeros(self.num_envs), zeros, zeros.copy(), info
        obs, rewards, terminations, truncations, info = self.native.step(actions)
        self._autoreset = bool(np.any(terminations | truncations))   # all buildings end together
        self._last = (info, rewards)
        return obs, rewards, terminations, truncations, info

    def render(self):
        """``"ansi"``: a tuple of B lines of text, one per building; None without a render mode."""
        if not _can_render(self.render_mode, self._last):
            return None
        info, rewards = self._last
        steps = self.native.scenario.episode_steps
        return tuple(_ansi_line(_building(info, b), None if rewards is None else float(rewards[b]), steps)
                     for b in range(self.num_envs))


# ---------------------------------------------------------------------------
# Helpers
# ---------------------------------------------------------------------------
def _check(condition: bool, message: str) -> None:
    if not condition:
        raise ValueError(message)


def _is_number(value) -> bool:
    """A real number (Python's or NumPy's), not a bool."""
    return (isinstance(value, (int, float, np.integer, np.floating))
            and not isinstance(value, (bool, np.bool_)))


def _number_text(value) -> str:
    """A dict value of ``reward`` as the text ``--reward`` parses: a number exactly (repr of its float), else
    its repr, which the parser then rejects by name ('True', 'None', a string's quotes)."""
    return repr(float(value)) if _is_number(value) else repr(value)


def _draw_seed(rng: np.random.Generator) -> int:
    """The next scenario seed from the env's ``np_random``: 0 .. SEED_BOUND - 1."""
    return int(rng.integers(SEED_BOUND))


def _can_render(render_mode, last) -> bool:
    """render()'s checks, one for both envs: False (with Gymnasium's warning) without a render mode; a
    render before the first reset raises."""
    if render_mode is None:
        gymnasium.logger.warn("render() was called without a render_mode; "
                              "make the env with render_mode='ansi'")
        return False
    if last is None:
        raise RuntimeError("call reset() before render()")
    return True


def _building(info: dict, b: int) -> dict:
    """Building b's entries of a vector env's info (arrays with a leading batch axis; the step count is one
    int)."""
    keys = ("temperature_f", "chilled_water_f", "power_kw", "enabled", "setpoints_f")
    return {"time_step": info["time_step"], **{key: np.asarray(info[key])[b] for key in keys}}


def _ansi_line(info: dict, reward, episode_steps: int) -> str:
    """One line of text of a building's state after a reset or step (its info and reward; None after a
    reset)."""
    on = "".join("1" if flag else "0" for flag in np.atleast_1d(info["enabled"]))
    setpoints = " ".join(f"{sp:.1f}" for sp in np.atleast_1d(info["setpoints_f"]))
    text = (f"step {int(info['time_step']):3d}/{episode_steps}"
            f" | supply {float(info['temperature_f']):5.1f} °F"
            f" | water {float(info['chilled_water_f']):5.1f} °F | power {float(info['power_kw']):6.1f} kW"
            f" | on {on} | setpoints {setpoints} °F")
    return text + ("" if reward is None else f" | reward {float(reward):+.3f}")


sim.register_gymnasium()   # importing this module makes gymnasium.make("hvac-hrl/ChillerPlant-v0") work


if __name__ == "__main__":      # a module, not a command: say how to use it instead of exiting silently
    import sys
    sys.exit(f"gym_env.py is a module, not a command: import it (it registers {sim.GYM_ENV_ID!r}), e.g.\n"
             f"    import gymnasium as gym, gym_env\n"
             f"    env = gym.make({sim.GYM_ENV_ID!r}, plant='realistic', reward={{'alpha_h': 10}})\n"
             "docs/USING_WITH_SB3.md trains Stable-Baselines3 on it.")
