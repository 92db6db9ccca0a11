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
- ``GET /health``: the generator, the workers (how many are alive), the queue.
- ``GET /``: the studio (static files of ``app/studio``, no build step, no network).

Promises (docs/reliability.md, "Service";
tests/test_service.py, tests/test_service_hardening.py):

- searches run off the event loop on ``workers`` processes (or threads); at most ``queue`` more
  wait; a full queue answers 503 with ``Retry-After``; each request has a budget cap and a time
  limit; a worker that dies is replaced (503 with ``Retry-After`` meanwhile, ``/health`` says so),
  and every worker dies with the server;
- bounded memory: bodies of at most :data:`MAX_BODY_BYTES`, at most :data:`MAX_IN_FLIGHT`
  requests at once, slow clients cut off after ``--client-timeout`` seconds, work whose client
  has gone skipped or stopped;
- bad bodies answer 422 naming the field (``loc``), whatever they hold; the OpenAPI schema
  states the contract (:func:`situation_schema`, :func:`plan_schema`); the server stays up and
  never echoes an internal error;
- the server reads no path a client names: situations by body or by built-in name,
  generators by shipped name;
- it binds to 127.0.0.1 unless told otherwise and answers only the Host names it is told.
"""


import asyncio
import collections
import dataclasses
import json
import logging
import math
import os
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

log = logging.getLogger("throwing.serve")

STUDIO_DIR = Path(__file__).with_name("studio")
#: Largest budget (simulated motions) of one /plan; the time limit bounds it too.
MAX_PLAN_EVALUATIONS = 200_000
#: Largest population of one /plan, and most restarts.
MAX_PLAN_POPSIZE = 4096
MAX_PLAN_RESTARTS = 4
#: Largest population of a /plan on the MuJoCo backend: the time limit is checked between CMA-ES
#: updates, and one MuJoCo throw among solids takes 4-18 ms on the 2-core machine (quiet - loaded), so an
#: update of 4,096 took 16-70 s; of 128, 0.5-2.3 s.
MAX_MUJOCO_POPSIZE = 128
#: Smallest action_sigma of a /plan (the search's own bound: pycma fails on a subnormal step).
from search.engine import MIN_ACTION_SIGMA  # noqa: E402
#: Default seconds a /plan may search before it answers with its best motion so far.
TIME_LIMIT = 10.0
#: Frames per second of the trajectories in an answer.
FPS = 60
#: Seconds of a throw an answer's trajectory draws at most: a real throw lands within a few; a motion
#: far outside the joint limits may fly for hours, which would be millions of frames.
MAX_DRAWN_SECONDS = 10.0
#: Largest request body [bytes]; a larger one answers 413 before it is read. A situation's TOML is at
#: most 64 KiB (as JSON text, escaped, at most about 6 times that).
MAX_BODY_BYTES = 1024 * 1024
#: Longest situation description [characters] the service takes (and so echoes in an answer).
MAX_DESCRIPTION = 2000
#: Requests the service works on at once (their bodies arrived: waiting or answering); beyond them 503.
MAX_IN_FLIGHT = 128
#: Bytes of request bodies still arriving that the service holds together; beyond them 503. With
#: MAX_CONNECTIONS stalled bodies of up to MAX_BODY_BYTES each this bounds their memory.
MAX_BUFFERED_BYTES = 64 * 1024 * 1024
#: Open connections the server keeps; one more is closed at once.
MAX_CONNECTIONS = 1000
#: Largest request head (request line and headers) [bytes] (h11's bound).
MAX_HEADER_BYTES = 16 * 1024
#: Default seconds a client may take to send a request's headers, and again its body.
CLIENT_TIMEOUT = 10.0
#: The plans' archive of `throwing serve` without --archive (relative to where it runs; its folder is made).
DEFAULT_ARCHIVE = "out/archive.sqlite"
#: Seconds past the time limit after which a worker whose work has not come back counts as hung
#: (stopped by SIGSTOP, deadlocked, swapping): the pool is replaced as if the worker had died.
HANG_GRACE = 20.0
#: Errors a 422 answer lists at most (then one saying how many more).
MAX_ERRORS = 20
#: Characters of a message, or of an input, that an error answer echoes at most.
MAX_ECHO = 300
#: The Host names a service answers by default (besides its --host and --allow-host names).
LOCAL_HOSTS = ("127.0.0.1", "localhost", "::1")


def _short(text, limit=MAX_ECHO) -> str:
    """`text` as a string of at most about `limit` characters (the rest counted, not echoed)."""
    text = str(text)
    return text if len(text) <= limit else f"{text[:limit]}... ({len(text) - limit:,} more characters)"


def _utf8(text: str) -> bool:
    """Whether `text` can be written as UTF-8 (no lone surrogate, as JSON's "\\ud800" gives)."""
    try:
        text.encode("utf-8")
        return True
    except UnicodeEncodeError:
        return False


def _json_bytes(text: str) -> bytes:
    """JSON text as UTF-8 bytes; a lone surrogate (only ever inside a string) goes out as its JSON
    escape, ``\\ud800``, instead of failing the encoding (a 500)."""
    return text.encode("utf-8", "backslashreplace")


@dataclass(frozen=True)
class PlanRequest(SearchRequest):
    """``POST /plan``: a search, with the service's limits. ``situation`` is a dict of the TOML keys
    (boxes as a list under ``box``) or the name of a built-in; never a path. ``checkpoint`` is a
    shipped name."""

    verify: bool = param(False, "also draw the throw as MuJoCo simulates it (trajectory_mujoco); MuJoCo's verdict "
                                "(clean_on_mujoco, mujoco) is in every answer", "bool")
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
        if self.backend == "mujoco" and self.popsize > MAX_MUJOCO_POPSIZE:
            self.fail("popsize", f"must be <= {MAX_MUJOCO_POPSIZE} on the mujoco backend here (one update of "
                                 f"{self.popsize} MuJoCo throws would overrun the time limit), got {self.popsize}")
        if self.restarts > MAX_PLAN_RESTARTS:
            self.fail("restarts", f"must be <= {MAX_PLAN_RESTARTS} here, got {self.restarts}")
        budget = self.budget if self.budget is not None else self.max_updates * self.popsize
        if budget > MAX_PLAN_EVALUATIONS:
            self.fail("budget" if self.budget is not None else "max_updates",
                      f"gives {budget:,} evaluations, more than this service's {MAX_PLAN_EVALUATIONS:,}")
        _check_robot(self)


def _check_robot(req):
    """`robot` servo only on the mujoco backend, as ``throwing simulate --robot servo`` (refused, not ignored)."""
    from throwing.backends import check_robot_applies

    try:
        check_robot_applies(req.backend, req.robot)
    except UserError:
        req.fail("robot", f"'{req.robot}' applies to the mujoco backend; the analytic one has no robot "
                          "(send backend \"mujoco\")")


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
        from throwing.errors import check_motion_array
        from throwing.spec import DEFAULT_SPEC

        # the simulators' own rule for a motion's numbers (real and finite), and JSON's: true/false is no number
        for name, shape in (("theta_init", (DEFAULT_SPEC.n_joints,)),
                            ("weights", (DEFAULT_SPEC.n_joints, DEFAULT_SPEC.n_primitives))):
            try:
                check_motion_array(getattr(self, name), "it", shape)
            except UserError as e:
                self.fail(name, str(e).removeprefix("it "))
            if _holds_bool(getattr(self, name)):
                self.fail(name, "must hold numbers, got true or false")
        _check_robot(self)  # as `throwing simulate --robot servo` without --backend mujoco: refused, not ignored
        if self.situation is not None:
            check_situation_value(self.situation)


def _holds_bool(value) -> bool:
    """Whether a (nested) list holds true or false (numpy would read them as 1 and 0)."""
    todo = [value]
    while todo:
        v = todo.pop()
        if isinstance(v, bool):
            return True
        if isinstance(v, (list, tuple)):
            todo.extend(v)
    return False


def check_situation_value(value):
    """The service's rule for a ``situation``: a built-in or battery name (never a path: names
    are checked against the list, nothing is opened), an object of situation keys (whose
    description is at most :data:`MAX_DESCRIPTION` characters of valid Unicode), or a Situation
    already parsed from one; FieldError otherwise."""
    from throwing.situation import Situation, named

    if isinstance(value, str):
        if value not in named():
            raise FieldError("situation", f"'{value[:60]}' is not a built-in situation (see GET /situations); "
                                          "send the situation's keys as an object")
    elif isinstance(value, dict):
        check_description(value.get("description"))
    elif not isinstance(value, Situation):
        raise FieldError("situation", "must be an object of situation keys or a built-in name")


def check_description(text, field="situation"):
    """A situation's description, as the service takes it: at most :data:`MAX_DESCRIPTION` characters,
    writable as UTF-8 (its TOML file, the plans' archive)."""
    if not isinstance(text, str):
        return  # not a string: the situation's own check names it
    if len(text) > MAX_DESCRIPTION:
        raise FieldError(field, f"description is {len(text):,} characters; this service takes at most "
                                f"{MAX_DESCRIPTION:,}")
    if not _utf8(text):
        raise FieldError(field, "description holds a lone surrogate (U+D800-U+DFFF), which no UTF-8 text can hold")


def situation_of(value):
    """The Situation of a value that passed :func:`check_situation_value`."""
    from search.requests import situation_of as parse

    check_situation_value(value)
    return parse(value)


# ---------------------------------------------------------------- the planner (no HTTP in here)
class Overloaded(Exception):
    """The queue is full."""


class Restarting(Exception):
    """The worker processes are being replaced (one died: killed, out of memory, a native crash);
    ``retry_after``: seconds the last start took."""

    def __init__(self, retry_after=5, problem=None):
        super().__init__(problem or "restarting")
        self.retry_after, self.problem = int(retry_after), problem


class Cancelled(Exception):
    """The client went away: its work was skipped (still queued) or stopped at its next CMA-ES update."""


def _stopper(cancelled):
    """A search's progress callback that stops it (raises Cancelled) once ``cancelled()`` is true: the
    search calls it after every CMA-ES update."""
    if cancelled is None:
        return None

    def progress(_line):
        if cancelled():
            raise Cancelled("stopped: its client had gone")
    return progress


def _swallow(fut):
    """Done-callback of work nobody waits for any more: its exception is not 'never retrieved'."""
    if not fut.cancelled():
        fut.exception()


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
    the in-process tests use threads). Either way the answers are the same.

    Admission: at most ``workers`` requests run (each holds a *slot*, 0..workers-1, until its work
    ends) and at most ``queue`` more wait for one, first come first served; beyond that
    :class:`Overloaded`. A waiting request whose client goes away leaves the queue; a running one
    sets its slot's flag, which the search reads after every CMA-ES update (:class:`Cancelled`).

    Supervision (processes): a thread watches the pool; when a worker dies (SIGKILL, the OOM
    killer, a native crash: the pool then stops the others too) the pool is replaced by a new one
    and warmed before it takes work; meanwhile requests answer :class:`Restarting`, and
    :meth:`health` says ``restarting`` (``degraded`` while a failed start is retried). Workers die
    with the server (:func:`_die_with_parent`)."""

    def __init__(self, checkpoint=None, workers=2, queue=16, time_limit=TIME_LIMIT, processes=False, archive=None):
        self.workers, self.queue, self.time_limit = int(workers), int(queue), float(time_limit)
        self.archive = None if archive is None else str(archive)  # the plans' SQLite file (None: not kept)
        self._store = None
        self._recording = False  # the warm-up plan below is not a client's
        self.processes = bool(processes)
        self.pending = 0
        self.checkpoint = checkpoint
        self.served = 0
        self.cancelled = 0  # requests whose client went away (skipped or stopped)
        self.restarts = 0  # worker pools replaced
        self.state, self.problem = "ok", None
        self.start_seconds = 1.0  # how long the last pool took to start (Retry-After while restarting)
        self._started = {}  # slot -> time.perf_counter() its work was handed to a worker process
        self._closed = False
        self._lock = threading.Lock()
        self._generators = {}
        self._bases = {}
        self._free = list(range(self.workers))
        self._waiters = collections.deque()
        if self.processes:
            import multiprocessing

            self._ctx = multiprocessing.get_context("spawn")
            self._flags = self._ctx.RawArray("b", self.workers)  # slot i's work is to stop (shared memory)
            t0 = time.perf_counter()
            # start (and warm) every worker now, not on a client's first request
            self.pool = self._new_pool()
            self.info = self._warm(self.pool)
            self.start_seconds = time.perf_counter() - t0
            self._wake = threading.Event()
            # The pools are started from this thread (and the first from the caller's), which lives as long
            # as the server: PR_SET_PDEATHSIG fires when the *thread* that started a worker ends.
            threading.Thread(target=self._supervise, name="plan-supervisor", daemon=True).start()
            return
        import torch

        from training.generators import load_generator

        # One torch thread, as a command-line search generates (search.engine.torch_threads): the
        # answers do not depend on a thread count that parallel searches would otherwise change.
        torch.set_num_threads(1)
        self._flags = bytearray(self.workers)
        self.pool = ThreadPoolExecutor(self.workers, thread_name_prefix="plan")
        default = load_generator(checkpoint, device="cpu")
        self._bases[checkpoint] = default
        self._generators[(checkpoint, default.refine_steps, None)] = default
        self.info = {"generator": default.name, "family": default.family, "archive": self.archive}
        # One small plan first: torch's and the simulators' lazy set-up is paid here, not by a client.
        self.plan(PlanRequest(situation="l1", target=1.0, popsize=8, max_updates=1, trajectories=True).validated())
        self.served = 0
        self._recording = True

    def describe(self, _=None) -> dict:
        return self.info

    def store(self):
        """This process's handle on the plans' archive (None where the service keeps none)."""
        if self.archive is None:
            return None
        if self._store is None:
            from search.plan_store import PlanStore

            self._store = PlanStore(self.archive)
        return self._store

    def generator(self, req: PlanRequest):
        """The generator of a request: each checkpoint is loaded once; its variants (another
        temperature, other refinement steps) share its networks (``Generator.replace``: a new
        temperature used to reload the checkpoint, about 5 plans' time)."""
        from training.generators import load_generator

        ckpt = req.checkpoint if req.checkpoint is not None else self.checkpoint
        key = (ckpt, req.refine_steps, req.temperature)
        with self._lock:
            if key not in self._generators:
                if ckpt not in self._bases:
                    self._bases[ckpt] = load_generator(ckpt, device="cpu")
                base = self._bases[ckpt]
                options = {}
                if req.refine_steps != base.refine_steps:
                    options["refine_steps"] = req.refine_steps
                if req.temperature is not None:  # named as load_generator(temperature=T) names it
                    options.update(temperature=req.temperature, name=f"{base.name}@T{req.temperature:g}")
                if len(self._generators) >= 8:  # a bounded cache: the oldest one goes (never the first)
                    self._generators.pop(list(self._generators)[1])
                self._generators[key] = base.replace(**options) if options else base
            return self._generators[key]

    # ------------------------------------------------------------ the worker processes
    def _new_pool(self):
        from concurrent.futures import ProcessPoolExecutor

        return ProcessPoolExecutor(self.workers, mp_context=self._ctx, initializer=_worker_init,
                                   initargs=(self.checkpoint, self.time_limit, self.archive, os.getpid(), self._flags))

    def _warm(self, pool, timeout=600.0) -> dict:
        """Start every worker of `pool` (each loads the generator and plans once) and return their info."""
        futures = [pool.submit(_worker_call, "describe", None, None) for _ in range(self.workers)]
        return [f.result(timeout=timeout) for f in futures][0]

    def _processes_of(self, pool=None) -> list:
        return list((getattr(pool or self.pool, "_processes", None) or {}).values())

    def _pool_alive(self, pool) -> bool:
        return not getattr(pool, "_broken", False) and all(p.is_alive() for p in self._processes_of(pool))

    def _kill(self, pool):
        procs = self._processes_of(pool)
        pool.shutdown(wait=False, cancel_futures=True)
        for p in procs:
            if p.is_alive():
                p.kill()
        for p in procs:
            p.join(timeout=5)

    def _hung(self) -> list:
        """The slots whose work has been on a worker process for longer than the time limit and
        :data:`HANG_GRACE`: the worker does not answer (a SIGSTOP, a deadlock)."""
        limit, now = self.time_limit + HANG_GRACE, time.perf_counter()
        return [slot for slot, t in list(self._started.items()) if now - t > limit]

    def _supervise(self):
        while not self._closed:
            self._wake.wait(0.25)
            self._wake.clear()
            if not self._closed and self.state == "ok" and (not self._pool_alive(self.pool) or self._hung()):
                self._rebuild()

    def _rebuild(self):
        """Replace a pool that lost a worker, or whose worker hangs, retrying (1 s, 2 s, ... 60 s
        apart) until one starts. The hung work's request answers Restarting (its future breaks)."""
        codes = [p.exitcode for p in self._processes_of() if p.exitcode is not None]
        hung = self._hung()
        with self._lock:
            self.state, self.restarts = "restarting", self.restarts + 1
            self._started.clear()
        if hung:
            self.problem = f"a search worker did not answer within {self.time_limit + HANG_GRACE:g} s"
            log.warning("throwing serve: %s; starting new workers", self.problem)
        else:
            log.warning("throwing serve: a search worker stopped (exit codes %s); starting new workers", codes)
        self._kill(self.pool)
        delay = 1.0
        while not self._closed:
            t0 = time.perf_counter()
            pool = self._new_pool()
            try:
                info = self._warm(pool)
            except Exception as e:  # noqa: BLE001 -- whatever stopped the start: said, and tried again
                self._kill(pool)
                self.state, self.problem = "degraded", _short(f"{e.__class__.__name__}: {e}", 200)
                log.error("throwing serve: new search workers did not start (%s); retrying in %g s", self.problem, delay)
                time.sleep(delay)
                delay = min(2 * delay, 60.0)
                continue
            with self._lock:
                self.pool, self.info = pool, info
                self.start_seconds = time.perf_counter() - t0
                self.state, self.problem = "ok", None
            log.warning("throwing serve: %d new search workers ready in %.1f s", self.workers, self.start_seconds)
            return

    @property
    def retry_after(self) -> int:
        return max(1, math.ceil(self.start_seconds))

    def health(self) -> dict:
        """The true state: ``ok``, ``restarting`` (a worker died; new ones are starting) or
        ``degraded`` (a start failed and is retried, or a worker died a moment ago), and how many
        workers are alive."""
        status = self.state
        if self.processes:
            procs = self._processes_of()
            alive = [p.pid for p in procs if p.is_alive()]
            if status == "ok" and (len(alive) < self.workers or getattr(self.pool, "_broken", False)):
                status = "degraded"  # the supervisor replaces them within a moment
                self._wake.set()
            elif status == "ok" and (self._hung() or any(_stopped(p) for p in alive)):
                status = "degraded"  # a stopped worker answers nothing; past HANG_GRACE the pool is replaced
                alive = [p for p in alive if not _stopped(p)]
                self._wake.set()
        else:
            alive = [os.getpid()] * self.workers
        return {"status": status, **self.info, "workers": self.workers, "workers_alive": len(alive),
                "worker_pids": alive if self.processes else [], "restarts": self.restarts, "problem": self.problem,
                "processes": self.processes, "queue": self.queue, "pending": self.pending, "served": self.served,
                "cancelled": self.cancelled, "time_limit_s": self.time_limit}

    # ------------------------------------------------------------ admission and slots
    def _take_slot(self, loop):
        with self._lock:
            if self._free and not self._waiters:
                return self._free.pop(0), None
            fut = loop.create_future()
            self._waiters.append((loop, fut))
            return None, fut

    def _release(self, slot):
        """Slot `slot` is free (from any thread): it goes to the first request still waiting."""
        with self._lock:
            while self._waiters:
                loop, fut = self._waiters.popleft()
                if fut.done():
                    continue
                try:
                    loop.call_soon_threadsafe(self._hand, fut, slot)
                    return
                except RuntimeError:  # that request's event loop has ended
                    continue
            self._free.append(slot)

    def _hand(self, fut, slot):  # on the waiting request's event loop
        if fut.done():  # it stopped waiting meanwhile: the next one gets the slot
            self._release(slot)
        else:
            fut.set_result(slot)

    async def _slot(self, gone):
        """A slot, first come first served; Cancelled if the client goes away (`gone` is set) first."""
        loop = asyncio.get_running_loop()
        slot, fut = self._take_slot(loop)
        if fut is None:
            return slot
        got = False
        try:
            if gone is None:
                slot = await fut
            else:
                watch = asyncio.ensure_future(gone.wait())
                try:
                    await asyncio.wait({fut, watch}, return_when=asyncio.FIRST_COMPLETED)
                finally:
                    watch.cancel()
                if not fut.done() or gone.is_set():
                    raise Cancelled("skipped: its client had gone while it waited")
                slot = fut.result()
            got = True
            return slot
        finally:
            if not got:
                if not fut.done():
                    fut.cancel()  # a slot handed to it from now on goes to the next (see _hand)
                elif not fut.cancelled():
                    self._release(fut.result())
                with self._lock:
                    try:
                        self._waiters.remove((loop, fut))
                    except ValueError:
                        pass

    async def _run(self, call, gone=None):
        """Run `call` on a worker: a callable (thread pools only) or ``(kind, req)`` for
        :meth:`run_call`; Overloaded when workers + queue requests are already in; Restarting while
        the workers are replaced; Cancelled when `gone` (an asyncio.Event: the client went away) is
        set before the work ends."""
        from concurrent.futures.process import BrokenProcessPool

        if self.state != "ok":
            raise Restarting(self.retry_after, self.problem)
        with self._lock:
            if self.pending >= self.workers + self.queue:
                raise Overloaded
            self.pending += 1
        slot, handed = None, False
        try:
            slot = await self._slot(gone)
            if self.state != "ok":
                raise Restarting(self.retry_after, self.problem)
            self._flags[slot] = 0
            try:
                if callable(call):
                    fut = self.pool.submit(call)
                elif self.processes:
                    fut = self.pool.submit(_worker_call, *call, slot)
                else:
                    fut = self.pool.submit(self.run_call, *call, slot)
            except (BrokenProcessPool, RuntimeError):  # the pool broke, or is being replaced
                self._broken()
                raise Restarting(self.retry_after, self.problem) from None
            if self.processes:
                self._started[slot] = time.perf_counter()
                fut.add_done_callback(lambda _f, s=slot: self._started.pop(s, None))
            fut.add_done_callback(lambda _f, s=slot: self._release(s))  # the slot is held until the work ends
            handed = True
            done = asyncio.wrap_future(fut)
            if gone is not None:
                watch = asyncio.ensure_future(gone.wait())
                try:
                    await asyncio.wait({done, watch}, return_when=asyncio.FIRST_COMPLETED)
                finally:
                    watch.cancel()
                if not done.done():
                    self._flags[slot] = 1  # the search stops after its current update
                    done.add_done_callback(_swallow)
                    raise Cancelled("stopped: its client had gone")
            try:
                return await done
            except BrokenProcessPool:
                self._broken()
                raise Restarting(self.retry_after, self.problem) from None
        except Cancelled:
            self.cancelled += 1
            raise
        finally:
            with self._lock:
                self.pending -= 1
            if slot is not None and not handed:
                self._release(slot)

    def _broken(self):
        if self.processes:
            self._wake.set()

    async def submit(self, kind: str, req, gone=None):
        """The answer of ``plan``, ``simulate`` or ``export`` (a MOTION.npz's bytes) for a checked
        request, computed on a worker (see :meth:`_run`)."""
        out = await self._run((kind, req), gone)
        if kind == "plan":
            self.served += 1
        return out

    def run_call(self, kind, req, slot=None, flags=None):
        """Do one request's work (on a worker); `flags[slot]` set means its client has gone."""
        flags = self._flags if flags is None else flags
        cancelled = None if slot is None else (lambda: bool(flags[slot]))
        if cancelled is not None and cancelled():
            raise Cancelled("skipped: its client had gone")
        if kind == "plan":
            return self.plan(req, cancelled)
        if kind == "simulate":
            return self.simulate(req)
        if kind == "export":
            return motion_npz(req)
        if kind == "describe":
            return self.describe()
        raise ValueError(f"unknown work {kind!r}")

    def close(self):
        self._closed = True
        for i in range(self.workers):
            self._flags[i] = 1  # running searches stop at their next update
        if self.processes:
            self._wake.set()
        self.pool.shutdown(wait=False, cancel_futures=True)

    @_numpy_quiet
    def plan(self, req: PlanRequest, cancelled=None) -> dict:
        from search import requests

        situation = situation_of(req.situation)
        target = requests.resolve_target(req, situation)
        gen = self.generator(req) if req.space == "latent" else None
        deadline = time.perf_counter() + self.time_limit
        store, arch = self.store(), None
        if req.method == "plan":
            from search import archive as archive_mod

            arch = archive_mod.default(store=store)
        # Every answer carries MuJoCo's verdict (the planner's judge gives it; for the other methods one
        # MuJoCo throw of the answer): `verify` adds MuJoCo's trajectory for drawing.
        res, summary = requests.run(dataclasses.replace(req, verify=True), situation, target, generator=gen,
                                    deadline=deadline, archive=arch, progress=_stopper(cancelled))
        if store is not None and self._recording:
            from search import archive as archive_mod

            archive_mod.record(store, summary, situation, target, np.concatenate(
                [res.theta_init[0], res.weights[0].ravel()]), res.seconds)
        out = {"theta_init": res.theta_init[0].tolist(), "weights": res.weights[0].tolist(),
               "situation": situation.to_toml_dict(), **{k: summary[k] for k in (
                   "solved", "clean_on_mujoco", "verdict", "objective", "terms", "landing_x", "landing_error", "valid",
                   "target_role", "window", "evaluations", "updates", "seconds", "stop_reason", "target", "space",
                   "method", "backend", "seed")}}
        out["generator"] = summary.get("generator")
        out["planner"] = summary.get("planner")
        out["mujoco"] = summary.get("mujoco")
        if req.trajectories:
            _draw(out, "trajectory", res.theta_init[0], res.weights[0], req.backend, situation, req.robot)
            if req.verify and req.backend != "mujoco":
                _draw(out, "trajectory_mujoco", res.theta_init[0], res.weights[0], "mujoco", situation, req.robot)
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
            _draw(out, "trajectory", th[0], w[0], req.backend, situation, req.robot)
        return out


_WORKER = None
_FLAGS = None


def _stopped(pid: int) -> bool:
    """Whether process `pid` is stopped (SIGSTOP, a tracer), from /proc (False where not known)."""
    try:
        with open(f"/proc/{int(pid)}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] in ("T", "t")
    except (OSError, IndexError):
        return False


def _die_with_parent(parent_pid: int):
    """A worker ends with the server (:func:`throwing.environment.die_with_parent`)."""
    from throwing.environment import die_with_parent

    die_with_parent(parent_pid)


def _worker_init(checkpoint, time_limit, archive=None, parent_pid=None, flags=None):
    """A search process: it dies with the server, leaves Ctrl-C and a hang-up to the server (which
    stops it), runs torch on one thread, and holds its own (warmed) planner."""
    global _WORKER, _FLAGS
    import signal

    if parent_pid is not None:
        _die_with_parent(parent_pid)
    for sig in (signal.SIGINT, getattr(signal, "SIGHUP", None)):
        if sig is not None:
            signal.signal(sig, signal.SIG_IGN)
    import torch

    torch.set_num_threads(1)
    _FLAGS = flags
    _WORKER = Planner(checkpoint, workers=1, queue=0, time_limit=time_limit, archive=archive)


def _worker_call(kind, req, slot=None):
    try:
        return _WORKER.run_call(kind, req, slot, _FLAGS)
    except UserError as e:  # FieldError and UserError cross the process boundary as themselves
        raise e from None


def _draw(out, key, theta_init, weights, backend, situation, robot):
    """``out[key]``: the throw's trajectory; None where it cannot be drawn (a motion that drives MuJoCo
    unstable is simulated, as no valid throw, but has no states to draw), with ``out[key + "_problem"]``
    saying why: the simulation is still the answer."""
    try:
        out[key] = trajectory(theta_init, weights, backend, situation, robot)
    except UserError as e:
        out[key], out[key + "_problem"] = None, _short(e)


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
        raise FieldError("toml", _short(e)) from None
    d.setdefault("name", "custom")
    try:
        s = from_dict(d, where="situation")
    except UserError as e:
        raise FieldError("toml", str(e)) from None
    check_description(s.description, "toml")
    return s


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
    from throwing import geometry
    from throwing.spec import DEFAULT_SPEC as spec

    out = spec.to_dict()
    out["bowl_half_width"] = geometry.bowl_half_width(spec)
    out["tip_reach"] = geometry.tip_reach(spec)
    return out


# ---------------------------------------------------------------- the contract as JSON Schema
#: What JSON Schema cannot state, and the service still refuses with 422 naming the field: the
#: OpenAPI schema lists them (a request valid by the schema may still be refused for one of these).
SEMANTIC_RULES = (
    "a situation's box has x and z increasing, its top above the floor and the shoulder (0, 0.9) m outside it; "
    "a basket's walls leave room for the ball; the room is not impossible on its face (walls crossing, a "
    "floor or ceiling the arm cannot clear, speed limits too low) nor a basket under a box or above the ceiling",
    "the target's landing window is not wholly under solids; without a target, the basket's centre (the "
    "default target) lies in the target range",
    "budget (or max_updates x popsize when budget is absent) is at most "
    f"{MAX_PLAN_EVALUATIONS:,} evaluations; for method cma it holds at least one population (popsize "
    "candidates of 1 + 2 x refine_steps simulated motions each in the latent space), for method gradient the "
    "first population (64) and one gradient step (popsize x (1 + 2 x refine_steps)); the planner (method plan) "
    "answers with less, from its archive, or with the best it found",
    "a TOML text (/import/situation) parses as a situation's keys, in at most 64 KiB of UTF-8, and a situation "
    "exported as TOML (/export/situation) fits in 64 KiB",
)


def _shipped_families() -> dict:
    """{shipped generator name: its family}, from each checkpoint's config.json (nothing loaded)."""
    from throwing import fileio
    from training.generators import SHIPPED, shipped_names

    out = {}
    for name in shipped_names():
        try:
            config = fileio.load_json(SHIPPED[name] / "config.json", "checkpoint config")
            out[name] = config.get("family") if isinstance(config, dict) else None
        except UserError:
            out[name] = None
    return out


def _names(with_basket=None) -> list[str]:
    """The built-in names (all; or only those with / without a basket)."""
    from throwing.situation import load, named

    return [n for n in named() if with_basket is None or (load(n).basket is not None) == with_basket]


def situation_schema() -> dict:
    """The JSON Schema of a situation object (the ``Situation`` component of the OpenAPI schema):
    every field of :class:`throwing.situation.Situation` with its type and the bounds
    :func:`throwing.situation.from_dict` checks one key at a time (the workspace, and what one number
    alone makes impossible: a wall beyond the elbow's reach, a box or basket thinner than allowed).
    The rules between numbers (:data:`SEMANTIC_RULES`) are in its description."""
    from throwing.situation import MAX_BOXES, MAX_LANDING_TOLERANCE, MIN_SOLID_SIZE, TARGET_ROLES, WORKSPACE
    from throwing.spec import DEFAULT_SPEC as spec

    num = {"type": "number"}
    w, thin = WORKSPACE, MIN_SOLID_SIZE  # every coordinate within the workspace; a solid at least `thin` thick

    def coord(lo=-w, hi=w, lo_open=False, hi_open=False):
        """A coordinate [m] in [lo, hi] (the workspace, narrowed where one number alone can be refused)."""
        return {"type": "number", "exclusiveMinimum" if lo_open else "minimum": lo,
                "exclusiveMaximum" if hi_open else "maximum": hi}

    def pair(first=None, second=None, doc=None):
        out = {"type": "array", "prefixItems": [first or num, second or num], "items": num,
               "minItems": 2, "maxItems": 2}
        return {**out, "description": doc} if doc else out

    box = {"type": "object", "additionalProperties": False, "required": ["x", "z"],
           "properties": {"x": pair(coord(hi=w - thin), coord(lo=-w + thin),
                                    doc=f"[x0, x1] m, increasing by at least {thin:g} m"),
                          "z": pair(coord(hi=w - thin), coord(lo=0, lo_open=True),
                                    doc=f"[z0, z1] m, increasing by at least {thin:g} m, z1 above the floor")}}
    room = spec.basket_wall + 2 * spec.ball_radius  # the walls' centres are further apart than this
    basket = {"type": "object", "additionalProperties": False, "required": ["x", "height"],
              "properties": {"x": pair(coord(lo=spec.basket_wall / 2, lo_open=True, hi=w - room, hi_open=True),
                                       coord(lo=spec.basket_wall / 2 + room, lo_open=True),
                                       doc=f"its walls' centres [m], the near one in front of the shoulder, "
                                           f"more than {room:g} m apart"),
                             "height": coord(lo=thin)}}
    l1, shoulder = spec.link_lengths[0], spec.shoulder_height  # what the elbow reaches (impossibility)
    lo, hi = spec.target_range
    props = {
        "name": {"type": "string", "minLength": 1, "maxLength": 64, "pattern": r"^[A-Za-z0-9_+\-][A-Za-z0-9_.+\-]*$",
                 "description": "1-64 letters, digits and _-.+, not starting with '.'"},
        "description": {"type": "string", "maxLength": MAX_DESCRIPTION, "description": "one line for humans"},
        "joint_angle_weight": {"type": "number", "minimum": 0},
        "velocity_max": {"type": "array", "items": {"type": "number", "exclusiveMinimum": 0}, "minItems": 3,
                         "maxItems": 3, "description": "joint speed limits [rad/s]"},
        "floor_min_height": coord(hi=min(w, shoulder + l1)), "behind_x_min": coord(hi=min(w, l1)),
        "front_x_max": coord(lo=max(-w, -l1)),
        "landing_tolerance": {"type": "number", "minimum": 0, "maximum": MAX_LANDING_TOLERANCE},
        "target_role": {"type": "string", "enum": list(TARGET_ROLES)},
        "targets": {"type": "array", "items": {"type": "number", "minimum": lo, "maximum": hi}, "minItems": 1},
        "box": {"anyOf": [{"type": "array", "items": box, "maxItems": MAX_BOXES}, box],
                "description": f"solid boxes (a list of at most {MAX_BOXES}, or one)"},
        "ceiling_z": coord(lo=shoulder, lo_open=True),
        "basket": basket,
    }
    return {"title": "Situation", "type": "object", "additionalProperties": False, "properties": props,
            "description": "A situation's keys (a TOML file's, as throwing search reads them); every key optional. "
                           "Beyond this schema: " + "; ".join(SEMANTIC_RULES[:1]) + ".",
            "not": {"required": ["basket", "landing_tolerance"]},  # a basket replaces the tolerance
            "allOf": [_when("target_role", {"const": "condition"},  # the paper's objective: no landing window
                            {"not": {"anyOf": [{"required": ["landing_tolerance"]}, {"required": ["basket"]}]}})]}


SITUATION_REF = {"$ref": "#/components/schemas/Situation"}


def _when(field, value, then) -> dict:
    """JSON Schema: where `field` is present and matches `value`, the object matches `then`."""
    return {"if": {"properties": {field: value}, "required": [field]}, "then": then}


def _situation_of_kind(with_basket, nullable=False) -> dict:
    """A situation with (without) a basket: a built-in name of that kind, or an object with (without) one."""
    names = _names(with_basket)
    obj = {"type": "object", "required": ["basket"]} if with_basket else {"type": "object",
                                                                           "not": {"required": ["basket"]}}
    kinds = ([{"type": "string", "enum": names}] if names else []) + [obj]
    return {"anyOf": kinds + ([{"type": "null"}] if nullable else [])}


def _situation_property(doc, nullable=False) -> dict:
    kinds = [{"type": "string", "enum": _names(), "description": "a built-in situation (GET /situations)"},
             SITUATION_REF] + ([{"type": "null"}] if nullable else [])
    return {"anyOf": kinds, "description": doc}


def plan_schema(default_family=None) -> dict:
    """The JSON Schema of a /plan body: :meth:`SearchRequest.json_schema` with the service's limits
    (:class:`PlanRequest`) and the cross-field rules of :meth:`PlanRequest.check`;
    `default_family`: the family of the service's default generator (a temperature needs a flow)."""
    from throwing.spec import DEFAULT_SPEC
    from training.generators import FLOW_FAMILIES

    schema = PlanRequest.json_schema()
    props = schema["properties"]
    lo, hi = DEFAULT_SPEC.target_range  # every shipped generator's range too (a test holds them equal)
    props["situation"] = _situation_property(props["situation"]["description"])
    props["target"]["anyOf"][0].update(minimum=lo, maximum=hi)
    props["popsize"]["maximum"] = MAX_PLAN_POPSIZE
    props["restarts"]["maximum"] = MAX_PLAN_RESTARTS
    props["budget"]["anyOf"][0]["maximum"] = MAX_PLAN_EVALUATIONS
    sigma = props["action_sigma"]["anyOf"][0]
    sigma.pop("exclusiveMinimum", None)
    sigma["minimum"] = MIN_ACTION_SIGMA
    families = _shipped_families()
    props["checkpoint"]["anyOf"][0]["enum"] = list(families)
    flows = [n for n, f in families.items() if f in FLOW_FAMILIES]
    number, null = {"type": "number"}, {"type": "null"}
    flow_checkpoint = {"anyOf": [{"enum": flows}] + ([null] if default_family in FLOW_FAMILIES else [])}
    # The rules of PlanRequest.check as few alternatives as say them (each if/then doubles the cases a
    # generator of examples has to canonicalize):
    rules = [
        # the action space: no generator, so no checkpoint or temperature, and no gradient method
        _when("space", {"const": "action"}, {"properties": {"checkpoint": null, "temperature": null,
                                                            "method": {"enum": ["plan", "cma"]}}}),
        # action_sigma is method cma's
        _when("action_sigma", number, {"properties": {"method": {"const": "cma"}}, "required": ["method"]}),
        # a temperature is a flow's (the base distribution's scale)
        _when("temperature", number, {"properties": {"checkpoint": flow_checkpoint}} if default_family in FLOW_FAMILIES
              else {"properties": {"checkpoint": {"enum": flows}}, "required": ["checkpoint"]}),
        # the robot is MuJoCo's, and a MuJoCo population is bounded
        {"anyOf": [{"properties": {"backend": {"const": "mujoco"}, "popsize": {"maximum": MAX_MUJOCO_POPSIZE}},
                    "required": ["backend"]},
                   {"properties": {"backend": {"const": "analytic"}, "robot": {"const": "ideal"}}}]},
        # the target: absent, the basket's centre (a situation with a basket); "condition" has no window (no basket)
        {"anyOf": [{"properties": {"target": number, "target_role": {"anyOf": [null, {"const": "window"}]}},
                    "required": ["target"]},
                   {"properties": {"target": number, "target_role": {"const": "condition"},
                                   "situation": _situation_of_kind(False)}, "required": ["target", "target_role"]},
                   {"properties": {"target": null, "target_role": {"anyOf": [null, {"const": "window"}]},
                                   "situation": _situation_of_kind(True)}}]},
    ]
    schema["required"] = ["situation"]
    schema["allOf"] = rules
    schema["description"] = (PlanRequest.__doc__ or "").split("\n\n")[0].replace("\n", " ").replace("    ", "") + \
        " Beyond this schema (422 naming the field): " + "; ".join(SEMANTIC_RULES[:3]) + "."
    return schema


def simulate_schema() -> dict:
    """The JSON Schema of a /simulate (and /export/motion) body."""
    from throwing.spec import DEFAULT_SPEC as spec

    schema = SimulateRequest.json_schema()
    props = schema["properties"]
    num = {"type": "number"}
    props["theta_init"] = {"type": "array", "items": num, "minItems": spec.n_joints, "maxItems": spec.n_joints,
                           "description": props["theta_init"]["description"]}
    row = {"type": "array", "items": num, "minItems": spec.n_primitives, "maxItems": spec.n_primitives}
    props["weights"] = {"type": "array", "items": row, "minItems": spec.n_joints, "maxItems": spec.n_joints,
                        "description": props["weights"]["description"]}
    props["situation"] = _situation_property(props["situation"]["description"], nullable=True)
    schema["allOf"] = [
        _when("robot", {"const": "servo"}, {"properties": {"backend": {"const": "mujoco"}}, "required": ["backend"]}),
        # a situation without a target: the basket's centre
        {"if": {"properties": {"target": {"type": "null"}, "situation": {"not": {"type": "null"}}},
                "required": ["situation"]},
         "then": {"properties": {"situation": _situation_of_kind(True, nullable=True)}}},
    ]
    return schema


def _strict_number(value):
    """JSON numbers only: true/false are no numbers (pydantic would read them as 1 / 0), nor are
    strings ("1.0": pydantic's lax mode would parse it)."""
    if isinstance(value, bool):
        raise ValueError(f"must be a number, got {str(value).lower()}")
    if isinstance(value, (str, bytes, bytearray)):
        raise ValueError("must be a number, got a string")
    return value


def _pydantic_model(cls, name, schema=None):
    """A pydantic model of request class `cls` for FastAPI: types only (the bounds are checked once,
    by ``cls.validated``, and answered as 422 naming the field); its JSON Schema (the OpenAPI
    page's) is `schema` (default ``cls.json_schema()``): the contract, bounds and rules included."""
    from typing import Annotated, Any, Literal, Optional, Union

    from pydantic import BeforeValidator, Field, StrictBool

    # Numbers: strict JSON numbers; true/false: only JSON's true and false (pydantic's lax mode reads 1, "yes", ...)
    types = {"int": Annotated[int, BeforeValidator(_strict_number)],
             "float": Annotated[float, BeforeValidator(_strict_number)], "bool": StrictBool, "str": str}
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
        fields[fname] = (t, Field(default, description=p.doc))
    return _model(name, cls.__doc__, schema if schema is not None else cls.json_schema(), **fields)


def _model(name, doc, schema, **fields):
    """A pydantic model (unknown keys refused) whose JSON Schema is `schema` (its title `name`)."""
    from pydantic import ConfigDict, create_model

    def stated(js, _cls=None):
        js.clear()
        js.update(json.loads(json.dumps(schema)))
        js["title"] = name

    return create_model(name, __config__=ConfigDict(extra="forbid", title=name, json_schema_extra=stated),
                        __doc__=doc, **fields)


# ---------------------------------------------------------------- HTTP
def _json_response_class():
    from fastapi.responses import JSONResponse

    class SafeJSONResponse(JSONResponse):
        """FastAPI's JSON answer, except that a lone surrogate in a string goes out escaped (``\\ud800``)
        instead of failing the encoding (a 500)."""

        def render(self, content) -> bytes:
            return _json_bytes(json.dumps(content, ensure_ascii=False, allow_nan=False, indent=None,
                                          separators=(",", ":")))

    return SafeJSONResponse


def _host_of(headers) -> str | None:
    """The host name of a request's Host header (port and IPv6 brackets removed, lower case)."""
    value = next((v for k, v in headers if k == b"host"), None)
    if value is None:
        return None
    host = value.decode("latin-1").strip().lower()
    if host.startswith("["):
        return host[1:host.find("]")] if "]" in host else host
    name, _, port = host.rpartition(":")
    return (name if name and port.isdigit() else host).rstrip(".")


def _norm_host(name: str) -> str:
    name = str(name).strip().lower()
    return (name[1:-1] if name.startswith("[") and name.endswith("]") else name).rstrip(".")


async def _reply(send, status, detail, retry_after=None, close=False):
    """One JSON answer {"detail": ...} straight from the ASGI layer (before the application)."""
    body = _json_bytes(json.dumps({"detail": detail}, ensure_ascii=False))
    headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
    if retry_after is not None:
        headers.append((b"retry-after", str(int(retry_after)).encode()))
    if close:
        headers.append((b"connection", b"close"))
    await send({"type": "http.response.start", "status": status, "headers": headers})
    await send({"type": "http.response.body", "body": body, "more_body": False})


class Guard:
    """The service's outer ASGI layer, before FastAPI sees a request:

    - Host: with `allowed_hosts` (``throwing serve`` gives its bound names), a request for another
      host name answers 400: a page on another site that rebinds its DNS name to 127.0.0.1 cannot
      talk to the service (``*`` allows any);
    - the body: at most `max_body` bytes (413 before it is read, by its Content-Length, or once the
      bytes pass it), all of it within `client_timeout` seconds (408); the bodies still arriving
      hold at most `max_buffered` bytes together (503 with Retry-After beyond);
    - then at most `max_in_flight` requests at once (503 with Retry-After beyond): a client that
      stalls in its body holds no place among them (300 stalled bodies held all 128 before);
    - HEAD is answered as GET without the body, wherever GET is served;
    - the client's going away sets ``scope["throwing.gone"]`` (an asyncio.Event) for the planner.
    """

    def __init__(self, app, allowed_hosts=None, max_body=MAX_BODY_BYTES, client_timeout=CLIENT_TIMEOUT,
                 max_in_flight=MAX_IN_FLIGHT, max_buffered=MAX_BUFFERED_BYTES):
        self.app = app
        self.allowed = None if allowed_hosts is None else {_norm_host(h) for h in allowed_hosts}
        self.max_body, self.client_timeout, self.max_in_flight = int(max_body), float(client_timeout), int(max_in_flight)
        self.max_buffered = int(max_buffered)
        self.in_flight = 0
        self.buffered = 0  # bytes of bodies still arriving

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        headers = scope.get("headers") or []
        if self.allowed is not None and "*" not in self.allowed:
            host = _host_of(headers)
            if host not in self.allowed:
                shown = "no Host header" if host is None else f"Host {_short(host, 60)!r}"
                return await _reply(send, 400, f"{shown} is not a name this service answers to "
                                               f"({', '.join(sorted(self.allowed))}); start it with --allow-host NAME "
                                               "to add one", close=True)
        length = next((v for k, v in headers if k == b"content-length"), None)
        if length is not None and length.strip().isdigit() and int(length) > self.max_body:
            return await _reply(send, 413, self._too_large(int(length)), close=True)
        # the body first, outside the in-flight count: clients that stall half-way through theirs hold
        # no place of the requests being worked on, only their bytes, bounded together by max_buffered
        chunks, size = [], 0
        try:
            async with asyncio.timeout(self.client_timeout):
                while True:
                    message = await receive()
                    if message["type"] == "http.disconnect":
                        return
                    chunk = message.get("body", b"")
                    size += len(chunk)
                    if size > self.max_body:
                        return await _reply(send, 413, self._too_large(None), close=True)
                    if self.buffered + len(chunk) > self.max_buffered:
                        return await _reply(send, 503, f"busy: {self.buffered:,} bytes of request bodies are "
                                                       "arriving; retry shortly", retry_after=1, close=True)
                    self.buffered += len(chunk)
                    chunks.append(chunk)
                    if not message.get("more_body", False):
                        break
        except TimeoutError:
            return await _reply(send, 408, f"the request's body did not arrive within {self.client_timeout:g} s",
                                close=True)
        finally:
            self.buffered -= sum(len(c) for c in chunks)
        if self.in_flight >= self.max_in_flight:
            return await _reply(send, 503, f"busy: {self.in_flight} requests in progress; retry shortly", retry_after=1)
        self.in_flight += 1
        watch = None
        try:
            body, gone, replayed = b"".join(chunks), asyncio.Event(), False

            async def watch_disconnect():  # after the body, only http.disconnect comes
                while (await receive())["type"] != "http.disconnect":
                    pass
                gone.set()

            async def replay():
                nonlocal replayed
                if not replayed:
                    replayed = True
                    return {"type": "http.request", "body": body, "more_body": False}
                await gone.wait()
                return {"type": "http.disconnect"}

            watch = asyncio.ensure_future(watch_disconnect())
            scope = dict(scope)
            scope["throwing.gone"] = gone
            if scope["method"] == "HEAD":
                scope["method"] = "GET"

                async def send_head(message):  # the GET's status and headers (its length too), no body
                    if message["type"] == "http.response.body":
                        if message.get("more_body", False):
                            return
                        message = {"type": "http.response.body", "body": b"", "more_body": False}
                    await send(message)

                return await self.app(scope, replay, send_head)
            return await self.app(scope, replay, send)
        finally:
            self.in_flight -= 1
            if watch is not None:
                watch.cancel()

    def _too_large(self, length) -> str:
        what = f"the body is {length:,} bytes" if length is not None else "the body is larger"
        return f"{what}; this service takes at most {self.max_body:,} bytes ({self.max_body / 2**20:g} MiB)"


def _problem_responses(*codes) -> dict:
    """OpenAPI responses of the statuses an operation may answer besides 200 and 422."""
    docs = {400: "a Host header this service does not answer to", 408: "the body did not arrive in time",
            413: f"a body over {MAX_BODY_BYTES:,} bytes",
            500: "an internal error (the server logs it; the answer names only a reference)",
            503: "busy (a full queue, too many requests) or restarting its workers; retry after Retry-After seconds"}
    problem = {"application/json": {"schema": {"type": "object", "properties": {"detail": {"type": "string"}},
                                               "required": ["detail"]}}}
    out = {}
    for code in codes:
        out[code] = {"description": docs[code], "content": problem}
        if code == 503:
            out[code]["headers"] = {"Retry-After": {"schema": {"type": "integer"}, "description": "seconds"}}
    return out


def create_app(checkpoint=None, workers=2, queue=16, time_limit=TIME_LIMIT, planner=None, processes=False,
               archive=None, allowed_hosts=None, client_timeout=CLIENT_TIMEOUT):
    """The FastAPI application (the generator is loaded here, once per worker). `allowed_hosts`: the
    Host names it answers (None: any, as in-process tests need; ``throwing serve`` gives its own)."""
    from typing import Union

    from fastapi import FastAPI, Request as HTTPRequest
    from fastapi.responses import FileResponse, PlainTextResponse, Response
    from fastapi.staticfiles import StaticFiles
    from pydantic import Field

    JSON = _json_response_class()
    owned = planner is None
    planner = planner or Planner(checkpoint, workers, queue, time_limit, processes=processes, archive=archive)
    PlanBody = _pydantic_model(PlanRequest, "PlanRequest", plan_schema(planner.info.get("family")))
    SimulateBody = _pydantic_model(SimulateRequest, "SimulateRequest", simulate_schema())
    ExportSituationBody = _model(
        "ExportSituationRequest", "``POST /export/situation``: a situation to write as a TOML file.",
        {"type": "object", "additionalProperties": False, "required": ["situation"],
         "properties": {"situation": _situation_property("the situation (object or built-in name)")}},
        situation=(Union[dict, str, list, None], Field(...)))
    ImportSituationBody = _model(
        "ImportSituationRequest", "``POST /import/situation``: a situation TOML file's text.",
        {"type": "object", "additionalProperties": False, "required": ["toml"],
         "properties": {"toml": {"type": "string", "maxLength": MAX_TOML_BYTES,
                                 "description": "the text of a situation's TOML file (at most 64 KiB of UTF-8)"}}},
        toml=(object, Field(...)))

    from contextlib import asynccontextmanager

    @asynccontextmanager
    async def lifespan(_app):
        yield
        if owned:  # a planner handed in belongs to its caller (tests share one between apps)
            planner.close()

    app = FastAPI(title="throwing-cgan planning service", version="1", default_response_class=JSON,
                  description=__doc__.split("\n\n")[1].replace("\n", " "), lifespan=lifespan,
                  docs_url=None, redoc_url=None)  # /docs below, from local files
    app.state.planner = planner
    posts = _problem_responses(400, 408, 413, 500, 503)

    base_openapi = app.openapi

    def openapi():  # FastAPI's, with the Situation object every body refers to
        if app.openapi_schema is None:
            base_openapi().setdefault("components", {}).setdefault("schemas", {})["Situation"] = situation_schema()
        return app.openapi_schema

    app.openapi = openapi

    # Errors become answers in one place: a field's (422 naming it), the client's otherwise (422),
    # a full queue (503 with Retry-After). What they echo is bounded and escaped.
    @app.exception_handler(FieldError)
    async def unprocessable(request: HTTPRequest, e: FieldError):
        return JSON(status_code=422, content={"detail": [
            {"loc": ["body", e.field], "msg": _short(e.problem), "type": "value_error"}]})

    @app.exception_handler(UserError)
    async def bad_input(request: HTTPRequest, e: UserError):  # found during the work: still the client's
        return JSON(status_code=422, content={"detail": [{"loc": ["body"], "msg": _short(e), "type": "value_error"}]})

    from starlette.exceptions import HTTPException

    @app.exception_handler(HTTPException)
    async def http_error(request: HTTPRequest, e: HTTPException):
        # A body that is not JSON answers 422 (as FastAPI answers malformed JSON), whatever broke the
        # parser: bad UTF-8, nesting past the recursion limit, an integer of too many digits.
        cause = e.__cause__
        if e.status_code == 400 and isinstance(cause, (ValueError, RecursionError)):
            why = "too deeply nested" if isinstance(cause, RecursionError) else str(cause).split(";")[0][:120]
            return JSON(status_code=422, content={"detail": [
                {"loc": ["body"], "msg": f"JSON decode error: {why}", "type": "json_invalid"}]})
        return JSON(status_code=e.status_code, content={"detail": _short(e.detail)}, headers=getattr(e, "headers", None))

    from fastapi.exceptions import RequestValidationError

    @app.exception_handler(RequestValidationError)
    async def invalid_body(request: HTTPRequest, e: RequestValidationError):
        # FastAPI's own answer, except that an input is echoed only as JSON can carry it, and briefly: a
        # body that was not sent as JSON arrives as bytes (any Content-Type but application/json), which
        # FastAPI's encoder would decode as UTF-8 and fail on (a 500); an error's context may hold an
        # exception object; an unknown key's name and value may be as long as the body.
        from fastapi.encoders import jsonable_encoder

        errors, every = [], e.errors()
        for err in every[:MAX_ERRORS]:  # 95,000 unknown keys made a 9.4 MB answer in 11 s
            err = dict(err)
            if isinstance(err.get("input"), (bytes, bytearray)):
                err["input"] = bytes(err["input"][:200]).decode("utf-8", "replace")
                if err.get("loc") == ("body",) or list(err.get("loc", ())) == ["body"]:
                    err["msg"] = "the body must be a JSON object (send Content-Type: application/json)"
            if "input" in err:
                err["input"] = _echo(err["input"])
            err["loc"] = [_short(x, 100) if isinstance(x, str) else x for x in err.get("loc", ())]
            err["msg"] = _short(err.get("msg", ""))
            if isinstance(err.get("ctx"), dict):
                err["ctx"] = {k: (_short(v) if isinstance(v, (BaseException, str)) else v) for k, v in err["ctx"].items()}
            errors.append(err)
        if len(every) > MAX_ERRORS:
            errors.append({"type": "too_many_errors", "loc": ["body"],
                           "msg": f"and {len(every) - MAX_ERRORS:,} more errors (the first {MAX_ERRORS} are listed)"})
        try:
            content = {"detail": jsonable_encoder(errors)}
        except Exception:  # noqa: BLE001 -- an input no encoder takes: the errors without their inputs
            content = {"detail": [{k: v for k, v in err.items() if k not in ("input", "ctx")} for err in errors]}
        return JSON(status_code=422, content=content)

    @app.exception_handler(Overloaded)
    async def busy(request: HTTPRequest, e: Overloaded):
        return JSON(status_code=503, headers={"Retry-After": "1"},
                    content={"detail": f"busy: {planner.workers} searches running and "
                                       f"{planner.queue} waiting; retry shortly"})

    @app.exception_handler(Restarting)
    async def restarting(request: HTTPRequest, e: Restarting):
        why = f" ({e.problem})" if e.problem else ""
        return JSON(status_code=503, headers={"Retry-After": str(e.retry_after)},
                    content={"detail": f"restarting: a search worker stopped and new ones are starting{why}; "
                                       f"retry in {e.retry_after} s"})

    @app.exception_handler(Cancelled)
    async def cancelled(request: HTTPRequest, e: Cancelled):  # nobody reads it: the client has gone
        return JSON(status_code=503, content={"detail": f"cancelled: {e}"})

    def gone_of(request):
        return request.scope.get("throwing.gone")

    async def answer(kind, req, request):
        # the project's one JSON writer (NaN and infinity as null), without FastAPI's per-value encoder
        from throwing.fileio import json_text

        out = await planner.submit(kind, req, gone_of(request))
        return Response(_json_bytes(json_text(out, indent=None)), media_type="application/json")

    @app.post("/plan", summary="search a motion for a situation and a target", responses=posts)
    async def plan(body: PlanBody, request: HTTPRequest):  # type: ignore[valid-type]
        req = PlanRequest(**body.model_dump()).validated()
        # parsed here, once: a bad situation answers 422 before it queues, and the worker gets it parsed
        req = dataclasses.replace(req, situation=situation_of(req.situation))
        return await answer("plan", req, request)

    @app.post("/simulate", summary="simulate one motion", responses=posts)
    async def simulate(body: SimulateBody, request: HTTPRequest):  # type: ignore[valid-type]
        return await answer("simulate", SimulateRequest(**body.model_dump()).validated(), request)

    binary = {200: {"description": "MOTION.npz", "content": {"application/octet-stream": {
        "schema": {"type": "string", "format": "binary"}}}}}

    @app.post("/export/motion", summary="a motion as MOTION.npz (what 'throwing render MOTION.npz' replays)",
              response_class=Response, responses={**binary, **posts})
    async def export_motion(body: SimulateBody, request: HTTPRequest):  # type: ignore[valid-type]
        req = SimulateRequest(**body.model_dump()).validated()
        if req.situation is not None:  # parsed here: a bad one answers 422 before it queues
            req = dataclasses.replace(req, situation=situation_of(req.situation))
        data = await planner.submit("export", req, gone_of(request))  # built on a worker, not the event loop
        return Response(data, media_type="application/octet-stream",
                        headers={"Content-Disposition": 'attachment; filename="motion.npz"'})

    @app.post("/export/situation", summary="a situation as a TOML file", response_class=PlainTextResponse,
              responses=posts)
    def export_situation(body: ExportSituationBody):  # type: ignore[valid-type]  # plain def: the threadpool
        s = situation_of(body.situation)
        text = s.to_toml()
        size = len(text.encode("utf-8", "surrogatepass"))
        if size > MAX_TOML_BYTES:  # what /import/situation (and every situation file) takes: a round trip works
            raise FieldError("situation", f"its TOML file would be {size:,} bytes, more than a situation file may be "
                                          f"({MAX_TOML_BYTES // 1024} KiB); shorten its description")
        return PlainTextResponse(text, headers={"Content-Disposition": f'attachment; filename="{s.name}.toml"'})

    @app.post("/import/situation", summary="a situation TOML file's text -> its keys (checked)", responses=posts)
    def import_situation(body: ImportSituationBody):  # type: ignore[valid-type]  # plain def: the threadpool
        text = body.toml
        if not isinstance(text, str) or len(text) > MAX_TOML_BYTES:
            raise FieldError("toml", f"must be the text of a TOML file, at most {MAX_TOML_BYTES // 1024} KiB")
        return {"situation": situation_from_toml(text).to_toml_dict()}

    gets = _problem_responses(400, 500)

    @app.get("/situations", summary="the built-in situations and the batteries", responses=gets)
    def situations():  # plain def: the threadpool (the first call reads every file)
        return situations_list()

    @app.get("/spec", summary="the task specification", responses=gets)
    async def spec():
        return spec_for_drawing()

    @app.get("/health", summary="the service's state: ok, restarting or degraded (503), and its workers",
             responses={**gets, **_problem_responses(503)})
    async def health():
        h = planner.health()
        if h["status"] == "ok":
            return h
        return JSON(status_code=503, content=h, headers={"Retry-After": str(planner.retry_after)})

    @app.exception_handler(Exception)
    async def internal(request: HTTPRequest, exc: Exception):  # the server stays up; nothing internal echoed
        import secrets

        ref = secrets.token_hex(4)
        log.error("throwing serve: %s %s failed (reference %s)", request.method, request.url.path, ref, exc_info=exc)
        return JSON(status_code=500, content={"detail": f"internal error (reference {ref}); the server's log "
                                                        "has the details"})

    @app.get("/", include_in_schema=False)
    async def studio():
        return FileResponse(STUDIO_DIR / "index.html")

    app.mount("/studio", StaticFiles(directory=STUDIO_DIR), name="studio")
    _add_api_docs(app, StaticFiles)
    app.add_middleware(Guard, allowed_hosts=allowed_hosts, client_timeout=client_timeout)
    return app


def swagger_assets() -> Path | None:
    """The folder of Swagger UI's files (the ``swagger-ui-bundle`` package, a dependency of the
    ``serve`` extra), or None where it is not installed."""
    try:
        import swagger_ui_bundle
    except ImportError:
        return None
    path = Path(swagger_ui_bundle.swagger_ui_path)
    return path if (path / "swagger-ui-bundle.js").is_file() else None


def _add_api_docs(app, StaticFiles):
    """``GET /docs``: the OpenAPI page, drawn by Swagger UI from files this service serves itself
    (``/docs-assets``), so that it works without a network. Without the bundle installed it falls back
    to FastAPI's page, which loads Swagger UI from a CDN."""
    from fastapi.openapi.docs import get_swagger_ui_html

    assets = swagger_assets()
    local = {}
    if assets is not None:
        app.mount("/docs-assets", StaticFiles(directory=assets), name="docs-assets")
        local = {"swagger_js_url": "/docs-assets/swagger-ui-bundle.js",
                 "swagger_css_url": "/docs-assets/swagger-ui.css",
                 "swagger_favicon_url": "/docs-assets/favicon-32x32.png"}

    @app.get("/docs", include_in_schema=False)
    async def api_docs():
        return get_swagger_ui_html(openapi_url="/openapi.json", title=f"{app.title} - API", **local)


def _echo(value):
    """An input as an error answer echoes it: itself where short, else a bounded summary."""
    if isinstance(value, str):
        return _short(value, 200)
    if isinstance(value, (dict, list)):
        try:
            text = json.dumps(value, ensure_ascii=False, default=str)
        except (ValueError, RecursionError, TypeError):
            return f"<{type(value).__name__}>"
        if len(text) > 200:
            return f"<{'an object' if isinstance(value, dict) else 'a list'} of {len(value):,} items, " \
                   f"{len(text):,} characters of JSON>"
    return value


def _http_protocol(client_timeout=CLIENT_TIMEOUT, max_connections=MAX_CONNECTIONS):
    """uvicorn's h11 protocol with a deadline for a request's head: a connection that has not sent
    a whole request line and headers within `client_timeout` seconds of its opening (or of the last
    answer) is closed (uvicorn waits for ever: 600 half-sent requests were never timed out);
    beyond `max_connections` open connections a new one is closed at once."""
    from uvicorn.protocols.http.h11_impl import H11Protocol

    class Protocol(H11Protocol):
        _head_timer = None

        def connection_made(self, transport):
            super().connection_made(transport)
            if len(self.connections) > max_connections:
                transport.close()
                return
            self._arm()

        def _arm(self):
            self._disarm()
            self._head_timer = self.loop.call_later(client_timeout, self._head_timeout)

        def _disarm(self):
            if self._head_timer is not None:
                self._head_timer.cancel()
                self._head_timer = None

        def _head_timeout(self):
            self._head_timer = None
            waiting = self.cycle is None or self.cycle.response_complete  # no request in progress
            if waiting and not self.transport.is_closing():
                self.transport.close()

        def handle_events(self):
            before = self.cycle
            super().handle_events()
            if self.cycle is not before:  # a request's head is in: the application has it now
                self._disarm()

        def on_response_complete(self):
            super().on_response_complete()
            if not self.transport.is_closing() and (self.cycle is None or self.cycle.response_complete):
                self._arm()

        def connection_lost(self, exc):
            self._disarm()
            super().connection_lost(exc)

    return Protocol


def allowed_hosts_of(host: str, extra=()) -> list[str]:
    """The Host names ``throwing serve --host HOST --allow-host ...`` answers to: the loopback
    names, its own host, and each --allow-host."""
    names = list(LOCAL_HOSTS) + [host] + list(extra or ())
    return sorted({_norm_host(n) for n in names if n})


def serve(host="127.0.0.1", port=8000, allow_host=(), checkpoint=None, workers=2, queue=16, threads=False,
          archive=DEFAULT_ARCHIVE, time_limit=TIME_LIMIT, client_timeout=CLIENT_TIMEOUT, parent_pid=None):
    """Serve the planning service and the studio on (`host`, `port`) until stopped (SIGINT, SIGTERM,
    SIGHUP). `allow_host`: more Host names it answers to; `archive`: the plans' archive ("none": keep
    none); `parent_pid`: a process it dies with (``throwing load``'s server). The bounds of the
    numbers are the request's (``app.commands.serve.ServeRequest``); the names are checked here."""
    try:
        import fastapi  # noqa: F401
        import uvicorn
    except ImportError:
        raise UserError("throwing serve needs the optional packages fastapi and uvicorn "
                        "(pip install 'throwing-cgan[serve]')") from None
    if parent_pid is not None:  # `throwing load`'s server: it dies with its parent
        _die_with_parent(parent_pid)
    from training.generators import shipped_names

    if checkpoint is not None and checkpoint not in shipped_names():
        raise UserError(f"--checkpoint {checkpoint} is not a shipped generator ({', '.join(shipped_names())})")
    for name in allow_host or ():
        if not name.strip() or any(c in name for c in " /\\?#@"):
            raise UserError(f"--allow-host {name!r} is not a host name")
    sock = bind_socket(host, port)  # before the generator loads: a bad address fails at once
    app = None
    try:
        import torch

        torch.set_num_threads(1)  # searches run in parallel threads; torch's own would only compete
        default_archive = archive == DEFAULT_ARCHIVE
        archive = None if archive.lower() == "none" else archive
        if archive is not None:
            from throwing import fileio

            if default_archive:  # the default's folder is made, as --out-dir defaults are
                Path(DEFAULT_ARCHIVE).parent.mkdir(parents=True, exist_ok=True)
            fileio.check_output(archive, what="--archive")
            from search.plan_store import PlanStore

            PlanStore(archive).close()  # a file that is no archive: one line before the generator loads
        hosts = allowed_hosts_of(host, allow_host)
        app = create_app(checkpoint, workers, queue, time_limit, processes=not threads,
                         archive=archive, allowed_hosts=hosts, client_timeout=client_timeout)
        port = sock.getsockname()[1]  # the one bound (--port 0: a free one)
        shown = f"[{host}]" if ":" in host else host
        print(f"throwing serve: generator {app.state.planner.info['generator']}; studio at http://{shown}:{port}/ "
              f"(API docs /docs); Ctrl-C stops", flush=True)
        if host in ("0.0.0.0", "::", "") and not allow_host:
            print(f"throwing serve: it answers only requests for {', '.join(hosts)}; add the names clients use "
                  "with --allow-host NAME", flush=True)
        config = uvicorn.Config(app, log_level="warning", http=_http_protocol(client_timeout),
                                h11_max_incomplete_event_size=MAX_HEADER_BYTES, timeout_keep_alive=5)
        _server_class(uvicorn)(config).run(sockets=[sock])
    finally:
        sock.close()
        if app is not None:
            app.state.planner.close()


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
