"""`throwing serve`: the planning service (an HTTP JSON API on FastAPI) and the studio.

The generator is loaded once; ``POST /plan`` answers a situation and a target with a motion,
its objective terms and the arm's and the ball's trajectories for drawing, in tens of
milliseconds. Endpoints (the OpenAPI page is ``/docs``, its JSON ``/openapi.json``):

- ``POST /plan``: :class:`PlanRequest` (the fields of ``throwing search``, one declaration:
  :class:`search.requests.SearchRequest`) -> the found motion, solved, objective and terms,
  landing, evaluations, seconds, trajectories; with ``verify`` the MuJoCo verdict.
- ``POST /simulate``: :class:`SimulateRequest` -> landing, validity, trajectories (and the
  objective of a situation, if one is given).
- ``GET /situations``: the built-ins and both batteries, as bodies ``/plan`` takes.
- ``GET /spec``: the task specification (the studio draws the arm from it).
- ``GET /health``: the generator, the workers, the queue.
- ``GET /``: the studio (static files of ``app/studio``, no build step, no network).

Promises (docs/reliability.md, "Planning service"; tests/test_service.py):

- searches run off the event loop on ``workers`` threads; at most ``queue`` more wait; a full
  queue answers 503 with ``Retry-After``; each request has a budget cap and a time limit;
- bad bodies answer 422 naming the field (``loc``); the server stays up;
- the server reads no path a client names: situations by body or by built-in name,
  generators by shipped name;
- it binds to 127.0.0.1 unless told otherwise.
"""


import asyncio
import dataclasses
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from search.requests import SearchRequest
from throwing.contract import FieldError, Request, param
from throwing.errors import UserError
from throwing.situation import MAX_TOML_BYTES

STUDIO_DIR = Path(__file__).with_name("studio")
#: Largest budget (simulated motions) of one /plan; the time limit bounds it too.
MAX_PLAN_EVALUATIONS = 200_000
#: Largest population of one /plan, and most restarts.
MAX_PLAN_POPSIZE = 4096
MAX_PLAN_RESTARTS = 4
#: Default seconds a /plan may search before it answers with its best motion so far.
TIME_LIMIT = 10.0
#: Frames per second of the trajectories in an answer.
FPS = 60
#: Seconds of a throw an answer's trajectory draws at most: a real throw lands within a few; a motion
#: far outside the joint limits may fly for hours, which would be millions of frames.
MAX_DRAWN_SECONDS = 10.0


@dataclass(frozen=True)
class PlanRequest(SearchRequest):
    """``POST /plan``: a search, with the service's limits. ``situation`` is a dict of the TOML keys
    (boxes as a list under ``box``) or the name of a built-in; never a path. ``checkpoint`` is a
    shipped name."""

    verify: bool = param(False, "also judge the motion on MuJoCo, the situation's solids as geoms "
                                "(landing, contacts, solved)", "bool")
    trajectories: bool = param(True, "include the arm's and the ball's trajectories for drawing", "bool",
                               cli=False)

    def check(self):
        super().check()
        check_situation_value(self.situation)
        if self.checkpoint is not None:
            from training.generators import shipped_names

            if self.checkpoint not in shipped_names():
                self.fail("checkpoint", f"'{self.checkpoint[:60]}' is not a shipped generator "
                                        f"({', '.join(shipped_names())})")
        if self.popsize > MAX_PLAN_POPSIZE:
            self.fail("popsize", f"must be <= {MAX_PLAN_POPSIZE} here, got {self.popsize}")
        if self.restarts > MAX_PLAN_RESTARTS:
            self.fail("restarts", f"must be <= {MAX_PLAN_RESTARTS} here, got {self.restarts}")
        budget = self.budget if self.budget is not None else self.max_updates * self.popsize
        if budget > MAX_PLAN_EVALUATIONS:
            self.fail("budget" if self.budget is not None else "max_updates",
                      f"gives {budget:,} evaluations, more than this service's {MAX_PLAN_EVALUATIONS:,}")


@dataclass(frozen=True)
class SimulateRequest(Request):
    """``POST /simulate``: one motion on one backend."""

    theta_init: object = param(None, "initial joint angles [rad], 3 numbers", "any")
    weights: object = param(None, "primitive weights [rad], 3 lists of n_primitives numbers", "any")
    backend: str = param("analytic", "where the throw is simulated", "choice", choices=("analytic", "mujoco"))
    robot: str = param("ideal", "MuJoCo robot: ideal or servo", "choice", choices=("ideal", "servo"))
    situation: object = param(None, "optional: a situation (object or built-in name) whose objective to report; "
                                    "on MuJoCo its solids are in the scene", "any", optional=True)
    target: float | None = param(None, "optional: the target of the situation's objective [m]", "float",
                                 optional=True)
    trajectories: bool = param(True, "include the trajectories for drawing", "bool")

    def check(self):
        from throwing.backends import check_robot_applies
        from throwing.errors import check_motion_array
        from throwing.spec import DEFAULT_SPEC

        # the simulators' own rule for a motion's numbers (real and finite)
        for name, shape in (("theta_init", (DEFAULT_SPEC.n_joints,)),
                            ("weights", (DEFAULT_SPEC.n_joints, DEFAULT_SPEC.n_primitives))):
            try:
                check_motion_array(getattr(self, name), "it", shape)
            except UserError as e:
                self.fail(name, str(e).removeprefix("it "))
        try:  # as `throwing simulate --robot servo` without --backend mujoco: refused, not ignored
            check_robot_applies(self.backend, self.robot)
        except UserError:
            self.fail("robot", f"'{self.robot}' applies to the mujoco backend; the analytic one has no robot "
                               "(send backend \"mujoco\")")
        if self.situation is not None:
            check_situation_value(self.situation)


def check_situation_value(value):
    """The service's rule for a ``situation``: a built-in or battery name (never a path: names
    are checked against the list, nothing is opened), an object of situation keys, or a Situation
    already parsed from one; FieldError otherwise."""
    from throwing.situation import Situation, battery_names, builtin_names, clutter_names

    if isinstance(value, str):
        if value not in builtin_names() + battery_names() + clutter_names():
            raise FieldError("situation", f"'{value[:60]}' is not a built-in situation (see GET /situations); "
                                          "send the situation's keys as an object")
    elif not isinstance(value, (dict, Situation)):
        raise FieldError("situation", "must be an object of situation keys or a built-in name")


def situation_of(value):
    """The Situation of a value that passed :func:`check_situation_value`."""
    from search.requests import situation_of as parse

    check_situation_value(value)
    return parse(value)


# ---------------------------------------------------------------- the planner (no HTTP in here)
class Overloaded(Exception):
    """The queue is full."""


def _numpy_quiet(method):
    """Run a request's work with numpy's floating-point warnings off, as every command runs
    (app.cli.main): a finite motion far outside the joint limits overflows on its way to "no valid
    throw", and that is an answer, not a line in the server's log."""
    import functools

    @functools.wraps(method)
    def quiet(*args, **kwargs):
        with np.errstate(over="ignore", invalid="ignore", divide="ignore", under="ignore"):
            return method(*args, **kwargs)
    return quiet


class Planner:
    """The loaded generator(s), a bounded pool of search workers, and the answers' shapes.

    processes: run the searches in ``workers`` processes (each loads the generator once, at start)
    instead of threads of this one: searches are mostly Python and numpy on small arrays, which
    hold the GIL, so threads share one core while processes use all (``throwing serve``'s default;
    the in-process tests use threads). Either way the answers are the same."""

    def __init__(self, checkpoint=None, workers=2, queue=16, time_limit=TIME_LIMIT, processes=False):
        self.workers, self.queue, self.time_limit = int(workers), int(queue), float(time_limit)
        self.processes = bool(processes)
        self.pending = 0
        self.checkpoint = checkpoint
        self.served = 0
        self._lock = threading.Lock()
        self._generators = {}
        if self.processes:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor

            self.pool = ProcessPoolExecutor(self.workers, mp_context=multiprocessing.get_context("spawn"),
                                            initializer=_worker_init, initargs=(checkpoint, self.time_limit))
            # start (and warm) every worker now, not on a client's first request
            infos = [f.result() for f in [self.pool.submit(_worker_call, "describe", None) for _ in range(self.workers)]]
            self.info = infos[0]
            return
        import torch

        from training.generators import load_generator

        # One torch thread, as a command-line search generates (search.engine.torch_threads): the
        # answers do not depend on a thread count that parallel searches would otherwise change.
        torch.set_num_threads(1)
        self.pool = ThreadPoolExecutor(self.workers, thread_name_prefix="plan")
        default = load_generator(checkpoint, device="cpu")
        self._generators[(checkpoint, default.refine_steps, None)] = default
        self.info = {"generator": default.name, "family": default.family}
        # One small plan first: torch's and the simulators' lazy set-up is paid here, not by a client.
        self.plan(PlanRequest(situation="l1", target=1.0, popsize=8, max_updates=1, trajectories=True).validated())
        self.served = 0

    def describe(self, _=None) -> dict:
        return self.info

    def generator(self, req: PlanRequest):
        from training.generators import load_generator

        key = (req.checkpoint if req.checkpoint is not None else self.checkpoint, req.refine_steps, req.temperature)
        with self._lock:
            if key not in self._generators:
                if len(self._generators) >= 8:  # a bounded cache: the oldest one goes (never the first)
                    self._generators.pop(list(self._generators)[1])
                self._generators[key] = load_generator(key[0], device="cpu", refine_steps=req.refine_steps,
                                                       temperature=req.temperature)
            return self._generators[key]

    async def _run(self, call):
        """Run call() on the thread pool (or, with a process pool, `call` is (kind, req) for the
        workers); Overloaded when workers + queue requests are already in."""
        if self.pending >= self.workers + self.queue:
            raise Overloaded
        self.pending += 1
        try:
            if self.processes:
                return await asyncio.wrap_future(self.pool.submit(_worker_call, *call))
            return await asyncio.get_running_loop().run_in_executor(self.pool, call)
        finally:
            self.pending -= 1

    async def submit(self, kind: str, req):
        """The answer of ``plan`` or ``simulate`` for a checked request, computed on a worker."""
        out = await self._run((kind, req) if self.processes else (lambda: getattr(self, kind)(req)))
        if kind == "plan":
            self.served += 1
        return out

    def close(self):
        self.pool.shutdown(wait=False, cancel_futures=True)

    @_numpy_quiet
    def plan(self, req: PlanRequest) -> dict:
        from search import engine, requests

        situation = situation_of(req.situation)
        target = requests.resolve_target(req, situation)
        gen = self.generator(req) if req.space == "latent" else None
        deadline = time.perf_counter() + self.time_limit
        res, summary = requests.run(dataclasses.replace(req, verify=False), situation, target, generator=gen,
                                    deadline=deadline)
        out = {"theta_init": res.theta_init[0].tolist(), "weights": res.weights[0].tolist(),
               "situation": situation.to_toml_dict(), **{k: summary[k] for k in (
                   "solved", "objective", "terms", "landing_x", "landing_error", "valid", "evaluations", "updates",
                   "seconds", "stop_reason", "target", "space", "method", "backend", "seed")}}
        out["generator"] = summary.get("generator")
        out["mujoco"] = None
        if req.verify:
            v = engine.mujoco_verdict(res.theta_init, res.weights, situation, target, robot=req.robot)
            out["mujoco"] = {k: (None if isinstance(v[k], float) and not np.isfinite(v[k]) else v[k]) for k in v}
        if req.trajectories:
            out["trajectory"] = trajectory(res.theta_init[0], res.weights[0], req.backend, situation, req.robot)
            if req.verify and req.backend != "mujoco":
                out["trajectory_mujoco"] = trajectory(res.theta_init[0], res.weights[0], "mujoco", situation,
                                                      req.robot)
        return out

    @_numpy_quiet
    def simulate(self, req: SimulateRequest) -> dict:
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
            target = req.target if req.target is not None else situation.default_target
            if target is None:
                req.fail("target", "is required with a situation (except one with a basket)")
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
            out["trajectory"] = trajectory(th[0], w[0], req.backend, situation, req.robot)
        return out


_WORKER = None


def _worker_init(checkpoint, time_limit):
    """A search process: one thread for torch, and its own (warmed) planner."""
    global _WORKER
    import torch

    torch.set_num_threads(1)
    _WORKER = Planner(checkpoint, workers=1, queue=0, time_limit=time_limit)


def _worker_call(kind, req):
    try:
        return getattr(_WORKER, kind)(req)
    except UserError as e:  # FieldError and UserError cross the process boundary as themselves
        raise e from None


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


def motion_npz(req: SimulateRequest) -> bytes:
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


def situation_from_toml(text: str):
    from throwing.situation import from_dict, parse_toml

    try:
        d = parse_toml(text, "the TOML")
    except UserError as e:
        raise FieldError("toml", str(e)[:200]) from None
    d.setdefault("name", "custom")
    try:
        return from_dict(d, where="situation")
    except UserError as e:
        raise FieldError("toml", str(e)) from None


def situations_list() -> list[dict]:
    from throwing.situation import battery_names, builtin_names, clutter_names, load

    out = []
    for group, names in (("builtin", builtin_names()), ("battery", battery_names()), ("clutter", clutter_names())):
        for name in names:
            s = load(name)
            out.append({"name": name, "group": group, "description": s.description,
                        "situation": s.to_toml_dict(), "default_target": s.default_target})
    return out


def spec_for_drawing() -> dict:
    from throwing import geometry
    from throwing.spec import DEFAULT_SPEC as spec

    out = spec.to_dict()
    out["bowl_half_width"] = geometry.bowl_half_width(spec)
    out["tip_reach"] = geometry.tip_reach(spec)
    return out


# ---------------------------------------------------------------- HTTP
def _pydantic_model(cls, name):
    """A pydantic model of request class `cls` for FastAPI: types and docs only (the bounds are
    checked once, by ``cls.validated``, and answered as 422 naming the field)."""
    from typing import Annotated, Any, Literal, Optional, Union

    from pydantic import BeforeValidator, ConfigDict, Field, StrictBool, create_model

    def not_bool(value):  # JSON true/false is no number (pydantic would read it as 1 / 0)
        if isinstance(value, bool):
            raise ValueError(f"must be a number, got {str(value).lower()}")
        return value

    # Numbers: never a bool; true/false: only JSON's true and false (pydantic's lax mode reads 1, "yes", ...)
    types = {"int": Annotated[int, BeforeValidator(not_bool)], "float": Annotated[float, BeforeValidator(not_bool)],
             "bool": StrictBool, "str": str}
    fields = {}
    for fname, (p, default) in cls.params().items():
        if p.kind == "choice":
            t = Literal[p.choices]
        elif p.kind == "any":
            t = Union[dict, str, list, None] if fname in ("situation",) else Any
        else:
            t = types[p.kind]
        if p.optional or default is None:
            t = Optional[t]
        extra = {}
        if p.lo is not None or p.hi is not None:
            extra["json_schema_extra"] = {k: v for k, v in (("minimum" if not p.lo_open else "exclusiveMinimum", p.lo),
                                                            ("maximum", p.hi)) if v is not None}
        fields[fname] = (t, Field(default, description=p.doc, **extra))
    return create_model(name, __config__=ConfigDict(extra="forbid", title=name), __doc__=cls.__doc__, **fields)


def create_app(checkpoint=None, workers=2, queue=16, time_limit=TIME_LIMIT, planner=None, processes=False):
    """The FastAPI application (the generator is loaded here, once per worker)."""
    from fastapi import FastAPI, Request as HTTPRequest
    from fastapi.responses import FileResponse, JSONResponse
    from fastapi.staticfiles import StaticFiles

    planner = planner or Planner(checkpoint, workers, queue, time_limit, processes=processes)
    PlanBody = _pydantic_model(PlanRequest, "PlanRequest")
    SimulateBody = _pydantic_model(SimulateRequest, "SimulateRequest")
    app = FastAPI(title="throwing-cgan planning service", version="1",
                  description=__doc__.split("\n\n")[1].replace("\n", " "))
    app.state.planner = planner

    # Errors become answers in one place: a field's (422 naming it), the client's otherwise (422),
    # a full queue (503 with Retry-After).
    @app.exception_handler(FieldError)
    async def unprocessable(request: HTTPRequest, e: FieldError):
        return JSONResponse(status_code=422, content={"detail": [
            {"loc": ["body", e.field], "msg": e.problem, "type": "value_error"}]})

    @app.exception_handler(UserError)
    async def bad_input(request: HTTPRequest, e: UserError):  # found during the work: still the client's
        return JSONResponse(status_code=422, content={"detail": [{"loc": ["body"], "msg": str(e),
                                                                  "type": "value_error"}]})

    from starlette.exceptions import HTTPException

    @app.exception_handler(HTTPException)
    async def http_error(request: HTTPRequest, e: HTTPException):
        # A body that is not JSON answers 422 (as FastAPI answers malformed JSON), whatever broke the
        # parser: bad UTF-8, nesting past the recursion limit, an integer of too many digits.
        from fastapi.exception_handlers import http_exception_handler

        cause = e.__cause__
        if e.status_code == 400 and isinstance(cause, (ValueError, RecursionError)):
            why = "too deeply nested" if isinstance(cause, RecursionError) else str(cause).split(";")[0][:120]
            return JSONResponse(status_code=422, content={"detail": [
                {"loc": ["body"], "msg": f"JSON decode error: {why}", "type": "json_invalid"}]})
        return await http_exception_handler(request, e)

    from fastapi.exceptions import RequestValidationError

    @app.exception_handler(RequestValidationError)
    async def invalid_body(request: HTTPRequest, e: RequestValidationError):
        # FastAPI's own answer, except that an input is echoed only as JSON can carry it: a body that
        # was not sent as JSON arrives as bytes (any Content-Type but application/json), which
        # FastAPI's encoder would decode as UTF-8 and fail on (a 500), and an error's context may
        # hold an exception object.
        from fastapi.encoders import jsonable_encoder

        errors = []
        for err in e.errors():
            err = dict(err)
            if isinstance(err.get("input"), (bytes, bytearray)):
                err["input"] = bytes(err["input"][:200]).decode("utf-8", "replace")
                if err.get("loc") == ("body",) or list(err.get("loc", ())) == ["body"]:
                    err["msg"] = "the body must be a JSON object (send Content-Type: application/json)"
            if isinstance(err.get("ctx"), dict):
                err["ctx"] = {k: (str(v) if isinstance(v, BaseException) else v) for k, v in err["ctx"].items()}
            errors.append(err)
        try:
            content = {"detail": jsonable_encoder(errors)}
        except Exception:  # noqa: BLE001 -- an input no encoder takes: the errors without their inputs
            content = {"detail": [{k: v for k, v in err.items() if k not in ("input", "ctx")} for err in errors]}
        return JSONResponse(status_code=422, content=content)

    @app.exception_handler(Overloaded)
    async def busy(request: HTTPRequest, e: Overloaded):
        return JSONResponse(status_code=503, headers={"Retry-After": "1"},
                            content={"detail": f"busy: {planner.workers} searches running and "
                                               f"{planner.queue} waiting; retry shortly"})

    async def answer(kind, req):
        # the project's one JSON writer (NaN and infinity as null), without FastAPI's per-value encoder
        from fastapi.responses import Response
        from throwing.fileio import json_text

        return Response(json_text(await planner.submit(kind, req), indent=None), media_type="application/json")

    @app.post("/plan", summary="search a motion for a situation and a target")
    async def plan(body: PlanBody):  # type: ignore[valid-type]
        req = PlanRequest(**body.model_dump()).validated()
        # parsed here, once: a bad situation answers 422 before it queues, and the worker gets it parsed
        req = dataclasses.replace(req, situation=situation_of(req.situation))
        return await answer("plan", req)

    @app.post("/simulate", summary="simulate one motion")
    async def simulate(body: SimulateBody):  # type: ignore[valid-type]
        return await answer("simulate", SimulateRequest(**body.model_dump()).validated())

    @app.post("/export/motion", summary="a motion as MOTION.npz (what 'throwing render MOTION.npz' replays)")
    async def export_motion(body: SimulateBody):  # type: ignore[valid-type]
        from fastapi.responses import Response

        req = SimulateRequest(**body.model_dump()).validated()
        return Response(motion_npz(req), media_type="application/octet-stream",
                        headers={"Content-Disposition": 'attachment; filename="motion.npz"'})

    @app.post("/export/situation", summary="a situation as a TOML file")
    async def export_situation(body: dict):
        from fastapi.responses import PlainTextResponse

        s = situation_of(body.get("situation"))
        text = s.to_toml()
        size = len(text.encode("utf-8", "surrogatepass"))
        if size > MAX_TOML_BYTES:  # what /import/situation (and every situation file) takes: a round trip works
            raise FieldError("situation", f"its TOML file would be {size:,} bytes, more than a situation file may be "
                                          f"({MAX_TOML_BYTES // 1024} KiB); shorten its description")
        return PlainTextResponse(text, headers={"Content-Disposition": f'attachment; filename="{s.name}.toml"'})

    @app.post("/import/situation", summary="a situation TOML file's text -> its keys (checked)")
    def import_situation(body: dict):  # a plain def: the parse runs on the threadpool, not the event loop
        text = body.get("toml")
        if not isinstance(text, str) or len(text) > MAX_TOML_BYTES:
            raise FieldError("toml", f"must be the text of a TOML file, at most {MAX_TOML_BYTES // 1024} KiB")
        return {"situation": situation_from_toml(text).to_toml_dict()}

    @app.get("/situations", summary="the built-in situations and the batteries")
    async def situations():
        return situations_list()

    @app.get("/spec", summary="the task specification")
    async def spec():
        return spec_for_drawing()

    @app.get("/health", summary="the service's state")
    async def health():
        return {"status": "ok", **planner.info, "workers": planner.workers, "processes": planner.processes,
                "queue": planner.queue, "pending": planner.pending, "served": planner.served,
                "time_limit_s": planner.time_limit}

    @app.exception_handler(Exception)
    async def internal(request: HTTPRequest, exc: Exception):  # the server stays up; one line back
        return JSONResponse(status_code=500, content={"detail": f"{exc.__class__.__name__}: {str(exc)[:200]}"})

    @app.get("/", include_in_schema=False)
    async def studio():
        return FileResponse(STUDIO_DIR / "index.html")

    app.mount("/studio", StaticFiles(directory=STUDIO_DIR), name="studio")
    return app


def cmd_serve(args):
    try:
        import fastapi  # noqa: F401
        import uvicorn
    except ImportError:
        raise UserError("throwing serve needs the optional packages fastapi and uvicorn "
                        "(pip install 'throwing-cgan[serve]')") from None
    from throwing.errors import check_integer

    check_integer(args.port, "--port", 0, 65535)
    from training.generators import shipped_names

    if args.checkpoint is not None and args.checkpoint not in shipped_names():
        raise UserError(f"--checkpoint {args.checkpoint} is not a shipped generator ({', '.join(shipped_names())})")
    sock = bind_socket(args.host, args.port)  # before the generator loads: a bad address fails at once
    try:
        import torch

        torch.set_num_threads(1)  # searches run in parallel threads; torch's own would only compete
        app = create_app(args.checkpoint, args.workers, args.queue, args.time_limit, processes=not args.threads)
        port = sock.getsockname()[1]  # the one bound (--port 0: a free one)
        host = f"[{args.host}]" if ":" in args.host else args.host
        print(f"throwing serve: generator {app.state.planner.info['generator']}; studio at http://{host}:{port}/ "
              f"(API docs /docs); Ctrl-C stops", flush=True)
        _server_class(uvicorn)(uvicorn.Config(app, log_level="warning")).run(sockets=[sock])
    finally:
        sock.close()


def _server_class(uvicorn):
    """uvicorn's Server, stopped by SIGHUP (a closed terminal) as gracefully as by SIGTERM and SIGINT.

    uvicorn captures only SIGINT and SIGTERM while it serves; a SIGHUP reached app.cli's handler
    instead, whose KeyboardInterrupt broke into the event loop (tracebacks of uvicorn's tasks). Here
    SIGHUP is captured with them: the server shuts down, and afterwards uvicorn raises the captured
    signal again under the handler of before, so the command ends as after a SIGTERM (app.cli:
    "interrupted", exit status 130)."""
    import contextlib
    import signal

    class Server(uvicorn.Server):
        @contextlib.contextmanager
        def capture_signals(self):
            hup = getattr(signal, "SIGHUP", None)
            with super().capture_signals():  # its exit re-raises the captured signals, SIGHUP among them
                if hup is None or threading.current_thread() is not threading.main_thread():
                    yield
                    return
                before = signal.signal(hup, self.handle_exit)
                try:
                    yield
                finally:
                    signal.signal(hup, before)

    return Server


def bind_socket(host: str, port: int):
    """A TCP socket bound to (host, port) for uvicorn to serve on: UserError naming ``--host`` where the
    host does not resolve, ``--port`` where the address cannot be bound (in use, not this machine's, no
    permission), instead of uvicorn's own error after the generator has loaded. The first address the
    host resolves to is bound (as uvicorn binds a single address)."""
    import socket

    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM, proto=socket.IPPROTO_TCP)
    except (socket.gaierror, UnicodeError, ValueError) as e:
        raise UserError(f"--host {host!r} does not resolve ({getattr(e, 'strerror', None) or e})") from None
    family, kind, proto, _, addr = infos[0]
    sock = socket.socket(family, kind, proto)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as uvicorn: a restart may rebind at once
        sock.bind(addr)
    except OSError as e:
        sock.close()
        raise UserError(f"--port {port}: cannot listen on {host}:{port} ({e.strerror or e})") from None
    return sock


def register(sub):
    from throwing.errors import integer, positive_float

    p = sub.add_parser("serve", help="the planning service (HTTP JSON API) and the studio in the browser",
                       description="Serve POST /plan, POST /simulate, GET /situations, /spec, /health and the "
                                   "studio at / (draw a room, press Plan, watch the throw). Binds to "
                                   "127.0.0.1 unless --host says otherwise.")
    p.add_argument("--host", default="127.0.0.1", help="address to bind (default 127.0.0.1: this machine only)")
    p.add_argument("--port", type=integer(0, 65535), default=8000, help="port (default 8000)")
    p.add_argument("--checkpoint", default=None, help="a shipped generator (default: the default generator)")
    p.add_argument("--workers", type=integer(1, 64), default=2, help="searches run at once (default 2)")
    p.add_argument("--queue", type=integer(0, 10_000), default=16,
                   help="searches that may wait; beyond them the service answers 503 (default 16)")
    p.add_argument("--threads", action="store_true",
                   help="run the searches in threads of the server process instead of --workers processes "
                        "(less memory, less parallel: the searches hold the GIL)")
    p.add_argument("--time-limit", type=positive_float, default=TIME_LIMIT,
                   help=f"seconds one /plan may search (default {TIME_LIMIT:g})")
    p.set_defaults(func=cmd_serve)
