"""The cells of the batteries: (situation, target) pairs over the situation files.

The situation type and its TOML loader live in :mod:`throwing.situation`; this module only
pairs situations with targets (the coverage battery, the clutter battery and the search suite
all read their cells from here).
"""

from __future__ import annotations

import math
from pathlib import Path

from throwing.errors import UserError
from throwing.contract import FieldError
from throwing.situation import (BUILTIN_DIR, CLUTTER_DIR, DEFAULT_LANDING_TOLERANCE, Situation, battery_names,
                                builtin_names, load)

__all__ = ["WINDOW", "cell_situation", "cell_id", "battery_cells", "select_cells", "named_folder", "situation_files",
           "resolve_cells"]


#: A throw counts for a target D when it lands within this distance of D [m] (a cell without a
#: landing tolerance of its own asks for this one: the coverage battery and the suite). The same
#: number as every situation's default window (:data:`throwing.situation.DEFAULT_LANDING_TOLERANCE`).
WINDOW = DEFAULT_LANDING_TOLERANCE


def cell_situation(situation, tolerance=None):
    """The situation a suite cell asks for: its own window (its landing tolerance or its basket), else
    the coverage window; a cell always asks for a landing window, also of a situation whose
    ``target_role`` is ``"condition"`` (the paper's l1 and l2 as suite cells)."""
    import dataclasses

    if situation.landing_tolerance is not None or situation.basket is not None:
        return situation  # its own window (a basket is one)
    return dataclasses.replace(situation, landing_tolerance=float(WINDOW if tolerance is None else tolerance),
                               target_role="window")


def cell_id(situation: Situation, target) -> str:
    """A battery cell's name, 'NAME@D' with D [m] to the centimetre, e.g. 'front_040@0.85'."""
    return f"{situation.name}@{float(target):.2f}"


def battery_cells() -> list[tuple[Situation, float, Path]]:
    """The coverage battery: (situation, target [m], file) for every target of every built-in and
    battery situation file with a ``targets`` key; files in name order, targets in file order."""
    cells = []
    for name in builtin_names() + battery_names():
        path = BUILTIN_DIR / f"{name}.toml"
        s = load(name)
        cells += [(s, t, path) for t in s.targets or ()]
    return cells


def _matches(text, situation, target) -> bool:
    """'NAME' matches every target of NAME; 'NAME@D' the target D [m] written any way (1, 1.0, 1.00)."""
    name, at, d = text.rpartition("@")
    if not at:
        return text == situation.name
    try:
        return name == situation.name and math.isclose(float(d), target, abs_tol=1e-9)
    except ValueError:
        return False


def select_cells(cells=None):
    """The battery's cells (None), or those named in `cells`: cell ids ('l2@0.90', see
    :func:`throwing.cells.cell_id`) or situation names (every target of it), or
    (situation, target[, path]) tuples. Returns [(situation, target, path)]."""
    if cells is None:
        return battery_cells()
    battery = battery_cells()
    out = []
    for c in cells:
        if not isinstance(c, str):
            s, t, *path = c
            out.append((s, float(t), path[0] if path else None))
            continue
        hit = [b for b in battery if _matches(c, b[0], b[1])]
        if not hit:
            raise UserError(f"unknown cell '{c}' (cells: {', '.join(cell_id(s, t) for s, t, _ in battery)}; "
                            "or a situation name for all its targets)")
        out += [h for h in hit if h not in out]
    return out


#: Names --situations accepts beside 'battery' and a folder: the clutter battery's folder and the
#: shipped splits of random rooms (``throwing rooms``).
NAMED_FOLDERS = {"clutter": CLUTTER_DIR, "rooms-dev": BUILTIN_DIR / "rooms-dev", "rooms-test": BUILTIN_DIR / "rooms-test"}


def named_folder(source) -> Path:
    """The folder of a --situations value: a name of :data:`NAMED_FOLDERS` ('clutter'), else the path."""
    return NAMED_FOLDERS.get(str(source), Path(source))


def situation_files(source=None) -> list[Path]:
    """Every situation file a --situations value reads (None / 'battery': the built-in and battery
    files; a named or given folder: its .toml files): what a command's outputs are checked against."""
    if source in (None, "battery"):
        return [BUILTIN_DIR / f"{n}.toml" for n in builtin_names() + battery_names()]
    d = named_folder(source)
    return sorted(d.glob("*.toml")) if d.is_dir() else []


def resolve_cells(source=None, targets=None, cells=None):
    """[(cell id, Situation, target)] from --situations (None / 'battery': the built-in and battery
    situation files; 'clutter': the clutter battery, ``throwing/situations/clutter/``; a folder of
    TOML files), --targets (replaces every situation's own targets)
    and --cells (cell ids NAME@D or situation names)."""
    import numpy as np

    from throwing.spec import DEFAULT_SPEC

    if source in (None, "battery"):
        sits = [load(n) for n in builtin_names() + battery_names()]
    else:
        d = named_folder(source)
        if not d.is_dir():
            raise FieldError("situations", f"{source}: not a folder of situation TOML files "
                            f"(or {' / '.join(repr(n) for n in ('battery',) + tuple(NAMED_FOLDERS))})")
        files = situation_files(source)
        if not files:
            raise FieldError("situations", f"{source}: the folder holds no .toml files")
        sits = [load(f) for f in files]
    if targets:
        base = [(s, float(t)) for s in sits for t in targets]
    else:
        base = [(s, float(t)) for s in sits for t in s.targets or ()]
        if not base:
            raise FieldError("situations", f"{source}: no file has a 'targets' key (give `targets`)")
    if cells:
        chosen = []
        for c in cells:
            hit = [b for b in base if _matches(c, b[0], b[1])]
            if not hit:
                raise UserError(f"unknown cell '{c}' (cells: {', '.join(cell_id(s, t) for s, t in base)})")
            chosen += [h for h in hit if h not in chosen]
        base = [b for b in base if b in chosen]  # in the source's order, as search-battery
    lo, hi = DEFAULT_SPEC.target_range
    out = []
    for s, t in base:
        if not (np.isfinite(t) and lo - 1e-12 <= t <= hi + 1e-12):
            raise UserError(f"target {t} m is outside the task's target range [{lo}, {hi}] m")
        cid = cell_id(s, t)
        if cid in [c[0] for c in out]:
            raise UserError(f"two cells are named {cid} (situation names must differ)")
        out.append((cid, s, t))
    return out
