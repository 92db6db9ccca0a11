"""Errors a user can fix, and the checks of numbers every layer shares.

A :class:`UserError` is printed on one line and the command exits with status 2.
:func:`check_number` and :func:`check_integer` are the one place where numeric values are checked
(finite, inside their bounds, seeds inside what every consumer of a seed takes); the typed
requests (:mod:`throwing.contract`) and the command line's argument types call them.
"""

from __future__ import annotations

import math


class UserError(ValueError):
    """Bad input: a missing or malformed file, an out-of-range argument, an unwritable path. A
    ValueError, as Python's own bad arguments are, so library callers may catch either."""

    exit_code = 2


class WriteError(UserError):
    """An output could not be written (a full disk, a read-only folder, a file-size limit): never a
    reason to go on, even where a command tolerates unreadable inputs (``throwing report``'s sections)."""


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


#: Most worker threads of one simulation call (``threads=``): far above any machine's cores.
MAX_THREADS = 1024


def check_real_array(value, what="value", shape=None, finite=False, within=None, rows=None):
    """`value` as a contiguous float64 numpy array; UserError naming `what` where it is None, ragged,
    not numbers, bool or complex (the Python API's shared check).

    shape: the shape it must have, None entries any size (``(None, 3)``: (N, 3)); finite: refuse NaN and
    infinity; within: (lo, hi), refuse values outside; rows: called with the leading size before the
    float64 copy is made (a memory bound, e.g. :func:`throwing.backends.check_batch`); the copy itself
    is bounded by the available memory."""
    import numpy as np

    if value is None:
        raise UserError(f"{what} must be real numbers, got None")
    if hasattr(value, "detach") and hasattr(value, "cpu"):  # a torch tensor (with requires_grad too): its values
        value = value.detach().cpu().numpy()
    try:
        a = np.asarray(value)
    except (TypeError, ValueError, OverflowError, RecursionError):  # ragged, or not array-like
        raise UserError(f"{what} must be real numbers (an array of one shape)") from None
    kind = a.dtype.kind
    if kind in "bc" or kind not in "iufO":
        got = {"b": "bool", "c": "complex numbers", "U": "text", "S": "text"}.get(kind, str(a.dtype))
        raise UserError(f"{what} must be real numbers, got {got}")
    if kind == "O":  # numpy would turn '3' or b'3' into 3.0: each element must be a real number itself
        import numbers

        for v in a.flat:
            if isinstance(v, (str, bytes, bool, np.bool_)) or not isinstance(v, numbers.Real):
                got = "text" if isinstance(v, (str, bytes)) else type(v).__name__
                raise UserError(f"{what} must be real numbers, got {got}")
    if shape is not None and (a.ndim != len(shape) or any(s is not None and s != n for s, n in zip(shape, a.shape))):
        want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"
        raise UserError(f"{what} must have shape {want}, got {a.shape}")
    if rows is not None and a.ndim:
        rows(a.shape[0])
    if a.dtype != np.float64 or not a.flags.c_contiguous:
        from .fileio import check_memory

        check_memory(a.size * 8, f"{what} of shape {a.shape}")
    try:
        with np.errstate(all="ignore"):  # float128 beyond float64 becomes inf, refused below if finite
            out = np.ascontiguousarray(a, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):  # an object array of things that are not real numbers
        raise UserError(f"{what} must be real numbers") from None
    if finite and not np.isfinite(out).all():
        raise UserError(f"{what} must be finite numbers")
    if within is not None:
        lo, hi = within
        with np.errstate(invalid="ignore"):
            outside = (out < lo) | (out > hi)
        if outside.any():
            bad = out[outside].flat[0]
            raise UserError(f"{what} must lie in [{lo:g}, {hi:g}], got {float(bad)!r}")
    return out


def check_motion_array(value, what, shape, rows=None):
    """A motion's numbers (theta_init (N, 3), weights (N, 3, J)) for a simulator: real and finite, of
    `shape` (see :func:`check_real_array`). Any finite motion is simulated, however far outside the
    joint limits (a search may wander there): the simulators compute it quietly, as no valid throw."""
    return check_real_array(value, what, shape, finite=True, rows=rows)


def check_threads(threads, what="threads") -> int:
    """A thread count: an integer in [1, MAX_THREADS]."""
    return check_integer(threads, what, 1, MAX_THREADS)


def check_seed(seed, what="seed") -> int:
    """A seed every consumer takes: an integer in [0, SEED_MAX]."""
    return check_integer(seed, what, 0, SEED_MAX)


#: Most landing-refinement steps (--refine-steps; 3 is the search's default).
MAX_REFINE_STEPS = 100
#: Largest --temperature (the scale of a flow's base sample): beyond a few standard deviations a
#: flow's output is no throw at all, and 1e300 overflows.
MAX_TEMPERATURE = 10.0


#: Flying distances [m] a target range lies strictly inside: (0, MAX_TARGET_DISTANCE) (the generators'
#: checkpoint rule and the environments' ``target_range``).
MAX_TARGET_DISTANCE = 10.0


def check_target_range(value, what="target_range") -> tuple[float, float]:
    """(lo, hi) [m]: two finite increasing distances inside (0, MAX_TARGET_DISTANCE) (a list, a tuple or
    an array of two real numbers); UserError naming `what` otherwise. The one rule of a target range:
    a generator checkpoint's and a Gymnasium environment's."""
    import numbers

    try:
        import numpy as np

        if isinstance(value, np.ndarray):
            value = value.tolist() if value.ndim == 1 else value
    except ImportError:  # pragma: no cover
        pass
    ok = (isinstance(value, (list, tuple)) and len(value) == 2
          and all(isinstance(v, numbers.Real) and not isinstance(v, bool) for v in value))
    if ok:
        try:
            lo, hi = (float(v) for v in value)
        except (OverflowError, TypeError, ValueError):
            ok = False
    if not ok or not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi < MAX_TARGET_DISTANCE):
        shown = repr(value.tolist() if hasattr(value, "tolist") else value)
        raise UserError(f"{what} must be two finite increasing distances in (0, {MAX_TARGET_DISTANCE:g}) m, "
                        f"got {shown[:80]}")
    return lo, hi
