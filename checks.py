"""The one range checker of the project: every config and command-line value is checked here.

Each check raises ``ValueError`` with a message that names the field (``PlantConfig.rated_cop``,
``LearnerConfig(dmpo).critic_lr``, ``--steps``), the range it must lie in and the value it got, so
that a bad input is refused before any work with the words a user can act on:

    check_number("PlantConfig.rated_cop", 1e300, 0.0, 20.0, low_open=True)
    ValueError: PlantConfig.rated_cop must be a finite number > 0 and <= 20, got 1e+300

A number is a finite real: an int or a float, NumPy's too, never a bool, a string, a complex number,
NaN or an infinity. An integer is an int (NumPy's too), never a bool or a float with an integer value.
The bounds themselves live with the configs they bound (sim.py, agents.py, hvac_hrl.py), each with its
unit and where it comes from; this module only applies them. It imports nothing of the project, so
that sim.py and agents.py, which import no other project file, can use it.
"""
from __future__ import annotations

import math

import numpy as np


def is_real(value) -> bool:
    """A finite real number: int or float (NumPy's too), not a bool, a string or a complex number."""
    return (isinstance(value, (int, float, np.integer, np.floating))
            and not isinstance(value, (bool, np.bool_))
            and math.isfinite(value))


def is_integer(value) -> bool:
    """An int (NumPy's too), not a bool and not a float with an integer value."""
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def check(condition: bool, message: str) -> None:
    """ValueError(message) unless ``condition``."""
    if not condition:
        raise ValueError(message)


def _number_text(x: float) -> str:
    return f"{x:g}" if isinstance(x, float) else str(x)


def range_text(low=-math.inf, high=math.inf, low_open: bool = False, unit: str = "",
               integer: bool = False) -> str:
    """How a range reads in a message: 'a finite number > 0 and <= 20 s', 'an integer in 1..6'."""
    if integer:
        if high < math.inf:
            return f"an integer in {low}..{high}"
        return f"an integer >= {low}" if low > -math.inf else "an integer"
    bounds = [f"{'>' if low_open else '>='} {_number_text(low)}{unit}"] if low > -math.inf else []
    bounds += [f"<= {_number_text(high)}{unit}"] if high < math.inf else []
    return "a finite number" + (" " + " and ".join(bounds) if bounds else "")


def check_number(field: str, value, low: float = -math.inf, high: float = math.inf, low_open: bool = False,
                 unit: str = "", why: str = "") -> None:
    """ValueError naming ``field`` unless ``value`` is a finite real number in the range (low end open
    or closed, high end closed); ``why``, if given, follows the range in the message (where a bound
    comes from)."""
    inside = is_real(value) and (value > low if low_open else value >= low) and value <= high
    reason = f" ({why})" if why else ""
    check(inside, f"{field} must be {range_text(low, high, low_open, unit)}{reason}, got {value!r}")


def check_integer(field: str, value, low: int, high: float = math.inf) -> None:
    """ValueError naming ``field`` unless ``value`` is an integer in low..high."""
    check(is_integer(value) and low <= value <= high,
          f"{field} must be {range_text(low, high, integer=True)}, got {value!r}")


def check_seeds(field: str, seeds) -> list:
    """``seeds`` as a list of ints, or a ValueError naming ``field`` unless it is a non-empty sequence (a
    list, a tuple, a range, a 1-D array) of integers >= 0: never a bare number, a string (``"12"`` is not
    seed 12) or a float with an integer value (1.5 is not seed 1)."""
    given = seeds
    if isinstance(seeds, np.ndarray) and seeds.ndim == 1:
        seeds = seeds.tolist() if seeds.dtype.kind in "iu" else list(seeds)
    if not (isinstance(seeds, (list, tuple, range)) and len(seeds) > 0
            and all(is_integer(s) and s >= 0 for s in seeds)):
        long = isinstance(given, (list, tuple)) and len(given) > 5
        raise ValueError(f"{field} must be a non-empty sequence (list, tuple, range) of integers >= 0, got "
                         f"{f'{list(given[:5])!r}...' if long else repr(given)}")
    return [int(s) for s in seeds]


def check_bool(field: str, value) -> None:
    """ValueError naming ``field`` unless ``value`` is True or False (Python's or NumPy's)."""
    check(isinstance(value, (bool, np.bool_)), f"{field} must be True or False, got {value!r}")


def check_choice(field: str, value, choices) -> None:
    """ValueError naming ``field`` unless ``value`` is one of ``choices``."""
    check(isinstance(value, str) and value in choices,
          f"{field} must be one of {tuple(choices)}, got {value!r}")


# ---------------------------------------------------------------------------
# Command lines: every flag at most once (the same rule in every command of the project)
# ---------------------------------------------------------------------------
def _once(base):
    """An argparse Action class that refuses a second use of its flag (``--agents a --agents b`` would
    silently keep the last), built on ``base`` (argparse's _StoreAction or _StoreTrueAction)."""
    class Once(base):
        def __call__(self, parser, namespace, values, option_string=None):
            seen = getattr(namespace, "_flags_given", set())
            if self.dest in seen:
                parser.error(f"{option_string or self.dest} is given twice; give it once")
            namespace._flags_given = seen | {self.dest}
            super().__call__(parser, namespace, values, option_string)
    return Once


def add_once(parser, *flags, **kwargs):
    """``parser.add_argument(*flags, **kwargs)`` for a flag that may be given at most once;
    ``action="store_true"`` and the default store are supported (a flag meant to repeat, like --reward, uses
    action="append")."""
    import argparse
    store_true = kwargs.pop("action", None) == "store_true"
    action = _once(argparse._StoreTrueAction if store_true else argparse._StoreAction)
    return parser.add_argument(*flags, action=action, **kwargs)
