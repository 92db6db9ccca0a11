"""What the service's work answers (no HTTP, no pool): a plan's and a simulation's answers, the
trajectories drawn in them, a MOTION.npz's bytes, the situations' listing and the spec for drawing.

Each runs on a worker (:class:`app.pool.Planner`) or in the thread pool, never on the event loop."""

import functools

import numpy as np

from throwing.errors import UserError

from .echo import short
from .requests import PlanRequest, MotionRequest, situation_of

#: Frames per second of the trajectories in an answer.
FPS = 60
#: Seconds of a throw an answer's trajectory draws at most: a real throw lands within a few; a motion
#: far outside the joint limits may fly for hours, which would be millions of frames.
MAX_DRAWN_SECONDS = 10.0
#: The fields of a search's summary that a plan's answer carries as they are.
PLAN_FIELDS = ("solved", "clean_on_mujoco", "verdict", "objective", "terms", "landing_x", "landing_error", "valid",
               "target_role", "window", "evaluations", "updates", "seconds", "stop_reason", "target", "space",
               "method", "backend", "seed")


def numpy_quiet(method):
    """Run a request's work with numpy's floating-point warnings off, as every command runs
    (app.cli.main): a finite motion far outside the joint limits overflows on its way to "no valid
    throw", and that is an answer, not a line in the server's log."""

    @functools.wraps(method)
    def quiet(*args, **kwargs):
        with np.errstate(over="ignore", invalid="ignore", divide="ignore", under="ignore"):
            return method(*args, **kwargs)
    return quiet


def plan_answer(req: PlanRequest, res, summary: dict, situation) -> dict:
    """The answer of ``POST /plan``: the found motion (of search result `res`), its situation, the
    fields of the search's `summary`, and (with ``req.trajectories``) the throw drawn on the request's
    backend, and on MuJoCo too with ``req.verify``."""
    out = {"theta_init": res.theta_init[0].tolist(), "weights": res.weights[0].tolist(),
           "situation": situation.to_toml_dict(), **{k: summary[k] for k in PLAN_FIELDS}}
    out["generator"] = summary.get("generator")
    out["planner"] = summary.get("planner")
    out["mujoco"] = summary.get("mujoco")
    if req.trajectories:
        draw(out, "trajectory", res.theta_init[0], res.weights[0], req.backend, situation, req.robot)
        if req.verify and req.backend != "mujoco":
            draw(out, "trajectory_mujoco", res.theta_init[0], res.weights[0], "mujoco", situation, req.robot)
    return out


def simulate_answer(req: MotionRequest) -> dict:
    """The answer of ``POST /simulate``: the landing and validity of the motion on its backend, the
    objective and terms of its situation (if one is given), and its trajectory for drawing."""
    from throwing import objective
    from throwing.backends import get_backend

    th = np.asarray(req.theta_init, dtype=np.float64)[None]
    w = np.asarray(req.weights, dtype=np.float64)[None]
    situation = None if req.situation is None else situation_of(req.situation)
    sim = get_backend(req.backend, req.robot, situation=situation)(th, w)
    x = float(sim["landing_x"][0])
    out = {"backend": req.backend, "landing_x": x if np.isfinite(x) else None,
           "released": bool(sim["released"][0]), "valid": bool(sim["valid"][0]),
           "within_limits": bool(sim["within_limits"][0]), "contact_at_start": bool(sim["contact_at_start"][0])}
    if situation is not None:
        target = req.target if req.target is not None else situation.default_target  # one of them: MotionRequest.check
        total, terms = objective.evaluate(th, w, situation, landing_x=sim["landing_x"], target=float(target),
                                          sim=sim if req.backend == "mujoco" else None)
        contacts = objective.contact_term(sim)  # MuJoCo's contacts with the solids count, as in its verdict
        if contacts is not None:
            total = total + contacts
            terms = {**terms, "contacts": contacts}
            out["arm_obstacle_contacts"] = int(np.asarray(sim["arm_obstacle_contacts"])[0])
            out["ball_obstacle_contact"] = bool(np.asarray(sim["ball_obstacle_contact"])[0])
        out["objective"] = float(total[0]) if np.isfinite(total[0]) else None
        out["terms"] = {k: float(v[0]) for k, v in terms.items()}
    if req.trajectories:
        draw(out, "trajectory", th[0], w[0], req.backend, situation, req.robot)
    return out


def draw(out, key, theta_init, weights, backend, situation, robot):
    """``out[key]``: the throw's trajectory; None where it cannot be drawn (a motion that drives MuJoCo
    unstable is simulated, as no valid throw, but has no states to draw), with ``out[key + "_problem"]``
    saying why: the simulation is still the answer."""
    try:
        out[key] = trajectory(theta_init, weights, backend, situation, robot)
    except UserError as e:
        out[key], out[key + "_problem"] = None, short(e)


def trajectory(theta_init, weights, backend="analytic", situation=None, robot="ideal", fps=FPS) -> dict:
    """The throw at `fps` frames/s for drawing: times, the joints' points [shoulder, elbow, wrist,
    tip] (K, 4, 2), the last link's absolute angle (K,) (the bowl's orientation), the ball's centre
    (K, 2); and landing_x, release_time, t_land [s]. Numbers rounded to 0.1 mm / 0.1 ms. At most
    :data:`MAX_DRAWN_SECONDS` are drawn (t_land is the throw's own)."""
    from throwing import kinematics, render
    from throwing.spec import DEFAULT_SPEC as spec

    throw = render.throw_of(np.asarray(theta_init, float), np.asarray(weights, float), backend, spec, robot,
                            situation=situation if backend == "mujoco" else None)
    frames = render.replay(throw, fps=fps, t_end=min(throw["t_end"], MAX_DRAWN_SECONDS))
    q = frames["q"]  # (K, 3)
    pts = kinematics.points(q, spec)  # (K, 3, 2)
    shoulder = np.broadcast_to(np.array([0.0, spec.shoulder_height]), (len(q), 1, 2))
    joints = np.concatenate([shoulder, pts], axis=1)
    lx = throw["landing_x"]
    return {"backend": backend, "fps": fps, "times": np.round(frames["times"], 4).tolist(),
            "joints": np.round(joints, 4).tolist(), "tip_angle": np.round(np.cumsum(q, 1)[:, 2], 4).tolist(),
            "ball": np.round(frames["ball"], 4).tolist(), "landing_x": None if not np.isfinite(lx) else float(lx),
            "release_time": float(throw["release_time"]) if np.isfinite(throw["release_time"]) else None,
            "t_land": float(throw["t_land"])}


def motion_npz(req: MotionRequest) -> bytes:
    """The bytes of a MOTION.npz of one motion (the format of ``throwing search --out``)."""
    import io

    from throwing import fileio
    from throwing.spec import DEFAULT_SPEC

    buf = io.BytesIO()
    meta = {"source": "throwing serve", "spec": DEFAULT_SPEC.to_dict(), "target": req.target,
            "situation": None if req.situation is None else situation_of(req.situation).to_dict()}
    arrays = {"theta_init": np.asarray(req.theta_init, float)[None], "weights": np.asarray(req.weights, float)[None]}
    if req.target is not None:
        arrays["target"] = np.array([float(req.target)])
    np.savez(buf, meta=np.array(fileio.json_text(meta, indent=None)), **arrays)
    return buf.getvalue()


_SITUATIONS = {}  # the listing of situations_list, by the situation files' names, sizes and times


def situations_list() -> list[dict]:
    """Every shipped situation as GET /situations lists it (about 460 files): read once and kept while
    the files are unchanged (it took 2-3 s, on the event loop, on every request)."""
    from throwing.situation import BUILTIN_DIR

    key = tuple(sorted((str(p), st.st_size, st.st_mtime_ns) for p in BUILTIN_DIR.rglob("*.toml")
                       for st in (p.stat(),)))
    if key not in _SITUATIONS:
        _SITUATIONS.clear()
        _SITUATIONS[key] = _read_situations()
    return _SITUATIONS[key]


def _read_situations() -> list[dict]:
    """Every shipped situation, read from its file: the built-ins, the battery, clutter and both room splits."""
    from throwing.situation import battery_names, builtin_names, clutter_names, load, room_names

    out = []
    for group, names in (("builtin", builtin_names()), ("battery", battery_names()), ("clutter", clutter_names()),
                         ("rooms-dev", room_names("rooms-dev")), ("rooms-test", room_names("rooms-test"))):
        for name in names:
            s = load(name)
            out.append({"name": name, "group": group, "description": s.description,
                        "situation": s.to_toml_dict(), "default_target": s.default_target})
    return out


def spec_for_drawing() -> dict:
    """``GET /spec``: the task specification, with the bowl's half width and the tip's reach (the studio
    draws the arm from it)."""
    from throwing import geometry
    from throwing.spec import DEFAULT_SPEC as spec

    out = spec.to_dict()
    out["bowl_half_width"] = geometry.bowl_half_width(spec)
    out["tip_reach"] = geometry.tip_reach(spec)
    return out
