"""Errors a user can fix, and the argument types of every subcommand.

A :class:`UserError` is printed on one line and the command exits with status 2. The argparse
types below (:func:`number`, :func:`integer` and the ready-made ones) are the one place where
numeric arguments are checked: finite, inside their bounds, seeds inside what every consumer
of a seed takes.
"""

from __future__ import annotations

import argparse
import math


class UserError(Exception):
    """Bad input: a missing or malformed file, an out-of-range argument, an unwritable path."""

    exit_code = 2


class Interrupted(UserError):
    """Ctrl-C / SIGTERM on a long job; progress was saved. Exit status 130, like the shell's."""

    exit_code = 130


#: Most IPOP restarts of one search (each doubles the population; 30 is already 2^30 times).
MAX_RESTARTS = 100
#: Largest --seed. pycma takes seeds below 2**32 and the search hands it seed * 1000 + restart + 1
#: (search.engine), so seed * 1000 + MAX_RESTARTS + 1 must stay below 2**32; numpy and torch take more.
SEED_MAX = (2**32 - 1 - MAX_RESTARTS - 1) // 1000
#: Largest count argument (--n, --size, --popsize, ...) before any memory check: far above any real use.
COUNT_MAX = 10**12


def _bound_error(v, lo, hi, lo_open=False, hi_open=False) -> str | None:
    """Why v is outside the bounds ('must be positive', 'must be <= 100', ...), or None."""
    fmt = lambda b: str(b) if isinstance(b, int) else f"{b:g}"
    if lo is not None and (v <= lo if lo_open else v < lo):
        if lo == 0 and lo_open or lo == 1 and isinstance(lo, int) and isinstance(v, int):
            return "must be positive"
        return f"must be {'>' if lo_open else '>='} {fmt(lo)}"
    if hi is not None and (v >= hi if hi_open else v > hi):
        return f"must be {'<' if hi_open else '<='} {fmt(hi)}"
    return None


def check_number(value, what="value", lo=None, hi=None, lo_open=False, hi_open=False) -> float:
    """`value` as a float: a finite number within the bounds; UserError naming `what` otherwise."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        try:
            import numpy as np

            ok = isinstance(value, np.number) and not isinstance(value, np.complexfloating)
        except ImportError:  # pragma: no cover
            ok = False
        if not ok:
            raise UserError(f"{what} must be a number, got {type(value).__name__}")
    try:
        v = float(value)
    except OverflowError:
        raise UserError(f"{what} must be a finite number, got {value}") from None
    if not math.isfinite(v):
        raise UserError(f"{what} must be a finite number, got {value}")
    why = _bound_error(v, lo, hi, lo_open, hi_open)
    if why:
        raise UserError(f"{what} {why}, got {value}")
    return v


def check_integer(value, what="value", lo=None, hi=None) -> int:
    """`value` as an int within [lo, hi]; UserError naming `what` otherwise."""
    import numbers

    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise UserError(f"{what} must be an integer, got {type(value).__name__}")
    v = int(value)
    why = _bound_error(v, lo, hi)
    if why:
        raise UserError(f"{what} {why}, got {v}")
    return v


def check_real_array(value, what="value"):
    """`value` as a float64 numpy array; UserError naming `what` where it is None, complex or not
    numbers (the Python API's shared check; shapes are the caller's)."""
    import numpy as np

    if value is None or np.iscomplexobj(value):
        raise UserError(f"{what} must be real numbers, got {type(value).__name__}")
    try:
        return np.ascontiguousarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise UserError(f"{what} must be real numbers") from None


def check_seed(seed, what="seed") -> int:
    """A seed every consumer takes: an integer in [0, SEED_MAX]."""
    return check_integer(seed, what, 0, SEED_MAX)


def arg_type(name, convert, kind, check):
    """argparse type: convert(text) (ValueError -> "must be KIND"), then check(value) (a UserError
    about "it" -> its message without "it ")."""

    def parse(text):
        try:
            value = convert(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {kind}, got '{text}'") from None
        try:
            return check(value)
        except UserError as e:
            raise argparse.ArgumentTypeError(str(e).removeprefix("it ")) from None

    parse.__name__ = name
    return parse


def number(lo=None, hi=None, lo_open=False, hi_open=False):
    """argparse type: a finite float within the bounds (open bounds exclude the value)."""
    return arg_type("number", float, "a number", lambda v: check_number(v, "it", lo, hi, lo_open, hi_open))


def integer(lo=None, hi=None):
    """argparse type: a (decimal) integer within [lo, hi]."""
    return arg_type("integer", int, "an integer", lambda v: check_integer(v, "it", lo, hi))


#: A finite number (a target, a wall position, ...).
finite_float = number()
#: A finite number > 0 (e.g. --temperature, --epochs).
positive_float = number(0, lo_open=True)
#: A count >= 0 (--restarts, --refine-steps).
count = integer(0, COUNT_MAX)
#: A count >= 1 (--n, --size, --workers, ...).
positive_int = integer(1, COUNT_MAX)
#: --seed: an integer in [0, SEED_MAX] (see SEED_MAX).
seed_arg = integer(0, SEED_MAX)
seed_arg.__name__ = "seed"
#: Most landing-refinement steps (--refine-steps; 3 is the search's default).
MAX_REFINE_STEPS = 100
#: --refine-steps: an integer in [0, MAX_REFINE_STEPS].
refine_steps_arg = integer(0, MAX_REFINE_STEPS)
#: Largest --temperature (the scale of a flow's base sample): beyond a few standard deviations a
#: flow's output is no throw at all, and 1e300 overflows.
MAX_TEMPERATURE = 10.0
#: --temperature: a number in (0, MAX_TEMPERATURE].
temperature_arg = number(0, MAX_TEMPERATURE, lo_open=True)
