"""The planner: the loaded generators, a bounded pool of search workers (processes or threads), its
supervision, the queue, the deadlines and the cancellation of work whose client has gone. No HTTP
in here: :mod:`app.service` puts it behind the routes, which await :meth:`Planner.submit`."""

import asyncio
import collections
import dataclasses
import logging
import math
import os
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from throwing.errors import UserError

from .answers import motion_npz, numpy_quiet, plan_answer, simulate_answer
from .echo import short
from .requests import PlanRequest, MotionRequest, situation_of

log = logging.getLogger("throwing.serve")

#: Default seconds a /plan may search before it answers with its best motion so far.
TIME_LIMIT = 10.0
#: Seconds past the time limit after which a worker whose work has not come back counts as hung
#: (stopped by SIGSTOP, deadlocked, swapping): the pool is replaced as if the worker had died.
HANG_GRACE = 20.0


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


async def _done_or_gone(fut, gone):
    """Wait until `fut` is done or `gone` (an asyncio.Event: the client went away) is set, whichever
    comes first."""
    watch = asyncio.ensure_future(gone.wait())
    try:
        await asyncio.wait({fut, watch}, return_when=asyncio.FIRST_COMPLETED)
    finally:
        watch.cancel()


class Planner:
    """The loaded generator(s) and a bounded pool of search workers, which answer the requests
    (:mod:`app.answers` shapes the answers).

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
            self._start_processes()
        else:
            self._start_threads(checkpoint)

    def _start_processes(self):
        """Start (and warm) the worker processes and their supervisor."""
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

    def _start_threads(self, checkpoint):
        """Load the default generator in this process, for `workers` threads, and plan once to warm it."""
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
        """The generator's name and family, and the archive (a warmed worker's answer)."""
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
                self.state, self.problem = "degraded", short(f"{e.__class__.__name__}: {e}", 200)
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
                await _done_or_gone(fut, gone)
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
        self._admit()
        slot, handed = None, False
        try:
            slot = await self._slot(gone)
            if self.state != "ok":
                raise Restarting(self.retry_after, self.problem)
            self._flags[slot] = 0
            fut = self._hand_over(call, slot)
            handed = True
            return await self._outcome(fut, slot, gone)
        except Cancelled:
            self.cancelled += 1
            raise
        finally:
            with self._lock:
                self.pending -= 1
            if slot is not None and not handed:
                self._release(slot)

    def _admit(self):
        """Count one more request in: Restarting while the workers are replaced, Overloaded when
        workers + queue requests are already in."""
        if self.state != "ok":
            raise Restarting(self.retry_after, self.problem)
        with self._lock:
            if self.pending >= self.workers + self.queue:
                raise Overloaded
            self.pending += 1

    def _hand_over(self, call, slot: int):
        """The future of `call`'s work, submitted to the pool; its slot is held until the work ends.
        Restarting where the pool broke, or is being replaced."""
        from concurrent.futures.process import BrokenProcessPool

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
        return fut

    async def _outcome(self, fut, slot: int, gone):
        """The result of the work of `fut` (on slot `slot`); Cancelled, and the work told to stop, where
        `gone` is set first; Restarting where the pool broke meanwhile."""
        from concurrent.futures.process import BrokenProcessPool

        done = asyncio.wrap_future(fut)
        if gone is not None:
            await _done_or_gone(done, gone)
            if not done.done():
                self._flags[slot] = 1  # the search stops after its current update
                done.add_done_callback(_swallow)
                raise Cancelled("stopped: its client had gone")
        try:
            return await done
        except BrokenProcessPool:
            self._broken()
            raise Restarting(self.retry_after, self.problem) from None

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

    @numpy_quiet
    def plan(self, req: PlanRequest, cancelled=None) -> dict:
        """The answer of a plan (:func:`app.answers.plan_answer`): `req`'s search within the time limit,
        stopped once ``cancelled()`` is true, and recorded in the plans' archive where one is kept."""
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
        return plan_answer(req, res, summary, situation)

    @numpy_quiet
    def simulate(self, req: MotionRequest) -> dict:
        """The answer of a simulation (:func:`app.answers.simulate_answer`)."""
        return simulate_answer(req)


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
    """One request's work on this search process's planner (:meth:`Planner.run_call`)."""
    try:
        return _WORKER.run_call(kind, req, slot, _FLAGS)
    except UserError as e:  # FieldError and UserError cross the process boundary as themselves
        raise e from None
