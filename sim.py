"""Chiller-plant simulator, scenario and task of Wong et al. (2022), in NumPy.

The paper's simulator (Chervonyi et al., 2022) is not public. This module is a
semi-analytical stand-in with the same structure (paper §3.1, §5):

    building demand --> AHU coil --> chilled-water loop (thermal mass) <-- chillers
                          |
                          +--> AHU supply temperature (the constrained temperature)

* Scenario (paper §5.2): 5-minute steps, 12-hour episodes; the "load inlet
  velocity" is a sine of amplitude 2 m/s and period 400 min, the outdoor dry bulb
  a sine of random amplitude U(1, 10) °F and period 200 min, both with a random
  phase. The building's cooling demand is a weighted sum of the two (§5).
* Chillers follow the DOE-2 / EnergyPlus ``Chiller:Electric:EIR`` model:
  available capacity = Q_ref * CAPFT(T_chw, T_cond), electric power =
  Q_avail / COP_ref * EIRFT(T_chw, T_cond) * EIRFPLR(PLR), with the published
  curves of the DOE-2 "Centrifugal/5.50COP" chiller, plus auxiliaries (pumps,
  tower fan) for each running chiller, a start-up energy, and the chiller's own
  start sequence: anti-recycle lockouts, a pre-start delay and a soft-load ramp
  (``plant_preset("realistic")`` takes their values from manufacturers' manuals).
* The constrained temperature is the AHU supply temperature. The paper calls the
  same variable "AHU supply water temperature" (Fig. 7), "dry bulb temperature"
  (§3.2) and "building temperature" (§5.1); here it is ``temperature_f``
  everywhere. It follows the chilled water plus a coil approach that grows with
  load, through a first-order lag, and without cooling it rises toward the
  building's return air (75 °F), never beyond.

What is inside, in reading order
--------------------------------
Start with the docstring of :class:`ChillerPlantEnv` (at the end): the task as
an MDP, with its observation table, action, reward and episode end. Then, top
to bottom:

1. Configuration: :class:`PlantConfig`, :class:`ScenarioConfig`,
   :class:`RewardConfig` (the paper's constants, §5.2-5.4) and
   :func:`plant_preset` ("paper", "realistic").
2. Scenario: :func:`draw_scenario`, :func:`scenario_values` (the sines of §5.2).
3. Chiller performance: :func:`chiller_curves`, :func:`part_load_power_kw` (DOE-2).
4. Chiller start-up: :func:`start_up_profile` (pre-start delay and soft-load).
5. Elementwise helpers: :class:`ElementwiseOps` (why the kernel runs on floats or arrays).
6. The task reward: :func:`reward_terms`, :func:`balance_entropy` (paper §3.2).
7. The plant: :func:`observation_names`, :class:`ObservationScales`, and
   :class:`Plant`: :meth:`Plant.sequence` (anti-recycle lockouts),
   :meth:`Plant.step` (one step's equations), :meth:`Plant.loop_heat_balance`,
   :meth:`Plant.observation`.
8. The environments: :func:`encode_action` / :func:`decode_action` (the one
   action encoding), :class:`VecChillerPlantEnv`, :class:`ChillerPlantEnv`.

How the physics is written once for one building and for B buildings
---------------------------------------------------------------------
Every per-building quantity is a *building value*: an array of shape ``(B,)``
in :class:`VecChillerPlantEnv`, a Python float in :class:`ChillerPlantEnv` (the
batch of one). Per-chiller quantities are lists of n building values, so the
equations read per chiller, as in the model they come from. The same kernel
(:meth:`Plant.step`) runs on both; only the four elementwise helpers of
:class:`ElementwiseOps` differ (``np.minimum`` or ``min``, ...). Floats are used for one
building because NumPy spends ~0.4 µs per call on a 1-element array: the kernel
runs ~5x faster on floats. Both paths do the same IEEE double arithmetic in the
same order; at the boundary, per-chiller lists become arrays of shape
``(B, n)`` (or ``(n,)``) in ``info``.

Temperatures are in °F, powers and heat flows in kW, energies in kWh.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import NamedTuple

import numpy as np

import checks

F_PER_K = 1.8  # a temperature difference of 1 K is 1.8 °F


def _f_to_c(t_f):
    return (t_f - 32.0) / F_PER_K


# ---------------------------------------------------------------------------
# Configuration
# ---------------------------------------------------------------------------
START_UP_FIELDS = ("prestart_s", "soft_load_s", "min_start_to_start_s", "min_stop_to_start_s")
MAX_START_UP_S = 6 * 3600.0  # s: start-up times and lockouts above 6 h (half an episode)
                             # are rejected as typos
MAX_STEP_S = 3600.0          # s: the first-order lags and one-step chiller response are models
                             # of minutes, not hours
MAX_EPISODE_STEPS = 1_000_000  # the scenario's time waves are tabulated per step
MAX_DRY_BULB_AMPLITUDE_F = 30.0  # °F: the paper draws 1..10 °F; 30 °F (a 60 °F swing in 100 min)
                                 # is beyond weather
DRY_BULB_RANGE_F = (-40.0, 130.0)  # °F: outdoor air where buildings have chiller plants, coldest to hottest
# Physical bounds of the configs (values outside them gave supply air above the return air, or
# non-finite numbers, mid-episode). Those that relate two configs are checked in validate_configs.
RETURN_AIR_RANGE_F = (50.0, 100.0)  # °F: a building's return air (ours 75 °F); outside it is a typo
MAX_CONDENSER_OFFSET_F = 30.0     # °F: entering condenser water above the dry bulb (ours 5 °F); a tower's
                                  # water is near the wet bulb, itself below the dry bulb,
                                  # so 30 °F is beyond any
MAX_LAMBDA_C = 10.0               # the temperature term's exponent (paper §5.3: 2);
                                  # 20 °F ** 10 is 1e13 a step
MAX_REWARD_WEIGHT = 1e6           # alpha_h, alpha_o, alpha_p, alpha_c (paper §5.3: 2..30): typo guard
MAX_LAMBDA_UNIT = 100.0           # lambda_h, lambda_p (paper §5.3: 5 and 2), the exponents of h and p in
                                  # [0, 1]: 0.99 ** 100 = 0.37, so above 100 the term is 0 but for a perfect
                                  # balance or zero power; a typo guard
MAX_LOAD_KW = 1e5                 # kW, each of ScenarioConfig's load terms: 100 MW is beyond any building
MAX_VELOCITY_M_S = 100.0          # m/s, load inlet velocity mean (ours 4 m/s): typo guard
# Bounds of the plant's size and physics (values beyond them are typos that exhausted memory or made the
# physics meaningless, e.g. a COP above Carnot's):
MAX_CHILLERS = 64                 # chillers in one plant: the observation (11 + 6n) and the per-chiller state
                                  # grow with n; large district plants run a few dozen
                                  # (hvac_hrl.MAX_PATTERN_CHILLERS, lower, is what its agents can enumerate)
MAX_NUM_ENVS = 1_000_000          # buildings in one vector env: each holds ~100 floats of state and a step
                                  # makes ~100 temporary (B,) arrays, ~1 GB at 10^6 (2^40 ended in a
                                  # MemoryError); the largest batch of the tests is 16,384 (optimum.py's
                                  # schedules x seeds)
MIN_RATED_COP = 1.0               # a chiller that draws as much power as it moves heat; real ones rate 2.5..7
                                  # (ours 5.5), and 1e-300 made the power infinite
MIN_STEP_S = 1.0                  # s: the start-up profile and lockouts are counted in steps (a 20-min
                                  # lockout is 1,200 steps of 1 s); a shorter step asks for dynamics the lags
                                  # do not model
# The Carnot COP between the DOE-2 curves' reference temperatures (6.67 °C leaving chilled water, 29.44 °C
# entering condenser water; the 'Centrifugal/5.50COP' curves equal 1 there): no chiller can reach it.
CARNOT_COP_REF = (6.67 + 273.15) / (29.44 - 6.67)           # 12.3
MAX_CAPACITY_KW = 100_000.0       # kW per chiller (28,000 tons): several times the largest chillers made
                                  # (a few thousand tons, ~10-15 MW); ours 1,200 kW
MAX_LOOP_HEAT_CAPACITY_KJ_PER_F = 1e9   # kJ/°F: 430,000 m³ of water, ten times a large chilled-water storage
                                        # tank; ours 150,000 (64 m³ of water and pipe)
MAX_LAG_S = MAX_START_UP_S        # s: the supply air's time constant; above half an episode it is a typo
                                  # (ours 600)
STARTUP_ENERGY_MAX_H = 1.0        # h: a start costs at most an hour of the chiller's rated cooling in kWh
                                  # (ours: 50 kWh, 2.5 min of 1,200 kW)
TEMPERATURE_RANGE_F = (32.0, RETURN_AIR_RANGE_F[1])  # °F: the reward band and the constraint lie where supply
                                  # air can be: above freezing water, at most the hottest return air allowed
MAX_POWER_SCALE_KW = 1e6          # kW: the power term's scale w_0 in p = (w / w_0 + 1)^-1 (paper §3.2: 1000)


@dataclass(frozen=True)
class PlantConfig:
    """The chiller plant and the building's air side. Defaults are our calibration.

    The calibration makes the paper's problem exist (each property is a test in
    ``tests/test_sim.py``): one chiller can hold the building (n_d = 1), none
    cannot, a second one costs power, and every start costs energy.
    """

    n_chillers: int = 2                     # paper §5.2: "RL agents can control two chillers"
    step_s: float = 300.0                   # paper §3.2: a step is five minutes
    setpoint_min_f: float = 38.0            # paper §5.2: setpoints in 38..46 °F
    setpoint_max_f: float = 46.0            # paper §5.2; below return_air_f (the water must cool the air)
    # -- chilled-water loop ------------------------------------------------
    loop_heat_capacity_kj_per_f: float = 150_000.0  # ~64 m³ of water and pipe (4.186 kJ/kg/K / 1.8)
    # -- AHU coil and air side ---------------------------------------------
    return_air_f: float = 75.0              # building return air: the bound of the supply temperature;
                                            # in RETURN_AIR_RANGE_F (50..100 °F)
    coil_full_duty_water_f: float = 52.0    # water colder than this lets the coil meet the full demand;
                                            # 32 °F .. return_air_f
    coil_approach_f: float = 4.8            # supply air above chilled water at zero load; at most
                                            # return_air_f - coil_full_duty_water_f (23 °F), else the supply
                                            # air would pass the return air that bounds it
    coil_approach_f_per_kw: float = 0.008   # approach grows with load: 8 °F at 400 kW, 13.6 °F at 1,100 kW;
                                            # with the scenario's largest demand, the same bound
                                            # (validate_configs)
    supply_lag_s: float = 600.0             # time constant of the AHU supply temperature (air + coil mass)
    # -- chillers (DOE-2 electric EIR model) ---------------------------------
    rated_capacity_kw: float = 1200.0       # Q_ref at 6.67 °C leaving water, 29.4 °C entering condenser
    rated_cop: float = 5.5                  # COP_ref of the DOE-2 Centrifugal/5.50COP curves
    min_unloading_kw: float = 240.0         # 20 % of Q_ref (DOE-2 PLRMinUnl):
                                            # below it the chiller false-loads
    aux_kw_per_chiller: float = 45.0        # chilled- and condenser-water pumps and tower fan
                                            # per running chiller
    # -- start-up (see plant_preset("realistic") for manufacturers' values) ----
    startup_energy_kwh: float = 50.0        # kWh per start; >= 10 min of one chiller at its heaviest
                                            # (~47 kWh)
    prestart_s: float = 0.0                 # s after a start: pumps and oil pre-run, auxiliaries on,
                                            # no cooling yet
    soft_load_s: float = 60.0               # s: capacity then rises linearly from 0 to full (may span steps);
                                            # 60 s is our calibration
                                            # (rapid cycling possible, as in paper Fig. 5)
    min_start_to_start_s: float = 0.0       # s: anti-recycle, a start within this time of the last start
                                            # is held
    min_stop_to_start_s: float = 0.0        # s: anti-recycle, a start within this time of the last stop
                                            # is held
    condenser_offset_f: float = 5.0         # entering condenser water = outdoor dry bulb + 5 °F
                                            # (85 °F at 80 °F); 0..MAX_CONDENSER_OFFSET_F (30 °F)
    # DOE-2 "Centrifugal/5.50COP" curves (EnergyPlus datasets), temperatures in °C:
    # f(x, y) = c0 + c1 x + c2 x² + c3 y + c4 y² + c5 x y, x = leaving chilled water, y = entering condenser.
    # CAPFT and EIRFT must be > 0 over the operating range: setpoint_min_f..setpoint_max_f x the condenser
    # water of the default dry bulb (80 °F) +- the largest amplitude a reset allows (30 °F) +
    # condenser_offset_f (55..115 °F by default; validate_configs repeats the check for the scenario in use);
    # EIRFPLR > 0 for PLR in 0..max(1, min_unloading_kw / the least capacity there) (curve_ranges).
    capft: tuple = (0.257896, 0.0389016, -0.00021708, 0.0468684, -0.00094284, -0.00034344)
    eirft: tuple = (0.933884, -0.058212, 0.00450036, 0.00243, 0.000486, -0.001215)
    eirfplr: tuple = (0.222903, 0.313387, 0.463710)  # g(PLR) = c0 + c1 PLR + c2 PLR²

    def __post_init__(self):
        f = "PlantConfig."
        checks.check_integer(f + "n_chillers", self.n_chillers, 1, MAX_CHILLERS)
        checks.check_number(f + "step_s", self.step_s, MIN_STEP_S, MAX_STEP_S, unit=" s")
        # water freezes below
        checks.check_number(f + "setpoint_min_f", self.setpoint_min_f, 32.0, unit=" °F")
        checks.check_number(f + "return_air_f", self.return_air_f, *RETURN_AIR_RANGE_F, unit=" °F")
        checks.check(checks.is_real(self.setpoint_max_f) and 32.0 <= self.setpoint_max_f < self.return_air_f,
               f"PlantConfig.setpoint_max_f must be a finite number >= 32 °F and < return_air_f "
               f"({self.return_air_f:g} °F), got {self.setpoint_max_f!r}")
        checks.check(self.setpoint_min_f < self.setpoint_max_f,
               f"PlantConfig setpoint range must have setpoint_min_f < setpoint_max_f, "
               f"got {self.setpoint_min_f}..{self.setpoint_max_f}")
        checks.check_number(f + "coil_full_duty_water_f", self.coil_full_duty_water_f, 32.0, unit=" °F")
        checks.check(self.coil_full_duty_water_f < self.return_air_f
                     and self.setpoint_max_f < self.return_air_f,
               f"PlantConfig.coil_full_duty_water_f ({self.coil_full_duty_water_f}) and setpoint_max_f "
               f"({self.setpoint_max_f}) must be below return_air_f ({self.return_air_f})")
        for name, most, unit in (("loop_heat_capacity_kj_per_f", MAX_LOOP_HEAT_CAPACITY_KJ_PER_F, " kJ/°F"),
                                 ("supply_lag_s", MAX_LAG_S, " s"),
                                 ("rated_capacity_kw", MAX_CAPACITY_KW, " kW"),
                                 ("rated_cop", CARNOT_COP_REF, "")):
            least, low_open = (MIN_RATED_COP, False) if name == "rated_cop" else (0.0, True)
            checks.check_number(f + name, getattr(self, name), least, most, low_open=low_open, unit=unit,
                                why="Carnot's COP at the curves' reference temperatures is the most"
                                    if name == "rated_cop" else "")
        # bounded in validate_configs
        checks.check_number(f + "coil_approach_f_per_kw", self.coil_approach_f_per_kw, 0.0)
        checks.check_number(f + "aux_kw_per_chiller", self.aux_kw_per_chiller, 0.0, self.rated_capacity_kw,
                            unit=" kW",
                            why="at most rated_capacity_kw: pumps and fans draw less than the cooling")
        checks.check_number(f + "startup_energy_kwh", self.startup_energy_kwh, 0.0,
                            self.rated_capacity_kw * STARTUP_ENERGY_MAX_H, unit=" kWh",
                            why="at most an hour of rated_capacity_kw")
        coil_span = self.return_air_f - self.coil_full_duty_water_f
        checks.check(checks.is_real(self.coil_approach_f) and 0.0 <= self.coil_approach_f <= coil_span,
               f"PlantConfig.coil_approach_f must be a finite number >= 0 °F and <= return_air_f - "
               f"coil_full_duty_water_f = {coil_span:g} °F (else the supply air passes the return air "
               f"that bounds it), got {self.coil_approach_f!r}")
        checks.check_number(f + "condenser_offset_f", self.condenser_offset_f, 0.0, MAX_CONDENSER_OFFSET_F,
                            unit=" °F")
        checks.check_number(f + "min_unloading_kw", self.min_unloading_kw, 0.0, self.rated_capacity_kw,
                            unit=" kW")
        for name in START_UP_FIELDS:
            checks.check_number(f + name, getattr(self, name), 0.0, MAX_START_UP_S, unit=" s")
        for name, size in (("capft", 6), ("eirft", 6), ("eirfplr", 3)):
            curve = getattr(self, name)
            checks.check(isinstance(curve, (tuple, list)) and len(curve) == size
                         and all(checks.is_real(c) for c in curve),
                   f"PlantConfig.{name} must be {size} finite curve coefficients, got {curve!r}")
            # a list (e.g. from JSON) -> tuple
            object.__setattr__(self, name, tuple(float(c) for c in curve))
        check_curves(self, DEFAULT_DRY_BULB_F, "the default dry bulb")


# °F, ScenarioConfig.dry_bulb_mean_f's default: PlantConfig checks its curves there
DEFAULT_DRY_BULB_F = 80.0


def _quadratic_min(a, b, c, low, high) -> float:
    """min of a + b t + c t² over low <= t <= high (ends, and the vertex if it is inside)."""
    values = [a + b * low + c * low * low, a + b * high + c * high * high]
    if c > 0.0 and low < -b / (2.0 * c) < high:
        values.append(a - b * b / (4.0 * c))
    return min(values)


def biquadratic_min(coefficients, x_range, y_range) -> float:
    """The least value of f(x, y) = c0 + c1 x + c2 x² + c3 y + c4 y² + c5 x y over a rectangle, exactly:
    at a fixed x, f is a quadratic in y whose least value over y_range is one of its ends or its vertex,
    so the minimum is on the rectangle's edges or at its interior stationary point."""
    c0, c1, c2, c3, c4, c5 = coefficients
    (x0, x1), (y0, y1) = x_range, y_range
    values = [_quadratic_min(c0 + c3 * y + c4 * y * y, c1 + c5 * y, c2, x0, x1) for y in (y0, y1)]
    values += [_quadratic_min(c0 + c1 * x + c2 * x * x, c3 + c5 * x, c4, y0, y1) for x in (x0, x1)]
    det = 4.0 * c2 * c4 - c5 * c5
    if det != 0.0:                                  # grad f = 0: [2 c2, c5; c5, 2 c4] (x, y) = -(c1, c3)
        x, y = (-2.0 * c4 * c1 + c5 * c3) / det, (-2.0 * c2 * c3 + c5 * c1) / det
        if x0 < x < x1 and y0 < y < y1:
            values.append(c0 + c1 * x + c2 * x * x + c3 * y + c4 * y * y + c5 * x * y)
    return min(values)


def curve_ranges(plant: PlantConfig, dry_bulb_mean_f: float) -> tuple:
    """(setpoint range, condenser range) in °F over which the plant's curves must be positive: the setpoints,
    and the dry bulb mean +- MAX_DRY_BULB_AMPLITUDE_F (the largest amplitude a reset allows) + the offset."""
    condenser = (dry_bulb_mean_f - MAX_DRY_BULB_AMPLITUDE_F + plant.condenser_offset_f,
                 dry_bulb_mean_f + MAX_DRY_BULB_AMPLITUDE_F + plant.condenser_offset_f)
    return (plant.setpoint_min_f, plant.setpoint_max_f), condenser


def check_curves(plant: PlantConfig, dry_bulb_mean_f: float, where: str) -> None:
    """ValueError naming the curve unless CAPFT and EIRFT are > 0 over :func:`curve_ranges` and EIRFPLR over
    PLR 0..max(1, min_unloading_kw / the least capacity):
    a zero or negative capacity or power is no chiller."""
    setpoints, condenser = curve_ranges(plant, dry_bulb_mean_f)
    x_c, y_c = tuple(map(_f_to_c, setpoints)), tuple(map(_f_to_c, condenser))
    span = (f"over setpoints {setpoints[0]:g}..{setpoints[1]:g} °F x entering condenser water "
            f"{condenser[0]:g}..{condenser[1]:g} °F ({where} {dry_bulb_mean_f:g} °F +- "
            f"{MAX_DRY_BULB_AMPLITUDE_F:g} °F + condenser_offset_f)")
    least = {}
    for name in ("capft", "eirft"):
        least[name] = biquadratic_min(getattr(plant, name), x_c, y_c)
        checks.check(least[name] > 0.0, f"PlantConfig.{name} must be > 0 {span}; its least value there is "
                                  f"{least[name]:.4g}")
    top = max(1.0, plant.min_unloading_kw / (plant.rated_capacity_kw * least["capft"]))
    g = _quadratic_min(*plant.eirfplr, 0.0, top)
    checks.check(g > 0.0, f"PlantConfig.eirfplr must be > 0 for part-load ratios 0..{top:.3g}; "
                    f"its least value there is {g:.4g}")


@dataclass(frozen=True)
class ScenarioConfig:
    """Building load and weather over an episode (paper §5.2)."""

    episode_steps: int = 144                # paper §5.2: 12 h of 5-minute steps
    velocity_mean_m_s: float = 4.0          # our choice: inlet velocity swings 2..6 m/s
    velocity_amplitude_m_s: float = 2.0     # paper §5.2: "fixed amplitude of 2 m/s"
    velocity_period_min: float = 400.0      # paper §5.2
    dry_bulb_mean_f: float = 80.0           # our choice: a summer day
    dry_bulb_amplitude_min_f: float = 1.0   # paper §5.2: amplitude from 1 ...
    dry_bulb_amplitude_max_f: float = 10.0  # ... to 10 °F
    dry_bulb_period_min: float = 200.0      # paper §5.2
    load_base_kw: float = 150.0             # heat not carried by the inlet flow (lights, envelope);
                                            # each load term is in 0..MAX_LOAD_KW (100 MW)
    load_kw_per_m_s: float = 140.0          # building heat per m/s of load inlet velocity
    load_kw_per_f: float = 10.0             # extra heat per °F of dry bulb above its mean

    def __post_init__(self):
        f = "ScenarioConfig."
        checks.check_integer(f + "episode_steps", self.episode_steps, 1, MAX_EPISODE_STEPS)
        checks.check_number(f + "velocity_amplitude_m_s", self.velocity_amplitude_m_s, 0.0, unit=" m/s")
        checks.check_number(f + "velocity_mean_m_s", self.velocity_mean_m_s, high=MAX_VELOCITY_M_S,
                            unit=" m/s")
        checks.check(self.velocity_mean_m_s >= self.velocity_amplitude_m_s,
               "ScenarioConfig.velocity_mean_m_s must be >= velocity_amplitude_m_s (no negative flow)")
        for name in ("velocity_period_min", "dry_bulb_period_min"):
            checks.check_number(f + name, getattr(self, name), 0.0, low_open=True, unit=" min")
        checks.check_number(f + "dry_bulb_mean_f", self.dry_bulb_mean_f, *DRY_BULB_RANGE_F, unit=" °F")
        for name in ("dry_bulb_amplitude_min_f", "dry_bulb_amplitude_max_f"):
            checks.check_number(f + name, getattr(self, name), 0.0, MAX_DRY_BULB_AMPLITUDE_F, unit=" °F")
        checks.check(self.dry_bulb_amplitude_min_f <= self.dry_bulb_amplitude_max_f,
               f"ScenarioConfig dry-bulb amplitude range must satisfy 0 <= min <= max, got "
               f"{self.dry_bulb_amplitude_min_f}..{self.dry_bulb_amplitude_max_f}")
        for name in ("load_base_kw", "load_kw_per_m_s", "load_kw_per_f"):
            checks.check_number(f + name, getattr(self, name), 0.0, MAX_LOAD_KW)   # kW, kW per m/s, kW per °F


@dataclass(frozen=True)
class RewardConfig:
    """The task reward R(t) of paper §3.2 with the constants of §5.3.

    R = alpha_h h^lambda_h - alpha_o 1(n_e != n_d) + alpha_p p^lambda_p - alpha_c c^lambda_c
    """

    alpha_h: float = 30.0       # paper §5.3: weight of the balance (entropy) term
    lambda_h: float = 5.0       # paper §5.3; in (0, MAX_LAMBDA_UNIT = 100]
    alpha_o: float = 25.0       # paper §5.3: penalty when n_e != n_d
    alpha_p: float = 4.0        # paper §5.3: weight of the power term
    lambda_p: float = 2.0       # paper §5.3; in (0, MAX_LAMBDA_UNIT = 100]
    alpha_c: float = 2.0        # paper §5.3: weight of the temperature term
    lambda_c: float = 2.0       # paper §5.3; in (0, MAX_LAMBDA_C = 10]: c (°F) ** lambda_c stays finite
    n_desired: int = 1          # paper §5.2: n_d = 1, one chiller on at all times
    band_low_f: float = 53.0    # paper §5.3: v_lower used in the reward
    band_high_f: float = 57.0   # paper §5.3: v_upper used in the reward
    constraint_low_f: float = 50.0   # paper §5.2: evaluation constraint
    constraint_high_f: float = 60.0  # paper §5.2
    power_scale_kw: float = 1000.0   # paper §3.2: p = (w / 1000 + 1)^-1

    def __post_init__(self):
        f = "RewardConfig."
        for name in ("alpha_h", "alpha_o", "alpha_p", "alpha_c"):
            checks.check_number(f + name, getattr(self, name), 0.0, MAX_REWARD_WEIGHT)
        for name in ("lambda_h", "lambda_p"):   # h and p are in [0, 1]: any power is finite
            checks.check_number(f + name, getattr(self, name), 0.0, MAX_LAMBDA_UNIT, low_open=True)
        checks.check_number(f + "power_scale_kw", self.power_scale_kw, 0.0, MAX_POWER_SCALE_KW, low_open=True,
                            unit=" kW")
        checks.check_number(f + "lambda_c", self.lambda_c, 0.0, MAX_LAMBDA_C, low_open=True)
        # and <= PlantConfig.n_chillers (validate_configs)
        checks.check_integer(f + "n_desired", self.n_desired, 0, MAX_CHILLERS)
        for name in ("band_low_f", "band_high_f", "constraint_low_f", "constraint_high_f"):
            checks.check_number(f + name, getattr(self, name), *TEMPERATURE_RANGE_F, unit=" °F")
        checks.check(self.band_low_f < self.band_high_f,
               f"RewardConfig reward band needs band_low_f < band_high_f, "
               f"got {self.band_low_f}..{self.band_high_f}")
        checks.check(self.constraint_low_f < self.constraint_high_f,
               f"RewardConfig constraint needs constraint_low_f < constraint_high_f, "
               f"got {self.constraint_low_f}..{self.constraint_high_f}")


# The RewardConfig fields a --reward KEY=VALUE may change (reproduce.py, hvac_hrl.py, gym_env.py), parsed
# once, here; n_desired has its own flag
REWARD_FIELDS = tuple(f.name for f in fields(RewardConfig) if f.name != "n_desired")


def reward_overrides(items, n_desired: int = 1) -> dict:
    """``--reward KEY=VALUE`` items (a list of strings) -> {field: float}, checked before any work.

    KEY is a field of ``RewardConfig`` (:data:`REWARD_FIELDS`; n_desired has its own flag,
    --n-desired) and VALUE a number; the whole config is then built, so a value out of the field's
    range (NaN, a negative weight) raises ``RewardConfig``'s ValueError naming the field and its range.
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
                             f"{', '.join(REWARD_FIELDS)}"
                             + (" (n_desired: use --n-desired)" if key == "n_desired" else ""))
        if key in changes:
            raise ValueError(f"--reward: RewardConfig.{key} is given twice")
        try:
            changes[key] = float(text)
        except ValueError:
            raise ValueError(f"--reward: RewardConfig.{key} must be a number, got {text!r}") from None
    RewardConfig(n_desired=n_desired, **changes)    # the config's own range checks, naming the field
    return changes


PLANT_PRESETS = ("paper", "realistic")


def plant_preset(name: str) -> PlantConfig:
    """A named plant: ``"paper"`` or ``"realistic"`` (:data:`PLANT_PRESETS`).

    * ``"paper"`` is ``PlantConfig()``, our calibration: a start costs its
      energy and a 1-minute ramp, and nothing stops a chiller from restarting
      5 minutes after it last started; rapid cycling is physically possible, as
      in the paper's Fig. 5 (DMPO toggling a chiller every 5 minutes).
    * ``"realistic"`` has the start-up sequence and anti-recycle timers of
      large centrifugal chillers' own controllers, from the manufacturers'
      manuals (compiled with page numbers in ``docs/startup_sources.md``).
      Trane's 3 "free starts" (the start-to-start timer applies only after 3
      rapid starts) are not modelled: the timer always applies.
    """
    if name == "paper":
        return PlantConfig()
    if name == "realistic":
        return PlantConfig(
            # Pre-start: condenser pump +5 s, water flow proven >= 30 s, oil pressure proven >= 15 s,
            # compressor 10 s later: ~60 s from the start command at the fastest (Carrier 19XRV
            # Start-Up, Operation and Maintenance Instructions, control timing sequence Fig. 15, p. 52;
            # York YT starting sequence: 30 s oil pre-run, Fig. 18, p. 30).
            prestart_s=60.0,
            # Soft-load: Trane CH530 "Capacity Control Softload Time" default 10 min (CH530 manual,
            # Machine Protection and Adaptive Control, p. 75; settable 0-120 min, RTHD-SVX02H-EN p. 73).
            # Trane filters the setpoint; we model a linear rise of capacity over the same 10 min.
            soft_load_s=600.0,
            # Restart inhibit, start-to-start: Trane default 20 min, adjustable 10-30 (CDHF-SVU01C-EN
            # p. 80, "Restart Inhibit"; CVGF manual p. 21, "Short-Cycling Protection"); Carrier 19XR/19XRV
            # 15 min (19XR SOM p. 44; 19XRV SOM p. 51); York YK/YT anti-recycle 30 min from compressor start.
            min_start_to_start_s=1200.0,
            # Stop-to-start: Carrier PIC 5+ 2 min (PIC 5+ IOM, normal start-up timing, Fig. 36, p. 64);
            # 1 min on the 19XR/19XRV PIC II (19XR SOM p. 44). Shorter than a step: it only forbids a
            # restart inside the step of a stop, which the 5-minute steps cannot express anyway.
            min_stop_to_start_s=120.0,
            # No manufacturer or standard gives a start-up energy (docs/startup_sources.md): ours is kept.
            startup_energy_kwh=PlantConfig.startup_energy_kwh,
        )
    raise ValueError(f"unknown plant preset {name!r}; the presets are {list(PLANT_PRESETS)}")


# ---------------------------------------------------------------------------
# Scenario: load inlet velocity, dry bulb, building demand
# ---------------------------------------------------------------------------
# the columns of the episode draws
RESET_OPTIONS = ("velocity_phase", "dry_bulb_amplitude_f", "dry_bulb_phase")
VELOCITY_PHASE, DRY_BULB_AMPLITUDE, DRY_BULB_PHASE = range(3)                  # their indices


def draw_scenario(rng: np.random.Generator, cfg: ScenarioConfig, num_envs: int = 1) -> np.ndarray:
    """Episode draws, (B, 3): velocity phase (rad), dry-bulb amplitude (°F), dry-bulb phase (rad).

    Building b's three draws come from the generator in that order, so a batch
    of one drawn from seed s equals a single env reset with seed s.
    """
    u = rng.uniform(size=(num_envs, 3))
    low, high = cfg.dry_bulb_amplitude_min_f, cfg.dry_bulb_amplitude_max_f
    return np.stack([2 * np.pi * u[:, 0], low + (high - low) * u[:, 1], 2 * np.pi * u[:, 2]], axis=1)


def episode_waves(params: np.ndarray, cfg: ScenarioConfig):
    """sin and cos of each episode's two phases, the dry-bulb ones times its amplitude: 4 x (B,)."""
    velocity_phase, amplitude, dry_bulb_phase = (params[:, VELOCITY_PHASE], params[:, DRY_BULB_AMPLITUDE],
                                                 params[:, DRY_BULB_PHASE])
    return (np.sin(velocity_phase), np.cos(velocity_phase),
            amplitude * np.sin(dry_bulb_phase), amplitude * np.cos(dry_bulb_phase))


def time_waves(minutes, cfg: ScenarioConfig):
    """sin and cos of how far each wave has turned after ``minutes``: 4 values (or arrays)."""
    v = (2 * np.pi / cfg.velocity_period_min) * np.asarray(minutes, dtype=float)
    d = (2 * np.pi / cfg.dry_bulb_period_min) * np.asarray(minutes, dtype=float)
    return np.sin(v), np.cos(v), np.sin(d), np.cos(d)


def scenario_values(waves0, waves_t, cfg: ScenarioConfig):
    """The scenario at one time from the episode's phases and the time's turn (paper §5.2).

    velocity = 4 + 2 sin(phi_v + 2 pi t / 400 min)                 m/s
    dry bulb = 80 + A sin(phi_d + 2 pi t / 200 min),  A ~ U(1, 10)  °F
    demand   = 150 + 140 * velocity + 10 * (dry bulb - 80)          kW ("a weighted function of both", §5)

    The sines come by angle addition, sin(a + b) = sin a cos b + cos a sin b,
    so a step needs no trigonometry. Works on floats and arrays alike.

    Args:
        waves0: :func:`episode_waves` (building values).
        waves_t: :func:`time_waves` at the time.
    Returns:
        velocity (m/s), dry bulb (°F), demand (kW), and the observed waves
        (sin and cos of the velocity phase, A sin and A cos of the dry-bulb phase).
    """
    sin_v0, cos_v0, a_sin_d0, a_cos_d0 = waves0
    sin_v, cos_v, sin_d, cos_d = waves_t
    velocity_sin = sin_v0 * cos_v + cos_v0 * sin_v
    velocity_cos = cos_v0 * cos_v - sin_v0 * sin_v
    dry_bulb_rise = a_sin_d0 * cos_d + a_cos_d0 * sin_d
    dry_bulb_cos = a_cos_d0 * cos_d - a_sin_d0 * sin_d
    velocity = cfg.velocity_mean_m_s + cfg.velocity_amplitude_m_s * velocity_sin
    demand = cfg.load_base_kw + cfg.load_kw_per_m_s * velocity + cfg.load_kw_per_f * dry_bulb_rise
    return (velocity, cfg.dry_bulb_mean_f + dry_bulb_rise, demand,
            (velocity_sin, velocity_cos, dry_bulb_rise, dry_bulb_cos))


def scenario_at(params: np.ndarray, minutes, cfg: ScenarioConfig):
    """Load inlet velocity (m/s), outdoor dry bulb (°F) and building demand (kW) over time.

    Args:
        params: (B, 3) episode draws from :func:`draw_scenario`.
        minutes: time since the episode start in minutes, scalar or (T, 1).
    Returns:
        (velocity_m_s, dry_bulb_f, demand_kw), each (B,) or (T, B).
    """
    return scenario_values(episode_waves(params, cfg), time_waves(minutes, cfg), cfg)[:3]


# ---------------------------------------------------------------------------
# Chiller performance (DOE-2 electric EIR model)
# ---------------------------------------------------------------------------
def condenser_terms(condenser_f, cfg: PlantConfig):
    """The parts of CAPFT and EIRFT that depend only on the condenser temperature.

    A biquadratic f(x, y) = c0 + c1 x + c2 x² + c3 y + c4 y² + c5 x y is, at a
    fixed condenser temperature y, the quadratic a(y) + b(y) x + c2 x² in the
    chilled-water temperature x. This returns (a, b) for Q_ref * CAPFT and for
    EIRFT / COP_ref, so a step only evaluates the quadratic in the setpoint.
    """
    y = _f_to_c(condenser_f)
    cap, eir, q_ref = cfg.capft, cfg.eirft, cfg.rated_capacity_kw
    return (q_ref * (cap[0] + (cap[3] + cap[4] * y) * y), q_ref * (cap[1] + cap[5] * y),
            (eir[0] + (eir[3] + eir[4] * y) * y) / cfg.rated_cop, (eir[1] + eir[5] * y) / cfg.rated_cop)


def curves_at(setpoint_f, terms, cfg: PlantConfig):
    """Available capacity Q_avail and full-load electric power P_full (kW) at a setpoint.

    Q_avail = Q_ref * CAPFT(T_chw, T_cond) and P_full = Q_avail * EIRFT(T_chw, T_cond) / COP_ref
    (DOE-2 electric EIR, curve temperatures in °C), with ``terms`` from
    :func:`condenser_terms`. Any broadcastable shapes.
    """
    x = _f_to_c(setpoint_f)
    cap_a, cap_b, eir_a, eir_b = terms
    capacity = cap_a + (cap_b + (cfg.rated_capacity_kw * cfg.capft[2]) * x) * x
    return capacity, capacity * (eir_a + (eir_b + (cfg.eirft[2] / cfg.rated_cop) * x) * x)


def chiller_curves(setpoint_f, condenser_f, cfg: PlantConfig):
    """(Q_avail, P_full) in kW of one chiller at a setpoint and condenser temperature (°F)."""
    return curves_at(setpoint_f, condenser_terms(condenser_f, cfg), cfg)


def compressor_power_kw(cooling_kw, capacity_kw, full_load_kw, cfg: PlantConfig, maximum=np.maximum):
    """P_comp = P_full * EIRFPLR(PLR), PLR = max(Q, Q_min) / Q_avail, of a running compressor.

    Below the minimum unloading duty Q_min the chiller false-loads (DOE-2), so it
    draws what it draws at Q_min; this keeps power monotone in the setpoint and
    the condenser temperature at every load (invariant I5). ``maximum`` is
    ``np.maximum`` for arrays, the builtin ``max`` for floats (see :class:`ElementwiseOps`).
    """
    plr = maximum(cooling_kw, cfg.min_unloading_kw) / capacity_kw
    c = cfg.eirfplr
    return full_load_kw * (c[0] + (c[1] + c[2] * plr) * plr)


def part_load_power_kw(cooling_kw, capacity_kw, full_load_kw, cfg: PlantConfig, maximum=np.maximum):
    """P = P_full * EIRFPLR(PLR) + P_aux for a running chiller (see :func:`compressor_power_kw`)."""
    return compressor_power_kw(cooling_kw, capacity_kw, full_load_kw, cfg, maximum) + cfg.aux_kw_per_chiller


def chiller_capacity_kw(setpoint_f, condenser_f, cfg: PlantConfig):
    """Available cooling capacity of one chiller, kW (see :func:`chiller_curves`).

    Kept for reference, not used by the simulator (the kernel computes both curves at once with
    :func:`curves_at`): the calibration tests (tests/test_sim.py, invariants I1-I7) state the chiller's
    rating in these words."""
    return chiller_curves(setpoint_f, condenser_f, cfg)[0]


def chiller_power_kw(cooling_kw, setpoint_f, condenser_f, cfg: PlantConfig):
    """Electric power of one running chiller delivering ``cooling_kw``, auxiliaries included, kW.

    Kept for reference, like :func:`chiller_capacity_kw`: the calibration tests use it."""
    capacity, full_load = chiller_curves(setpoint_f, condenser_f, cfg)
    return part_load_power_kw(cooling_kw, capacity, full_load, cfg)


# ---------------------------------------------------------------------------
# Chiller start-up: what the chiller's own controller does after a start command
# ---------------------------------------------------------------------------
def _lost_capacity_s(tau_s, cfg: PlantConfig) -> float:
    """Full-capacity seconds missing in the first ``tau_s`` seconds after a start.

    The capacity fraction is f(t) = 0 during the pre-start delay P, then rises
    linearly over the soft-load time L: f(t) = (t - P) / L, then 1. This is the
    integral of 1 - f from 0 to tau: min(tau, P) + u - u² / (2L), u = min(max(tau - P, 0), L).
    """
    u = min(max(tau_s - cfg.prestart_s, 0.0), cfg.soft_load_s)
    ramp = u - u * u / (2.0 * cfg.soft_load_s) if cfg.soft_load_s > 0.0 else 0.0
    return min(tau_s, cfg.prestart_s) + ramp


def start_up_steps(cfg: PlantConfig) -> int:
    """K, the number of steps after a start that lack capacity: ceil((prestart_s + soft_load_s) / step_s)."""
    return math.ceil((cfg.prestart_s + cfg.soft_load_s) / cfg.step_s)


def start_up_profile(cfg: PlantConfig) -> tuple:
    """Two lists of K + 1 floats, index k = whole steps since the start (0 in the step of the start):

    capacity_fraction[k]   = mean of f(t) over step k = 1 - (lost(k+1) - lost(k)) / dt, the share of
                             Q_avail the chiller can deliver in that step (see :func:`_lost_capacity_s`);
    compressor_fraction[k] = share of step k after the pre-start delay, when the compressor runs.

    The last entries are 1.0: from step K on the chiller runs at full capacity.
    With the default plant (P = 0, L = 60 s) this is the ramp of the paper-calibrated
    plant: capacity_fraction = [1 - 60 / (2 * 300), 1] = [0.9, 1.0].
    """
    dt = cfg.step_s
    steps = range(start_up_steps(cfg) + 1)
    capacity = [1.0 - (_lost_capacity_s((k + 1) * dt, cfg) - _lost_capacity_s(k * dt, cfg)) / dt
                for k in steps]
    compressor = [1.0 - min(max(cfg.prestart_s - k * dt, 0.0), dt) / dt for k in steps]
    return capacity, compressor


# ---------------------------------------------------------------------------
# Elementwise helpers: the only thing that differs between floats and arrays
# ---------------------------------------------------------------------------
def _xlogx_array(p):
    return p * np.log(np.maximum(p, 1e-300))  # 0 log 0 = 0


def _xlogx_float(p):
    return p * math.log(p) if p > 0.0 else 0.0


@dataclass(frozen=True)
class ElementwiseOps:
    """Elementwise minimum, maximum, x log x and where for building values of one kind."""

    minimum: object
    maximum: object
    xlogx: object
    where: object   # where(condition, if_true, if_false)


def _where_float(condition, if_true, if_false):
    return if_true if condition else if_false


ARRAY_OPS = ElementwiseOps(np.minimum, np.maximum, _xlogx_array, np.where)  # building values are (B,) arrays
# building values are Python floats
FLOAT_OPS = ElementwiseOps(min, max, _xlogx_float, _where_float)


# ---------------------------------------------------------------------------
# The task reward (paper §3.2)
# ---------------------------------------------------------------------------
def _entropy(on_time, ops: ElementwiseOps):
    """Normalized entropy of a list of n on-time building values (see :func:`balance_entropy`)."""
    n = len(on_time)
    if n < 2:
        return 0.0 * on_time[0]
    share = 1.0 / ops.maximum(sum(on_time), 1)
    return sum(ops.xlogx(on * share) for on in on_time) * (-1.0 / math.log(n))


def _reward_terms(enabled, on_time, power_kw, temperature_f, reward: RewardConfig,
                  ops: ElementwiseOps) -> dict:
    """R(t)'s four terms from per-chiller lists of building values (the kernel of :func:`reward_terms`)."""
    p = 1.0 / (power_kw * (1.0 / reward.power_scale_kw) + 1.0)
    c = ops.maximum(0.0, ops.maximum(temperature_f - reward.band_high_f, reward.band_low_f - temperature_f))
    return {
        "balance": reward.alpha_h * _entropy(on_time, ops) ** reward.lambda_h,   # alpha_h h^lambda_h
        "onoff": -reward.alpha_o * (sum(enabled) != reward.n_desired),          # -alpha_o 1(n_e != n_d)
        "power": reward.alpha_p * p ** reward.lambda_p,                          # alpha_p p^lambda_p
        "temperature": -reward.alpha_c * c ** reward.lambda_c,                   # -alpha_c c^lambda_c
    }


def _columns(per_chiller: np.ndarray) -> list:
    """(..., n) array -> list of n arrays of shape (...)."""
    per_chiller = np.asarray(per_chiller)
    return [per_chiller[..., i] for i in range(per_chiller.shape[-1])]


def balance_entropy(on_time_steps) -> np.ndarray:
    """Normalized entropy h of the chillers' cumulative on-time shares, (..., n) -> (...).

    h = -(1 / log n) sum_i p_i log p_i with p_i = on_i / sum_j on_j. The paper
    prints sum_{j != i} in the denominator; that is a typo (with it, equal use
    would give p_i = 1 and zero entropy). h = 0 while fewer than two chillers
    have run (0 log 0 = 0), and for a plant of one chiller.
    """
    return np.asarray(_entropy(_columns(on_time_steps), ARRAY_OPS), dtype=float)


def reward_terms(enabled, on_time_steps, power_kw, temperature_f, reward: RewardConfig) -> dict:
    """The four weighted terms of R(t) (paper §3.2), signs included; they sum to the reward.

    All inputs describe the state after the step: enabled (B, n) bool,
    on_time_steps (B, n) counting this step, power_kw (B,) averaged over the
    step with start-up included, temperature_f (B,) at its end.

    Returns a dict of (B,) arrays:
        balance      =  alpha_h * h ** lambda_h
        onoff        = -alpha_o * 1(n_e != n_d)
        power        =  alpha_p * p ** lambda_p,  p = (w / 1000 + 1) ** -1
        temperature  = -alpha_c * c ** lambda_c,  c = max(0, T - 57, 53 - T)
    """
    terms = _reward_terms(_columns(enabled), _columns(on_time_steps), np.asarray(power_kw, dtype=float),
                          np.asarray(temperature_f, dtype=float), reward, ARRAY_OPS)
    shape = np.shape(power_kw)
    return {key: np.broadcast_to(np.asarray(value, dtype=float), shape).copy()
            for key, value in terms.items()}


# ---------------------------------------------------------------------------
# The plant: state and one step, for floats or (B,) arrays
# ---------------------------------------------------------------------------
OBS_SCENARIO = ("time_fraction", "demand", "dry_bulb", "velocity_phase_sin", "velocity_phase_cos",
                "dry_bulb_wave_sin", "dry_bulb_wave_cos")
OBS_NAMES_FIXED = OBS_SCENARIO + ("temperature", "chilled_water", "power", "n_enabled_fraction")
OBS_PER_CHILLER = ("enabled", "on_time_fraction", "since_switch", "setpoint", "since_start", "lockout")
SINCE_SWITCH_CAP_H = 4.0   # the observed time since a chiller last switched saturates at 4 h
MIN_COMPRESSOR_SHARE = 1e-12  # guards Q / share in a step that is all pre-start (then Q = 0 and P_comp = 0)


def observation_names(n_chillers: int) -> list:
    """Name of each observation index, in order (units in the ChillerPlantEnv docstring)."""
    return list(OBS_NAMES_FIXED) + [f"{name}_{i}" for name in OBS_PER_CHILLER for i in range(n_chillers)]


def setpoint_map(plant: PlantConfig) -> tuple:
    """(midpoint, half-range) in °F of the linear map from a setpoint action in [-1, 1] to °F."""
    return (0.5 * (plant.setpoint_min_f + plant.setpoint_max_f),
            0.5 * (plant.setpoint_max_f - plant.setpoint_min_f))


class ObservationScales(NamedTuple):
    """How each observed quantity is centred and scaled to O(1), derived from the configs."""

    per_step: float            # 1 / episode_steps: time_fraction and on_time_fraction
    per_kw: float              # 1 / RewardConfig.power_scale_kw (1000 kW, paper §3.2's w / 1000):
                               # demand, power
    dry_bulb_mid_f: float      # ScenarioConfig.dry_bulb_mean_f (80 °F): dry_bulb is centred on it
    per_dry_bulb_f: float      # 1 / ScenarioConfig.dry_bulb_amplitude_max_f (10 °F): dry_bulb and its wave
    temperature_mid_f: float   # middle of the evaluation constraint 50..60 °F (55 °F)
    per_temperature_f: float   # 1 / half its width (5 °F): the temperature is ±1 at the constraints
    setpoint_mid_f: float      # middle of the setpoint range 38..46 °F (42 °F): chilled_water, setpoint
    per_setpoint_f: float      # 1 / half the setpoint range (4 °F): ±1 at its ends
    per_since_switch_s: float  # 1 / SINCE_SWITCH_CAP_H h
    since_start_per_step: float  # step_s / (prestart_s + soft_load_s):
                                 # since_start is 1 once the start-up is over
    per_lockout_s: float       # 1 / the longer lockout, 0 when there is none


def observation_scales(plant: PlantConfig, scenario: ScenarioConfig,
                       reward: RewardConfig) -> ObservationScales:
    """The :class:`ObservationScales` of a plant, scenario and reward."""
    start_up_s = plant.prestart_s + plant.soft_load_s
    longest_lockout_s = max(plant.min_start_to_start_s, plant.min_stop_to_start_s)
    setpoint_mid, setpoint_half = setpoint_map(plant)
    return ObservationScales(
        per_step=1.0 / scenario.episode_steps,
        per_kw=1.0 / reward.power_scale_kw,
        dry_bulb_mid_f=scenario.dry_bulb_mean_f,
        per_dry_bulb_f=1.0 / scenario.dry_bulb_amplitude_max_f
                       if scenario.dry_bulb_amplitude_max_f > 0 else 1.0,
        temperature_mid_f=0.5 * (reward.constraint_low_f + reward.constraint_high_f),
        per_temperature_f=1.0 / (0.5 * (reward.constraint_high_f - reward.constraint_low_f)),
        setpoint_mid_f=setpoint_mid,
        per_setpoint_f=1.0 / setpoint_half,
        per_since_switch_s=1.0 / (SINCE_SWITCH_CAP_H * 3600.0),
        since_start_per_step=plant.step_s / start_up_s if start_up_s > 0 else 1.0,
        per_lockout_s=1.0 / longest_lockout_s if longest_lockout_s > 0 else 0.0,
    )


class ScenarioStep(NamedTuple):
    """The scenario over one step (building values)."""

    velocity_m_s: object   # load inlet velocity
    dry_bulb_f: object     # outdoor dry bulb
    demand_kw: object      # building cooling demand
    condenser: tuple       # condenser_terms at the dry bulb + condenser_offset_f
    waves: tuple           # observed waves: velocity sin, cos; dry-bulb A sin, A cos


class Sequencing(NamedTuple):
    """What each chiller's own controller made of the start and stop requests of one step
    (per-chiller lists)."""

    running: list            # the chiller runs in this step (bool)
    held: list               # a start request held by an anti-recycle lockout (bool)
    started: list            # a start accepted at the beginning of this step (bool)
    stage: list              # whole steps since the last start, at most K (start_up_steps): profile index
    steps_since_start: list  # after the step, saturating at memory_steps
    steps_since_stop: list   # after the step, saturating at memory_steps


def _steps_to_cover(duration_s: float, step_s: float) -> int:
    """The fewest whole steps k with k * step_s >= duration_s (exactly, in floats)."""
    k = math.ceil(duration_s / step_s)
    while k * step_s < duration_s:
        k += 1
    while k > 0 and (k - 1) * step_s >= duration_s:
        k -= 1
    return k


class Plant:
    """State and dynamics of B plants; building values are floats when ``batched`` is False.

    State (building values; the per-chiller ones are lists of n of them):
        t_water            chilled-water loop temperature, °F
        t_supply           AHU supply (constrained) temperature, °F
        power_kw           plant power of the last step, kW
        enabled            chiller i ran in the last step (bool)
        requested, held    chiller i was asked to run in the last step; its start was held by a lockout (bool)
        capacity_fraction  chiller i's share of its capacity over the last step (start-up), 0..1
        setpoints          chiller i's setpoint in the last step, °F
        on_time            steps chiller i has run this episode
        since_switch       seconds since chiller i last switched on or off
        steps_since_start  whole steps since chiller i last started (saturates at memory_steps)
        steps_since_stop   whole steps since chiller i last stopped (saturates at memory_steps)
    """

    def __init__(self, num_envs: int, batched: bool, plant: PlantConfig, scenario: ScenarioConfig,
                 reward: RewardConfig):
        self.num_envs, self.batched = num_envs, batched
        self.ops = ARRAY_OPS if batched else FLOAT_OPS
        self.plant, self.scenario, self.reward_config = plant, scenario, reward
        n = plant.n_chillers
        self.n_chillers = n
        self.obs_dim = len(OBS_NAMES_FIXED) + len(OBS_PER_CHILLER) * n
        self.scales = observation_scales(plant, scenario, reward)
        p = plant
        self.sp_mid, self.sp_half = setpoint_map(p)
        self.lag = math.exp(-p.step_s / p.supply_lag_s)              # supply-temperature decay per step
        self.loop_kw_per_f = p.loop_heat_capacity_kj_per_f / p.step_s  # kW that moves the loop 1 °F in a step
        self.startup_kw = p.startup_energy_kwh * 3600.0 / p.step_s      # start-up energy spread over its step
        # Start-up: capacity and compressor share per whole step since a start (start_up_profile).
        capacity, compressor = start_up_profile(p)
        self.capacity_profile = np.array(capacity) if batched else capacity
        self.compressor_profile = np.array(compressor) if batched else compressor
        self.start_up_steps = len(capacity) - 1
        # A lockout of L seconds holds starts until k whole steps have passed, k dt >= L.
        self.start_lock_steps = _steps_to_cover(p.min_start_to_start_s, p.step_s)
        self.stop_lock_steps = _steps_to_cover(p.min_stop_to_start_s, p.step_s)
        # Counters saturate where nothing depends on them any more: past the start-up and both lockouts.
        self.memory_steps = max(1, self.start_up_steps, self.start_lock_steps, self.stop_lock_steps)
        # Observed columns that cannot change on this plant (a start-up inside one step; no lockouts).
        # since_start_i is 1 after any step
        self.since_start_constant = p.prestart_s + p.soft_load_s <= p.step_s
        self.lockout_constant = max(p.min_start_to_start_s, p.min_stop_to_start_s) == 0.0   # lockout_i is 0
        self.zeros, self.ones = self._full(0.0), self._full(1.0)
        self.duty_per_f = 1.0 / (p.return_air_f - p.coil_full_duty_water_f)
        self.start_temperature_f = 0.5 * (reward.band_low_f + reward.band_high_f)
        minutes = np.arange(scenario.episode_steps + 1) * (p.step_s / 60.0)
        self.time_waves = np.stack(time_waves(minutes, scenario), axis=1).tolist()  # per t, 4 floats
        self.t = None

    # -- the scenario, one step at a time -----------------------------------------
    def _advance_scenario(self):
        """Scenario of the coming step t (a :class:`ScenarioStep`)."""
        velocity, dry_bulb, demand, waves = scenario_values(self.waves0, self.time_waves[self.t],
                                                            self.scenario)
        self.now = ScenarioStep(velocity, dry_bulb, demand,
                                condenser_terms(dry_bulb + self.plant.condenser_offset_f, self.plant), waves)

    def _full(self, value):
        """A building value equal to ``value`` (bool, int or float) in every building."""
        return np.full(self.num_envs, value) if self.batched else value

    # -- the AHU coil ------------------------------------------------------------
    def coil_duty(self, t_water):
        """Fraction of the building's demand the coil can carry, 0..1.

        Full while the water is colder than ``coil_full_duty_water_f``, falling
        linearly to zero as the water warms to the return air.
        """
        ops = self.ops
        return ops.maximum(0.0, ops.minimum(1.0, (self.plant.return_air_f - t_water) * self.duty_per_f))

    def coil_supply_f(self, t_water, demand):
        """The supply temperature the coil drives the air toward, °F: the water plus an
        approach that grows with demand and shrinks with the duty, so that it tends to
        the return air when the water does."""
        p = self.plant
        return t_water + self.coil_duty(t_water) * (p.coil_approach_f + p.coil_approach_f_per_kw * demand)

    def reset(self, params: np.ndarray):
        """Start an episode from a normal operating state (see :class:`ChillerPlantEnv`)."""
        p, n, ops = self.plant, self.n_chillers, self.ops
        self.params = params
        waves0 = episode_waves(params, self.scenario)
        self.waves0 = waves0 if self.batched else [float(w[0]) for w in waves0]
        self.t = 0
        self._advance_scenario()
        demand = self.now.demand_kw
        # The first n_d chillers on, long past their start, at the setpoint that holds
        # the supply temperature at 55 °F (mid reward band) for the initial demand.
        start_sp = ops.maximum(p.setpoint_min_f, ops.minimum(
            p.setpoint_max_f,
            self.start_temperature_f - p.coil_approach_f - p.coil_approach_f_per_kw * demand))
        n_d = self.reward_config.n_desired
        self.enabled = [self._full(i < n_d) for i in range(n)]
        self.requested, self.held = list(self.enabled), [self._full(False)] * n
        self.capacity_fraction = [1.0 * on for on in self.enabled]
        self.setpoints = [start_sp] * n
        self.on_time = [self._full(0)] * n
        self.since_switch = [self._full(SINCE_SWITCH_CAP_H * 3600.0)] * n
        self.steps_since_start = [self._full(self.memory_steps)] * n
        self.steps_since_stop = [self._full(self.memory_steps)] * n
        self.t_water = start_sp
        self.t_supply = self.coil_supply_f(self.t_water, demand)
        # Steady state: the running chillers remove what the coil brings in.
        load = demand * self.coil_duty(self.t_water)
        removed = load * (n_d > 0)
        zero = self._full(0.0)
        self.power_kw = zero
        for i in range(n_d):
            capacity, full_load = curves_at(self.setpoints[i], self.now.condenser, p)
            self.power_kw = self.power_kw + part_load_power_kw(removed / n_d, capacity, full_load, p,
                                                               ops.maximum)
        zeros = {"balance": zero, "onoff": zero, "power": zero, "temperature": zero}
        return self._info(zero, load, removed, zeros, self.now)

    def sequence(self, requested: list) -> Sequencing:
        """What each chiller's own controller does with this step's on/off requests.

        A stop is always obeyed. A start request (on now, off in the last step)
        inside an anti-recycle lockout is held: the chiller stays off, draws
        nothing and gains no on-time, until the lockout ends at a step boundary
        (a lockout that ends inside a step holds the start to the next step);
        then, if still requested, it starts. Lockouts: min_start_to_start_s since
        the last start, min_stop_to_start_s since the last stop.
        On booleans (Python's or NumPy's), ``a > b`` reads "a and not b".
        """
        minimum, where, memory = self.ops.minimum, self.ops.where, self.memory_steps
        out = Sequencing([], [], [], [], [], [])
        for asked, was, since_start, since_stop in zip(requested, self.enabled, self.steps_since_start,
                                                       self.steps_since_stop):
            free = (since_start >= self.start_lock_steps) & (since_stop >= self.stop_lock_steps)
            held = (asked > was) > free          # asked to start, inside a lockout
            running = asked > held
            started, stopped = running > was, was > running
            since_start = where(started, 0, since_start)
            out.running.append(running)
            out.held.append(held)
            out.started.append(started)
            out.stage.append(minimum(since_start, self.start_up_steps))
            out.steps_since_start.append(minimum(since_start + 1, memory))
            out.steps_since_stop.append(minimum(where(stopped, 0, since_stop) + 1, memory))
        return out

    def step(self, requested: list, setpoints: list):
        """One 5-minute step with the requested enable flags and setpoints (lists of building values).

        Returns (reward, info). The equations, per chiller i (dt = step_s, C = loop heat capacity):
            on_i, started_i = sequence(requested)      (anti-recycle lockouts; see :meth:`sequence`)
            k_i         = whole steps since chiller i started (0 in the step of the start)
            Q_avail,i   = Q_ref CAPFT(sp_i, T_cond) * capacity_fraction[k_i] * on_i   (start_up_profile)
            Q_coil      = demand * duty(T_water)
            Q_i         = clip((Q_coil + C/dt (T_water - sp_i)) / n_on, 0, Q_avail,i)
            T_water    += (Q_coil - sum_i Q_i) dt / C
            P_i         = (r_i P_comp,i(Q_i / r_i) + P_aux) on_i,  r_i = compressor_fraction[k_i]
            P           = sum_i P_i + E_start * n_started / dt
            T_supply    = T* + (T_supply - T*) exp(-dt / tau),  T* = coil_supply_f(T_water)
        """
        p, ops, now = self.plant, self.ops, self.now
        seq = self.sequence(requested)
        load_kw, removed_kw, chillers_kw, self.capacity_fraction = self.loop_heat_balance(seq, setpoints)
        self.t_water = self.t_water + (load_kw - removed_kw) * (1.0 / self.loop_kw_per_f)

        # -- electric power over the step, start-ups included ---------------------
        startup_kw = self.startup_kw * sum(seq.started)
        self.power_kw = chillers_kw + startup_kw

        # -- AHU supply temperature: first-order lag toward water + coil approach --
        target = self.coil_supply_f(self.t_water, now.demand_kw)
        self.t_supply = target + (self.t_supply - target) * self.lag

        # -- bookkeeping -------------------------------------------------------------
        running = seq.running
        self.since_switch = [since * (on == was) + p.step_s  # restarts from 0 when the chiller switches
                             for since, on, was in zip(self.since_switch, running, self.enabled)]
        self.on_time = [steps + on for steps, on in zip(self.on_time, running)]
        self.enabled, self.setpoints = list(running), list(setpoints)
        self.requested, self.held = list(requested), seq.held
        self.steps_since_start, self.steps_since_stop = seq.steps_since_start, seq.steps_since_stop
        self.t += 1
        self._advance_scenario()

        terms = _reward_terms(self.enabled, self.on_time, self.power_kw, self.t_supply, self.reward_config,
                              ops)
        reward = terms["balance"] + terms["onoff"] + terms["power"] + terms["temperature"]
        return reward, self._info(startup_kw, load_kw, removed_kw, terms, now)

    def loop_heat_balance(self, seq: Sequencing, setpoints: list) -> tuple:
        """The chilled-water loop over one step, from the water temperature at its start.

        The coil moves the building's heat into the water; each running chiller
        takes an equal share of the flow and cools it toward its setpoint (in one
        step if it can), within the capacity its start-up leaves it.
        Returns (load_kw, removed_kw, chillers_kw, capacity_fraction): the heat the
        coil brought, the heat the chillers removed, their electric power
        (auxiliaries in, start-up energy not) and each chiller's capacity fraction.
        """
        p, ops, now, t_water = self.plant, self.ops, self.now, self.t_water
        load_kw = now.demand_kw * self.coil_duty(t_water)
        share = 1.0 / ops.maximum(sum(seq.running), 1)
        removed_kw = 0.0 * now.demand_kw
        chillers_kw = 0.0 * now.demand_kw
        capacity_fraction = []
        for i in range(self.n_chillers):
            capacity, full_load = curves_at(setpoints[i], now.condenser, p)
            fraction = self.capacity_profile[seq.stage[i]] * seq.running[i]
            wanted = (load_kw + self.loop_kw_per_f * (t_water - setpoints[i])) * share
            cooling = ops.minimum(ops.maximum(wanted, 0.0), capacity * fraction)
            removed_kw = removed_kw + cooling
            # The compressor runs only after the pre-start delay, a share r of the step, at load Q / r.
            r = self.compressor_profile[seq.stage[i]]
            compressor_kw = compressor_power_kw(cooling / ops.maximum(r, MIN_COMPRESSOR_SHARE), capacity,
                                                full_load, p, ops.maximum) * r
            chillers_kw = chillers_kw + (compressor_kw + p.aux_kw_per_chiller) * seq.running[i]
            capacity_fraction.append(fraction)
        return load_kw, removed_kw, chillers_kw, capacity_fraction

    # -- what the agent sees ----------------------------------------------------
    def _pack(self, per_chiller: list):
        """A per-chiller list -> (B, n) array, or (n,) for floats."""
        return np.stack(per_chiller, axis=1) if self.batched else np.array(per_chiller)

    def _info(self, startup_kw, load_kw, removed_kw, terms, scenario_step: ScenarioStep):
        return {
            "temperature_f": self.t_supply,                  # constrained (AHU supply) temperature,
                                                             # end of step
            "chilled_water_f": self.t_water,                 # chilled-water loop, end of step
            "power_kw": self.power_kw,                       # plant electric power over the step,
                                                             # start-ups in
            "startup_kw": startup_kw,                        # the start-up part of power_kw
            "enabled": self._pack(self.enabled),             # (B, n) bool, what actually ran during the step
            "requested": self._pack(self.requested),         # (B, n) bool, what the action asked for
            "held_off": self._pack(self.held),               # (B, n) bool, start requests held by a lockout
            "capacity_fraction": self._pack(self.capacity_fraction),  # (B, n) share of Q_avail over the step,
                                                                      # 0..1
            "setpoints_f": self._pack(self.setpoints),       # (B, n) °F, during the step
            "n_enabled": sum(self.enabled),
            "on_time_steps": self._pack(self.on_time),       # (B, n) steps each chiller has run, this one in
            "load_kw": load_kw,                              # heat the coil moved from the building
                                                             # to the water
            "heat_removed_kw": removed_kw,                   # heat the chillers removed from the water
            "demand_kw": scenario_step.demand_kw,            # building cooling demand over the step
            "velocity_m_s": scenario_step.velocity_m_s,      # load inlet velocity over the step
            "dry_bulb_f": scenario_step.dry_bulb_f,          # outdoor dry bulb over the step
            "time_step": self.t,                             # steps taken in this episode
            "reward_terms": terms,                           # R(t)'s four weighted terms;
                                                             # they sum to the reward
        }

    def observation(self) -> np.ndarray:
        """The observation, (B, obs_dim) or (obs_dim,); see the table in :class:`ChillerPlantEnv`."""
        s, p, ops, now = self.scales, self.plant, self.ops, self.now
        velocity_sin, velocity_cos, dry_bulb_sin, dry_bulb_cos = now.waves
        columns = [self.t * s.per_step + 0.0 * now.demand_kw, now.demand_kw * s.per_kw,
                   (now.dry_bulb_f - s.dry_bulb_mid_f) * s.per_dry_bulb_f,
                   velocity_sin, velocity_cos,
                   dry_bulb_sin * s.per_dry_bulb_f, dry_bulb_cos * s.per_dry_bulb_f,
                   (self.t_supply - s.temperature_mid_f) * s.per_temperature_f,
                   (self.t_water - s.setpoint_mid_f) * s.per_setpoint_f,
                   self.power_kw * s.per_kw, sum(self.enabled) * (1.0 / self.n_chillers)]
        columns += [1.0 * on for on in self.enabled]
        columns += [steps * s.per_step for steps in self.on_time]
        columns += [ops.minimum(since * s.per_since_switch_s, 1.0) for since in self.since_switch]
        columns += [(sp - s.setpoint_mid_f) * s.per_setpoint_f for sp in self.setpoints]
        if self.since_start_constant:
            columns += [self.ones] * self.n_chillers
        else:
            columns += [ops.minimum(steps * s.since_start_per_step, 1.0) for steps in self.steps_since_start]
        if self.lockout_constant:
            columns += [self.zeros] * self.n_chillers
        else:
            columns += [ops.maximum(0.0, ops.maximum(p.min_start_to_start_s - since_start * p.step_s,
                                                     p.min_stop_to_start_s - since_stop * p.step_s))
                        * s.per_lockout_s
                        for since_start, since_stop in zip(self.steps_since_start, self.steps_since_stop)]
        if not self.batched:
            return np.array(columns)
        return np.ascontiguousarray(np.array(columns).T)  # (obs_dim, B) -> (B, obs_dim)


# ---------------------------------------------------------------------------
# The action encoding (paper §3.2: a in R^{2n}), in one place
# ---------------------------------------------------------------------------
def _flag_on(column):
    """An enable column of the action -> on (bool): positive means on (paper §3.2)."""
    return column > 0.0


def _setpoint_from_action(column, mid, half, minimum, maximum):
    """A setpoint column of the action, clipped to [-1, 1], -> °F
    (``minimum``, ``maximum``: as in ElementwiseOps)."""
    return mid + half * maximum(-1.0, minimum(1.0, column))


def encode_action(enabled, setpoints_f, plant: PlantConfig) -> np.ndarray:
    """Enable flags and setpoints -> the env's action; the inverse of :func:`decode_action`.

    Args:
        enabled: (..., n) bool, chiller i on.
        setpoints_f: (..., n) or a scalar, setpoints in °F, finite numbers (NaN or an infinity: ValueError);
            outside the plant's setpoint range they are clipped to it.
        plant: the PlantConfig of the env (n and the setpoint range).
    Returns:
        (..., 2n) float: +1 / -1 for on / off, then the setpoints mapped linearly
        from setpoint_min_f..setpoint_max_f to [-1, 1].
    """
    flags = np.where(np.asarray(enabled, dtype=bool), 1.0, -1.0)
    checks.check(flags.ndim >= 1 and flags.shape[-1] == plant.n_chillers,
           f"enabled must have shape (..., {plant.n_chillers}) (PlantConfig.n_chillers), got {flags.shape}")
    mid, half = setpoint_map(plant)
    setpoints_f = np.asarray(setpoints_f, dtype=float)
    if not np.isfinite(setpoints_f).all():     # np.clip would pass NaN on into the action
        raise ValueError(f"setpoints_f must be finite numbers (°F; outside {plant.setpoint_min_f:g}.."
                         f"{plant.setpoint_max_f:g} they are clipped), got {setpoints_f}")
    setpoint_action = np.clip((setpoints_f - mid) / half, -1.0, 1.0)
    return np.concatenate([flags, np.broadcast_to(setpoint_action, flags.shape)], axis=-1)


def decode_action(action, plant: PlantConfig) -> tuple:
    """The env's action -> (enabled (..., n) bool, setpoints_f (..., n) °F), exactly as the env reads it.

    ``action[..., :n] > 0`` enables chiller i; ``action[..., n:]`` is clipped
    to [-1, 1] and mapped linearly to setpoint_min_f..setpoint_max_f.
    """
    a = np.asarray(action, dtype=float)
    n = plant.n_chillers
    checks.check(a.ndim >= 1 and a.shape[-1] == 2 * n,
           f"action must have shape (..., {2 * n}) (2 PlantConfig.n_chillers), "
           f"got {a.shape}")
    mid, half = setpoint_map(plant)
    return _flag_on(a[..., :n]), _setpoint_from_action(a[..., n:], mid, half, np.minimum, np.maximum)


# ---------------------------------------------------------------------------
# The environments
# ---------------------------------------------------------------------------
def apply_reset_options(params: np.ndarray, options) -> np.ndarray:
    """Overwrite the (B, 3) scenario draws of :func:`draw_scenario` that reset's ``options`` fix by hand."""
    checks.check(options is None or isinstance(options, Mapping),
           f"options must be None or a dict, got {options!r}")
    options = dict(options or {})
    unknown = sorted(set(options) - set(RESET_OPTIONS), key=repr)
    checks.check(not unknown, f"unknown reset options {unknown}; allowed: {list(RESET_OPTIONS)}")
    for column, key in enumerate(RESET_OPTIONS):
        if key in options:
            if key == "dry_bulb_amplitude_f":
                checks.check_number("options['dry_bulb_amplitude_f']", options[key], 0.0,
                                    MAX_DRY_BULB_AMPLITUDE_F, unit=" °F")
            else:
                checks.check_number(f"options['{key}'] (rad)", options[key])
            params[:, column] = float(options[key])
    return params


def _check_seed(seed):
    """A reset seed: None or an integer >= 0 (Python's or NumPy's), as ``np.random.default_rng`` takes it."""
    if isinstance(seed, np.ndarray) and seed.ndim == 0:
        seed = seed.item()
    checks.check(seed is None or (checks.is_integer(seed) and seed >= 0),
           f"seed must be None or an integer >= 0, got {seed!r}")
    return seed if seed is None else int(seed)


def validate_configs(configs) -> tuple:
    """(plant, scenario, reward) with None replaced by the defaults, checked to be of the right types and
    to fit together (n_desired <= n_chillers); ValueError otherwise."""
    plant, scenario, reward = configs
    plant = plant if plant is not None else PlantConfig()
    scenario = scenario if scenario is not None else ScenarioConfig()
    reward = reward if reward is not None else RewardConfig()
    for name, cfg, kind in (("plant", plant, PlantConfig), ("scenario", scenario, ScenarioConfig),
                            ("reward", reward, RewardConfig)):
        checks.check(isinstance(cfg, kind), f"{name} must be a {kind.__name__}, got {type(cfg).__name__}")
    checks.check(reward.n_desired <= plant.n_chillers,
           f"RewardConfig.n_desired must be in 0..{plant.n_chillers} "
           f"(PlantConfig.n_chillers), got {reward.n_desired}")
    check_curves(plant, scenario.dry_bulb_mean_f, "ScenarioConfig.dry_bulb_mean_f")
    # The largest demand a reset can produce (velocity at its peak, dry bulb +MAX_DRY_BULB_AMPLITUDE_F).
    peak = scenario.load_base_kw + scenario.load_kw_per_m_s * (scenario.velocity_mean_m_s
                                                               + scenario.velocity_amplitude_m_s)
    peak += scenario.load_kw_per_f * max(scenario.dry_bulb_amplitude_max_f, MAX_DRY_BULB_AMPLITUDE_F)
    coil_span = plant.return_air_f - plant.coil_full_duty_water_f
    approach = plant.coil_approach_f + plant.coil_approach_f_per_kw * peak
    checks.check(approach <= coil_span,
           f"PlantConfig.coil_approach_f + coil_approach_f_per_kw x the scenario's peak demand ({peak:g} kW) "
           f"must be <= return_air_f - coil_full_duty_water_f = {coil_span:g} °F (else the supply air passes "
           f"the return air that bounds it), got {approach:g} °F")
    # The loop's explicit step: one step of the peak demand must not carry the water past the return air.
    rise = peak * plant.step_s / plant.loop_heat_capacity_kj_per_f
    checks.check(rise <= coil_span,
           f"PlantConfig.loop_heat_capacity_kj_per_f must be >= peak demand x step_s / {coil_span:g} °F = "
           f"{peak * plant.step_s / coil_span:g} kJ/°F for the scenario's peak demand ({peak:g} kW; "
           f"ScenarioConfig load_*), else one step heats the loop past the return air; "
           f"got {plant.loop_heat_capacity_kj_per_f:g}")
    return plant, scenario, reward


def check_observation(obs: np.ndarray, n_chillers: int) -> np.ndarray:
    """``obs`` if every entry is finite, else a ValueError naming the non-finite entries (a safety net: the
    configs' checks are meant to keep every step finite)."""
    if not np.isfinite(obs).all():
        names = observation_names(n_chillers)
        bad = sorted({names[i] for i in np.flatnonzero(~np.isfinite(obs)) % len(names)}, key=names.index)
        raise ValueError(f"the observation is not finite in {bad}: the plant, scenario or reward config "
                         f"drives the physics out of range")
    return obs


class _EnvBase:
    """What the single and the vector env share: configs, validation, the plant."""

    def __init__(self, num_envs: int, batched: bool, plant, scenario, reward):
        self.plant, self.scenario, self.reward_config = validate_configs((plant, scenario, reward))
        self.num_envs = num_envs
        self.n_chillers = self.plant.n_chillers
        self.action_dim = 2 * self.n_chillers
        self._sim = Plant(num_envs, batched, self.plant, self.scenario, self.reward_config)
        self.obs_dim = self._sim.obs_dim
        self._action_shape = (num_envs, self.action_dim) if batched else (self.action_dim,)

    @property
    def t(self):
        """Steps taken in this episode (None before the first reset)."""
        return self._sim.t

    def _check_action(self, action) -> np.ndarray:
        if self._sim.t is None:
            raise RuntimeError("call reset() before step()")
        if self._sim.t >= self.scenario.episode_steps:
            raise RuntimeError(f"the episode ended after {self.scenario.episode_steps} steps; call reset()")
        try:
            a = np.asarray(action)
        # a ragged nest of lists: NumPy's "inhomogeneous shape" says nothing of the env
        except ValueError:
            raise ValueError(f"action must be an array of shape {self._action_shape} (enable flags then "
                             f"setpoints for {self.n_chillers} chillers), got a ragged sequence "
                             f"{action!r}") from None
        if a.dtype.kind not in "biuf":  # bool, integers, floats; not strings, complex or objects
            raise ValueError(f"action must be real numbers (values in [-1, 1]), got dtype {a.dtype}")
        a = a.astype(float, copy=False)
        if a.shape != self._action_shape:
            raise ValueError(f"action must have shape {self._action_shape} (enable flags then setpoints for "
                             f"{self.n_chillers} chillers), got {a.shape}")
        if not np.isfinite(a).all():  # elementwise: a sum would overflow on finite values like 1e308
            raise ValueError(f"action must be finite (values in [-1, 1]), got {a}")
        return a

    def _split_action(self, columns: list):
        """Action columns -> enable flags and setpoints (°F), per chiller (:func:`decode_action`'s rule)."""
        n, ops = self.n_chillers, self._sim.ops
        mid, half = setpoint_map(self.plant)
        return ([_flag_on(c) for c in columns[:n]],
                [_setpoint_from_action(c, mid, half, ops.minimum, ops.maximum) for c in columns[n:]])


class VecChillerPlantEnv(_EnvBase):
    """B chiller plants stepped together; every array has a leading batch axis of size B.

    All buildings reset together and run the same 144 steps; each has its own
    scenario draw. Observation, action, reward and episode end are those of
    :class:`ChillerPlantEnv`, per building.

    Args:
        num_envs: B, the number of buildings, 1..MAX_NUM_ENVS (10^6).
        plant, scenario, reward: configs; None means the defaults.
    """

    def __init__(self, num_envs: int, plant: PlantConfig | None = None,
                 scenario: ScenarioConfig | None = None, reward: RewardConfig | None = None):
        checks.check_integer("num_envs", num_envs, 1, MAX_NUM_ENVS)
        super().__init__(int(num_envs), True, plant, scenario, reward)
        self._false = np.zeros(self.num_envs, dtype=bool)

    def reset(self, seed=None, options=None):
        """Start a new episode in every building.

        Args:
            seed: None, an integer >= 0 (one scenario stream for the batch), or B of them
                (building i is then identical to ``ChillerPlantEnv().reset(seed=seed[i])``).
                NumPy integers are fine; floats, bools and negative numbers raise ValueError.
            options: optional dict fixing scenario draws in every building:
                ``velocity_phase`` (rad, finite), ``dry_bulb_amplitude_f`` (°F, 0..30,
                MAX_DRY_BULB_AMPLITUDE_F), ``dry_bulb_phase`` (rad, finite).
        Returns:
            (obs (B, obs_dim), info dict of arrays).
        """
        if seed is None or np.ndim(seed) == 0:
            rng = np.random.default_rng(_check_seed(seed))
            params = draw_scenario(rng, self.scenario, self.num_envs)
        else:
            seeds = [_check_seed(s) for s in seed]
            checks.check(len(seeds) == self.num_envs,
                   f"seed must be an int or {self.num_envs} ints, got {len(seeds)}")
            params = np.concatenate([draw_scenario(np.random.default_rng(s), self.scenario) for s in seeds])
        info = self._sim.reset(apply_reset_options(params, options))
        return check_observation(self._sim.observation(), self.n_chillers), info

    def step(self, action):
        """Advance every building by one 5-minute step.

        Args:
            action: (B, 2n) real numbers (bools and integers too); ``action[:, :n] > 0``
                asks chiller i to run, ``action[:, n:]`` in [-1, 1] maps linearly to
                38..46 °F (:func:`decode_action`). Values outside [-1, 1] are clipped.
                NaN, inf, strings, complex numbers or a wrong shape raise ValueError.
        Returns:
            obs (B, obs_dim), reward (B,), terminated (B,) bool (never True),
            truncated (B,) bool (True after step 144), info dict of arrays.
        """
        a = self._check_action(action)
        reward, info = self._sim.step(*self._split_action(list(np.ascontiguousarray(a.T))))
        truncated = self._false | (self._sim.t >= self.scenario.episode_steps)
        return (check_observation(self._sim.observation(), self.n_chillers), reward, self._false.copy(),
                truncated, info)


class ChillerPlantEnv(_EnvBase):
    """A chiller plant of ``n`` chillers cooling one building (the paper's task).

    ## Description
    Wong et al. (2022), §3.2 and §5. Every 5 minutes an agent switches chillers
    on and off and sets their chilled-water setpoints, to keep the AHU supply
    temperature (``temperature_f``; the paper's "AHU supply water temperature",
    "dry bulb temperature" and "building temperature") inside its band, with
    ``n_d`` chillers on, run time spread evenly, on little power.

    ## Observation
    A float vector of length 11 + 6n (23 for two chillers); every entry is O(1).
    The scales are derived from the configs (:class:`ObservationScales`); the
    numbers below are the defaults':

    | index        | name                | unit / scaling                        | range      |
    |--------------|---------------------|---------------------------------------|------------|
    | 0            | time_fraction       | steps taken / 144 (episode_steps)     | 0..1       |
    | 1            | demand              | building demand, kW / 1000, next step | ~0.3..1.1  |
    | 2            | dry_bulb            | (outdoor °F - 80) / 10, next step     | -1..1      |
    | 3, 4         | velocity_phase      | sin, cos of the load-velocity phase   | -1..1      |
    | 5, 6         | dry_bulb_wave       | amplitude/10 * sin, cos of its phase  | -1..1      |
    | 7            | temperature         | (AHU supply °F - 55) / 5: ±1 at 50, 60| ~-2..4     |
    | 8            | chilled_water       | (loop °F - 42) / 4                    | ~-1..8     |
    | 9            | power               | plant power of the last step, kW/1000 | 0..~1      |
    | 10           | n_enabled_fraction  | n_e / n in the last step              | 0..1       |
    | 11 .. 10+n   | enabled_i           | 1 if chiller i ran in the last step   | {0, 1}     |
    | 11+n ..      | on_time_fraction_i  | steps chiller i has run / 144         | 0..1       |
    | 11+2n ..     | since_switch_i      | hours since chiller i switched / 4    | 0..1       |
    | 11+3n ..     | setpoint_i          | (setpoint °F - 42) / 4, last step     | -1..1      |
    | 11+4n ..     | since_start_i       | time since chiller i last started /   | 0..1       |
    |              |                     | (prestart_s + soft_load_s), at most 1 |            |
    | 11+5n ..     | lockout_i           | anti-recycle time left before chiller | 0..1       |
    |              |                     | i may start / the longer lockout; 0   |            |
    |              |                     | when the plant has no lockouts        |            |

    demand and power are in units of RewardConfig.power_scale_kw (the paper's
    w / 1000), the temperature is centred on the evaluation constraint and
    scaled by its half-width, the chilled water and setpoints by the setpoint range.

    The state is Markov: the scenario's phases, amplitude and time, the loop and
    supply temperatures, the chillers' states and their on-time are all in it,
    and so is the start-up state: ``since_start_i`` says where a running chiller
    is on its pre-start and soft-load (it is 1 once they are over), ``lockout_i``
    whether a start request would be held. With the default plant (1-min ramp,
    no lockouts) since_start_i is 1 after every step and lockout_i is 0.

    ## Action
    ``a`` in R^{2n} (paper §3.2): ``a[:n] > 0`` asks chiller i to run, ``a[n:]``
    maps linearly from [-1, 1] to the setpoints 38..46 °F (:func:`encode_action`
    and :func:`decode_action` are this map and its inverse). Values outside
    [-1, 1] are clipped; a wrong shape, NaN or inf raises ValueError.
    The chillers' own controllers may hold a start inside an anti-recycle
    lockout (:meth:`Plant.sequence`): ``info["requested"]`` is what the action
    asked, ``info["enabled"]`` what ran, ``info["held_off"]`` the held starts,
    and ``info["capacity_fraction"]`` each chiller's share of its capacity over
    the step (below 1 during pre-start and soft-load).

    ## Reward
    R(t) = alpha_h h^lambda_h - alpha_o 1(n_e != n_d) + alpha_p p^lambda_p - alpha_c c^lambda_c
    (paper §3.2, constants §5.3, see :class:`RewardConfig`), each term computed
    from the state after the step: ``enabled`` (what ran), ``on_time_steps`` counting this
    step, ``power_kw`` averaged over the step (start-up included) and
    ``temperature_f`` at its end. ``info["reward_terms"]`` holds the four terms.

    ## Starting state
    A normal operating state: the first n_d chillers on (long past their start)
    at the setpoint that holds the supply temperature at 55 °F, the middle of
    the reward band, for the initial demand (within 38..46 °F); the loop at that
    setpoint, the supply temperature at its steady state, zero on-time. Only the
    scenario (velocity phase, dry-bulb amplitude and phase) is random.

    ## Episode end
    ``terminated`` is never True: nothing ends the task early. ``truncated`` is
    True after step 144 (12 h): a time limit, not a terminal state.

    ## Arguments
    plant (PlantConfig, e.g. ``plant_preset("realistic")``), scenario
    (ScenarioConfig), reward (RewardConfig); None means the defaults. Invalid
    configs raise ValueError at construction.
    """

    def __init__(self, plant: PlantConfig | None = None, scenario: ScenarioConfig | None = None,
                 reward: RewardConfig | None = None):
        super().__init__(1, False, plant, scenario, reward)

    def reset(self, seed: int | None = None, options: dict | None = None):
        """Start an episode. ``seed`` (None or an integer >= 0) fixes the scenario draw; ``options``
        may fix it by hand (see :meth:`VecChillerPlantEnv.reset`). Returns (obs (obs_dim,), info)."""
        params = draw_scenario(np.random.default_rng(_check_seed(seed)), self.scenario)
        info = self._sim.reset(apply_reset_options(params, options))
        return check_observation(self._sim.observation(), self.n_chillers), info

    def step(self, action):
        """One 5-minute step; ``action`` has shape (2n,).
        Returns (obs, reward, terminated, truncated, info)."""
        a = self._check_action(action)
        reward, info = self._sim.step(*self._split_action(a.tolist()))
        return (check_observation(self._sim.observation(), self.n_chillers), float(reward), False,
                self._sim.t >= self.scenario.episode_steps, info)


# ---------------------------------------------------------------------------
# An optional Gymnasium face (gym_env.py), registered on request
# ---------------------------------------------------------------------------
GYM_ENV_ID = "hvac-hrl/ChillerPlant-v0"   # the id of gymnasium.make and gymnasium.make_vec
GYM_INSTALL_HINT = "pip install -r requirements-gym.txt (or: pip install gymnasium)"


def register_gymnasium(env_id: str = GYM_ENV_ID) -> None:
    """Register this env with Gymnasium, so that ``gymnasium.make(env_id, ...)`` and
    ``gymnasium.make_vec(env_id, num_envs=B, vectorization_mode="vector_entry_point", ...)`` build it.

    This module needs only NumPy: Gymnasium is imported here, when asked for, and the entry points are
    strings ("gym_env:ChillerPlantGymEnv", "gym_env:VecChillerPlantGymEnv"), so nothing is imported until
    an env is made (``gym_env`` must then be importable: run from the repository's root). Calling it again
    is harmless: an id already registered is left as it is.

    Args:
        env_id: the id to register, "namespace/Name-vN" (default :data:`GYM_ENV_ID`).
    Raises:
        ImportError: Gymnasium is not installed; the message says what to install.
    """
    try:
        import gymnasium
    except ImportError as error:
        raise ImportError(f"sim.register_gymnasium needs Gymnasium (>= 1.1): {GYM_INSTALL_HINT}") from error
    if env_id in gymnasium.registry:
        return
    # No max_episode_steps: the env truncates itself after ScenarioConfig.episode_steps (a TimeLimit of a
    # fixed 144 would cut a longer scenario short), and make_vec would hand it to the vector env as a keyword.
    gymnasium.register(id=env_id, entry_point="gym_env:ChillerPlantGymEnv",
                       vector_entry_point="gym_env:VecChillerPlantGymEnv")
