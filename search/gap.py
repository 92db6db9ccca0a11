"""The measured gap between the analytic backend and MuJoCo on throws in cluttered rooms, term by term.

:func:`measure` takes the first rooms of a split (``rooms-dev`` / ``rooms-test``: the room TOML files
of ``throwing/situations/<split>/`` where that folder holds some, else the split's draw,
:func:`throwing.rooms.draw`) and, for each room, stored throws (a dataset of ``throwing data``)
landing within :data:`NEAR` of its target, drawn with ``numpy.random.default_rng(seed)`` (one stream,
room after room, so the first k rooms of a run are those of a run on k rooms). Each room's throws
are simulated in one batch on each of three simulators: the analytic backend, MuJoCo with the room's
solids as geoms, and MuJoCo without them (free flight). It reports, term by term:

1. ``release``: release time (``release_index * dt`` [ms], and the continuous ``release_time``),
   position (x, z [mm]) and velocity (vx, vz [mm/s]), analytic against MuJoCo without solids (the
   model's own gap, no solid in the way), among throws released on both;
2. ``free_flight``: |landing analytic - landing MuJoCo without solids| [cm] (MuJoCo's landing is
   where the ball's centre reaches z = ball_radius, as the objective's flight; ``landing_z0_cm``
   compares at z = 0, the analytic backend's plane);
3. ``verdict``: the analytic clutter terms (:func:`throwing.objective.evaluate` with the analytic
   release state and landing) against MuJoCo's contacts, a 2x2 table for the arm (terms ``box`` +
   ``ceiling`` against ``arm_obstacle_contacts > 0``), the ball (``ball_box`` + ``ball_ceiling`` + the
   basket's walls against ``ball_obstacle_contact``) and both (``any``). The landing never enters: a
   room without a basket is evaluated with ``target_role = "condition"`` (no window), and a basket
   term's part for a landing outside the basket's inside is taken out of it (a miss, not a contact);
4. ``margin``: for each margin of :data:`MARGINS`, the room grown by it (:func:`search.planner.
   margin_situation`, window margin 0): the throws whose analytic clutter terms are all 0 there
   (``clear``), how many of those are clean on MuJoCo (no contact of the arm or the ball; ``clean``,
   ``clean_share``; ``clean_valid``: clean and a valid throw), and how many MuJoCo-clean throws the
   margin turns away (``clean_lost``): the table behind the planner's margin;
5. ``window``: for throws clear on the analytic backend (margin 0) and clean on MuJoCo, both landings
   finite: |landing analytic - landing MuJoCo with solids| [cm] and the share within 1, 2, 3 cm.

Statistics of a difference are over its absolute value: median, p90, p99, max (and the signed
median, the bias, analytic minus MuJoCo); None where no throw qualifies. The result is plain JSON
(:func:`throwing.fileio.plain`); :func:`format_table` renders it as markdown tables.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from throwing.errors import UserError, check_integer
from throwing.spec import DEFAULT_SPEC, TaskSpec

#: Version of the result dict.
GAP_FORMAT = 1
#: Stored throws are drawn among those landing this close to a room's target [m].
NEAR = 0.05
#: The clearance margins of the margin table [m].
MARGINS = (0.0, 0.005, 0.01, 0.02)
#: Landing differences whose shares the window table gives [cm].
WITHIN_CM = (1, 2, 3)
#: The arm's and the ball's clutter terms (:data:`throwing.objective.CLUTTER_TERMS`).
ARM_TERMS = ("box", "ceiling")
BALL_TERMS = ("ball_box", "ball_ceiling", "basket")

#: One-line caption of each table of :func:`format_table`, by the result's key.
CAPTIONS = {
    "release": "Release: analytic vs MuJoCo without solids, among throws released on both (|difference|).",
    "free_flight": "Free-flight landing: |landing analytic - landing MuJoCo without solids| [cm].",
    "verdict": "Clearance verdict: analytic clutter terms (clear: all 0) vs MuJoCo contacts with the solids.",
    "margin": "Clearance margin: throws clear of the room grown by m on the analytic backend, and how many "
              "are clean on MuJoCo.",
    "window": "Landing window: throws clear on analytic and clean on MuJoCo, |landing analytic - landing "
              "MuJoCo with solids| [cm].",
}


# ---------------------------------------------------------------------------- rooms and throws
def _kinds_of(name: str) -> list[str]:
    """A room's component kinds from its name (``dev012-fence+ceiling+flat``); [] if it has none."""
    from throwing.rooms import KINDS

    tag = name.split("-", 1)[1] if "-" in name else ""
    return [k for k in tag.split("+") if k in KINDS]


def split_rooms(split: str, rooms: int) -> tuple[list[dict], str]:
    """The first `rooms` rooms of `split` as [{situation, target, kinds, name}] and their source:
    ``"toml"`` (the split's folder of room files, by file name) or ``"draw"``."""
    from search.rooms import SPLITS

    if split not in SPLITS:
        raise UserError(f"unknown split '{split}' (choose from {', '.join(SPLITS)})")
    from throwing import situation as S

    folder = S.BUILTIN_DIR / split
    files = sorted(folder.glob("*.toml")) if folder.is_dir() else []
    if files:
        if rooms > len(files):
            raise UserError(f"split {split} has {len(files)} room files in {folder}, asked for {rooms}")
        out = []
        for path in files[:rooms]:
            s = S.load(path)
            if not s.targets:
                raise UserError(f"room file {path} has no targets")
            out.append({"situation": s, "target": float(s.targets[0]), "kinds": _kinds_of(s.name), "name": s.name})
        return out, "toml"
    from throwing import rooms as R

    cfg = SPLITS[split]
    if rooms > cfg["n"]:
        raise UserError(f"split {split} draws {cfg['n']} rooms, asked for {rooms}")
    # draw(n)[:k] == draw(k): each room's draw depends only on its own index
    drawn = R.draw(min(rooms, cfg["n"]), seed=cfg["seed"], prefix=cfg["prefix"])[:rooms]
    return [{"situation": r.situation, "target": float(r.target), "kinds": list(r.kinds), "name": r.name}
            for r in drawn], "draw"


def pick_throws(landing_x, target: float, per_room: int, rng) -> tuple[np.ndarray, int]:
    """Indices of up to `per_room` stored throws landing within :data:`NEAR` of `target` (sorted), and
    how many qualified."""
    near = np.flatnonzero(np.abs(np.asarray(landing_x) - target) <= NEAR)
    if len(near) <= per_room:
        return near, len(near)
    return np.sort(rng.choice(near, size=per_room, replace=False)), len(near)


# ---------------------------------------------------------------------------- terms
def _verdict_room(situation):
    """The room the clearance verdict evaluates: without a landing window (a basket keeps its own)."""
    if situation.basket is None:
        return dataclasses.replace(situation, target_role="condition", landing_tolerance=None)
    return situation


def clutter_parts(th, w, situation, sim, landing, target, spec: TaskSpec = DEFAULT_SPEC) -> dict:
    """The analytic clutter terms of N throws in `situation` (release state `sim`, landing `landing`),
    summed into {"arm": (N,), "ball": (N,)}; a basket term without its landing part (its walls only)."""
    from throwing import geometry, objective

    n = len(th)
    with np.errstate(invalid="ignore", over="ignore"):
        _, terms = objective.evaluate(th, w, situation, spec, landing_x=landing, target=target, sim=sim)
    terms = {k: np.asarray(v, dtype=float) for k, v in terms.items() if k in objective.CLUTTER_TERMS}
    if "basket" in terms:
        lo, hi = geometry.basket_inside(situation.basket, spec)
        x = np.where(np.isfinite(landing), landing, 0.0)  # as the term: no throw lands at x = 0
        miss = np.maximum(lo - x, 0.0) + np.maximum(x - hi, 0.0)
        terms["basket"] = np.maximum(terms["basket"] - miss, 0.0)
    zero = np.zeros(n)
    arm = sum((terms.get(k, zero) for k in ARM_TERMS), zero)
    ball = sum((terms.get(k, zero) for k in BALL_TERMS), zero)
    # a NaN term (a throw without a finite release state) is not clear
    return {"arm": np.where(np.isnan(arm), np.inf, arm), "ball": np.where(np.isnan(ball), np.inf, ball)}


# ---------------------------------------------------------------------------- statistics
def _f(x):
    x = float(x)
    return x if np.isfinite(x) else None


def stats(diff) -> dict:
    """{n, median, p90, p99, max, median_signed} of the finite values of `diff` (their absolute values;
    the signed median is the bias); None where there are none."""
    d = np.asarray(diff, dtype=float)
    d = d[np.isfinite(d)]
    a = np.abs(d)
    if not len(d):
        return {"n": 0, "median": None, "p90": None, "p99": None, "max": None, "median_signed": None}
    return {"n": int(len(d)), "median": _f(np.median(a)), "p90": _f(np.percentile(a, 90)),
            "p99": _f(np.percentile(a, 99)), "max": _f(a.max()), "median_signed": _f(np.median(d))}


def table2x2(clear, contact) -> dict:
    """The 2x2 table analytic clear / blocked x MuJoCo clean / contact, and the agreement share."""
    clear, contact = np.asarray(clear, dtype=bool), np.asarray(contact, dtype=bool)
    t = {"analytic_clear": {"mujoco_clean": int((clear & ~contact).sum()),
                            "mujoco_contact": int((clear & contact).sum())},
         "analytic_blocked": {"mujoco_clean": int((~clear & ~contact).sum()),
                              "mujoco_contact": int((~clear & contact).sum())}}
    n = int(len(clear))
    agree = t["analytic_clear"]["mujoco_clean"] + t["analytic_blocked"]["mujoco_contact"]
    return {"table": t, "n": n, "agreement": agree / n if n else None}


# ---------------------------------------------------------------------------- the measurement
def _room_run(room, th, w, spec):
    """Every per-throw array of one room's throws (one batched call per simulator)."""
    from search.planner import margin_situation
    from throwing import analytic
    from throwing.backends import get_backend

    s, target = room["situation"], room["target"]
    a = analytic.simulate(th, w, spec)
    m = get_backend("mujoco", situation=s)(th, w, spec)
    f = get_backend("mujoco")(th, w, spec)
    landing_a = np.asarray(a["landing_x"], dtype=float)
    base = _verdict_room(s)
    clear = {}
    for mg in MARGINS:
        grown = base if mg == 0 else margin_situation(base, mg, 0.0, spec=spec)
        parts = clutter_parts(th, w, grown, a, landing_a, target, spec)
        clear[mg] = {"arm": parts["arm"] <= 0, "ball": parts["ball"] <= 0}
    arm_contact = np.asarray(m["arm_obstacle_contacts"]) > 0
    ball_contact = np.asarray(m["ball_obstacle_contact"], dtype=bool)
    return {
        "a_released": np.asarray(a["released"], dtype=bool), "f_released": np.asarray(f["released"], dtype=bool),
        "a_index": np.asarray(a["release_index"], dtype=np.int64),
        "f_index": np.asarray(f["release_index"], dtype=np.int64),
        "a_time": np.asarray(a["release_time"], dtype=float), "f_time": np.asarray(f["release_time"], dtype=float),
        "a_pos": np.asarray(a["release_pos"], dtype=float), "f_pos": np.asarray(f["release_pos"], dtype=float),
        "a_vel": np.asarray(a["release_vel"], dtype=float), "f_vel": np.asarray(f["release_vel"], dtype=float),
        "a_landing": landing_a, "f_landing": np.asarray(f["landing_x"], dtype=float),
        "f_landing_z0": np.asarray(f["landing_x_z0"], dtype=float),
        "m_landing": np.asarray(m["landing_x"], dtype=float),
        "m_landing_z0": np.asarray(m["landing_x_z0"], dtype=float),
        "m_valid": np.asarray(m["valid"], dtype=bool),
        "arm_contact": arm_contact, "ball_contact": ball_contact,
        **{f"clear_arm_{mg}": clear[mg]["arm"] for mg in MARGINS},
        **{f"clear_ball_{mg}": clear[mg]["ball"] for mg in MARGINS},
    }


def measure(split: str, rooms: int, per_room: int, data: str, seed: int, *, quiet: bool = False,
            spec: TaskSpec = DEFAULT_SPEC) -> dict:
    """The analytic-MuJoCo gap on `per_room` stored throws (dataset `data`) near the target of each of
    the first `rooms` rooms of `split`, drawn with seed `seed` (see the module docstring). Returns a
    JSON-able dict: the inputs, ``n_throws``, ``per_room_detail`` and one entry per table
    (``release``, ``free_flight``, ``verdict``, ``margin``, ``window``). quiet: no progress bar."""
    from throwing.fileio import plain
    from throwing.progress import bar
    from training.dataset import load_dataset

    rooms = check_integer(rooms, "rooms", lo=1)
    per_room = check_integer(per_room, "per_room", lo=1)
    seed = check_integer(seed, "seed", lo=0)
    room_list, source = split_rooms(split, rooms)
    th_all, w_all, x_all, _ = load_dataset(data, spec)
    rng = np.random.default_rng(seed)
    runs, detail = [], []
    pb = bar(total=len(room_list), desc="gap", unit="room", quiet=quiet)
    try:
        for room in room_list:
            idx, n_near = pick_throws(x_all, room["target"], per_room, rng)
            d = {"name": room["name"], "target": room["target"], "kinds": room["kinds"],
                 "near": int(n_near), "n": int(len(idx))}
            if len(idx):
                th = np.ascontiguousarray(th_all[idx])
                w = np.ascontiguousarray(w_all[idx])
                r = _room_run(room, th, w, spec)
                runs.append(r)
                d.update(arm_contacts=int(r["arm_contact"].sum()), ball_contacts=int(r["ball_contact"].sum()),
                         clear=int((r["clear_arm_0.0"] & r["clear_ball_0.0"]).sum()),
                         clean=int((~r["arm_contact"] & ~r["ball_contact"]).sum()))
            detail.append(d)
            pb.update(1)
    finally:
        pb.close()
    cat = {k: np.concatenate([r[k] for r in runs]) for k in runs[0]} if runs else None
    out = {"kind": "backend-gap", "format": GAP_FORMAT, "split": split, "source": source, "rooms": rooms,
           "per_room": per_room, "seed": seed, "data": Path(str(data)).name, "near_m": NEAR,
           "n_throws": int(sum(d["n"] for d in detail)), "per_room_detail": detail}
    out.update(_tables(cat, spec))
    return plain(out)


def _tables(c, spec) -> dict:
    if c is None:
        empty = np.zeros(0)
        c = {k: empty.astype(bool) for k in ("a_released", "f_released", "m_valid", "arm_contact", "ball_contact",
                                              *(f"clear_{p}_{mg}" for p in ("arm", "ball") for mg in MARGINS))}
        c.update({k: empty for k in ("a_index", "f_index", "a_time", "f_time", "a_landing", "f_landing",
                                     "f_landing_z0", "m_landing", "m_landing_z0")})
        c.update(a_pos=np.zeros((0, 2)), f_pos=np.zeros((0, 2)), a_vel=np.zeros((0, 2)), f_vel=np.zeros((0, 2)))
    both = c["a_released"] & c["f_released"]
    ms, mm = 1e3, 1e3
    release = {
        "released_analytic": int(c["a_released"].sum()), "released_mujoco": int(c["f_released"].sum()),
        "released_both": int(both.sum()), "n": int(len(both)),
        "time_ms": stats((c["a_index"][both] - c["f_index"][both]) * spec.dt * ms),
        "time_raw_ms": stats((c["a_time"][both] - c["f_time"][both]) * ms),
        "x_mm": stats((c["a_pos"][both, 0] - c["f_pos"][both, 0]) * mm),
        "z_mm": stats((c["a_pos"][both, 1] - c["f_pos"][both, 1]) * mm),
        "vx_mm_s": stats((c["a_vel"][both, 0] - c["f_vel"][both, 0]) * mm),
        "vz_mm_s": stats((c["a_vel"][both, 1] - c["f_vel"][both, 1]) * mm),
    }
    lands = np.isfinite(c["a_landing"]) & np.isfinite(c["f_landing"])
    free_flight = {"n": int(len(lands)), "landed_both": int(lands.sum()),
                   "landing_cm": stats((c["a_landing"] - c["f_landing"])[lands] * 100),
                   "landing_z0_cm": stats((c["a_landing"] - c["f_landing_z0"])[lands] * 100)}
    arm_clear, ball_clear = c["clear_arm_0.0"], c["clear_ball_0.0"]
    contact = c["arm_contact"] | c["ball_contact"]
    verdict = {"arm": table2x2(arm_clear, c["arm_contact"]), "ball": table2x2(ball_clear, c["ball_contact"]),
               "any": table2x2(arm_clear & ball_clear, contact)}
    margin = []
    for mg in MARGINS:
        clear = c[f"clear_arm_{mg}"] & c[f"clear_ball_{mg}"]
        n_clear, clean = int(clear.sum()), int((clear & ~contact).sum())
        margin.append({"margin_m": mg, "clear": n_clear, "clean": clean,
                       "clean_share": clean / n_clear if n_clear else None,
                       "clean_valid": int((clear & ~contact & c["m_valid"]).sum()),
                       "clean_lost": int((~clear & ~contact).sum()), "n": int(len(clear))})
    ok = arm_clear & ball_clear & ~contact & np.isfinite(c["a_landing"]) & np.isfinite(c["m_landing"])
    d_cm = np.abs(c["a_landing"] - c["m_landing"])[ok] * 100
    window = {"n": int(ok.sum()), "landing_cm": stats((c["a_landing"] - c["m_landing"])[ok] * 100),
              "landing_z0_cm": stats((c["a_landing"] - c["m_landing_z0"])[ok] * 100),
              "within": {str(k): (float((d_cm <= k).mean()) if len(d_cm) else None) for k in WITHIN_CM}}
    return {"release": release, "free_flight": free_flight, "verdict": verdict, "margin": margin, "window": window}


# ---------------------------------------------------------------------------- tables for people
def _num(x, digits=2):
    if x is None:
        return "-"
    if isinstance(x, int):
        return str(x)
    return f"{x:.{digits}f}"


def _pct(x):
    return "-" if x is None else f"{100 * x:.1f}%"


def _stats_rows(rows) -> list[str]:
    lines = ["| term | n | median | p90 | p99 | max | bias (median, signed) |", "|---|---:|---:|---:|---:|---:|---:|"]
    for label, s in rows:
        lines.append(f"| {label} | {s['n']} | {_num(s['median'])} | {_num(s['p90'])} | {_num(s['p99'])} | "
                     f"{_num(s['max'])} | {_num(s['median_signed'])} |")
    return lines


def format_table(result: dict) -> str:
    """The result of :func:`measure` as markdown tables, each under a one-line caption."""
    r = result
    out = [f"Backend gap on {r['n_throws']} stored throws ({r['data']}, within {100 * r['near_m']:.0f} cm of the "
           "target), "
           f"{r['rooms']} rooms of {r['split']} ({r['source']}), {r['per_room']} per room, seed {r['seed']}.", ""]
    rel = r["release"]
    out += [f"**{CAPTIONS['release']}** Released: analytic {rel['released_analytic']}, MuJoCo "
            f"{rel['released_mujoco']}, both {rel['released_both']} of {rel['n']}.", ""]
    out += _stats_rows([("time (release_index x dt) [ms]", rel["time_ms"]),
                        ("time (release_time) [ms]", rel["time_raw_ms"]),
                        ("x [mm]", rel["x_mm"]), ("z [mm]", rel["z_mm"]),
                        ("vx [mm/s]", rel["vx_mm_s"]), ("vz [mm/s]", rel["vz_mm_s"])]) + [""]
    ff = r["free_flight"]
    out += [f"**{CAPTIONS['free_flight']}** Landed on both: {ff['landed_both']} of {ff['n']}.", ""]
    out += _stats_rows([("landing (MuJoCo at z = ball radius) [cm]", ff["landing_cm"]),
                        ("landing (MuJoCo at z = 0) [cm]", ff["landing_z0_cm"])]) + [""]
    out += [f"**{CAPTIONS['verdict']}**", "",
            "| part | n | clear & clean | clear & contact | blocked & clean | blocked & contact | agreement |",
            "|---|---:|---:|---:|---:|---:|---:|"]
    for part, label in (("arm", "arm (box, ceiling)"), ("ball", "ball (ball_box, ball_ceiling, basket walls)"),
                        ("any", "any")):
        v = r["verdict"][part]
        t = v["table"]
        out.append(f"| {label} | {v['n']} | {t['analytic_clear']['mujoco_clean']} | "
                   f"{t['analytic_clear']['mujoco_contact']} | "
                   f"{t['analytic_blocked']['mujoco_clean']} | {t['analytic_blocked']['mujoco_contact']} | "
                   f"{_pct(v['agreement'])} |")
    out += ["", f"**{CAPTIONS['margin']}**", "",
            "| margin [mm] | clear (analytic) | clean on MuJoCo | clean share | clean & valid | clean turned away |",
            "|---:|---:|---:|---:|---:|---:|"]
    for row in r["margin"]:
        out.append(f"| {1000 * row['margin_m']:.0f} | {row['clear']} | {row['clean']} | {_pct(row['clean_share'])} | "
                   f"{row['clean_valid']} | {row['clean_lost']} |")
    win = r["window"]
    out += ["", f"**{CAPTIONS['window']}** Within 1 / 2 / 3 cm: "
            + " / ".join(_pct(win["within"][str(k)]) for k in WITHIN_CM) + f" of {win['n']}.", ""]
    out += _stats_rows([("landing (MuJoCo at z = ball radius) [cm]", win["landing_cm"]),
                        ("landing (MuJoCo at z = 0) [cm]", win["landing_z0_cm"])])
    return "\n".join(out) + "\n"
