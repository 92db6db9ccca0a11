"""Where independent, JSON-able tasks run: in this process, in a local process pool, or as Ray tasks.

One rule for every long job made of independent tasks (``throwing suite``'s runs, ``throwing rooms
certify``'s rooms): :func:`map_tasks` yields ``fn(task)`` for every task, in completion order, with
the same results whichever executor ran them (each task is deterministic and self-contained), so a
job may be resumed on another executor. The caller writes each result atomically as it arrives.
"""

from __future__ import annotations

import contextlib
import os

from throwing.errors import Interrupted, UserError
from throwing.contract import FieldError

EXECUTORS = ("local", "ray")
"""``local``: this machine's processes; ``ray``: Ray tasks on ``RAY_ADDRESS`` (a local instance when unset)."""


def check_executor(executor: str, workers=None, connect=True) -> int:
    """The worker count for `executor` (default: the core count); FieldError before any work where the
    executor is unknown or unavailable (Ray not installed, and with `connect` ``RAY_ADDRESS`` not
    answering)."""
    if executor not in EXECUTORS:
        raise FieldError("executor", f"'{executor}' is unknown (choose {' or '.join(EXECUTORS)})")
    workers = (os.cpu_count() or 1) if workers is None else int(workers)
    if workers < 1:
        raise FieldError("workers", f"must be at least 1, got {workers}")
    if executor == "ray" and connect:
        try:
            import ray  # noqa: F401
        except ImportError:
            raise FieldError("executor", "ray needs Ray: pip install -e \".[cluster]\"") from None
        from throwing.environment import check_ray_reachable

        check_ray_reachable()  # a bad RAY_ADDRESS: one line in seconds, not minutes of retries
    return workers


def map_tasks(fn, tasks, executor="local", workers=1):
    """Yield ``fn(task)`` for every task of `tasks` (a list), in completion order. `fn` must be a
    module-level function (it travels to worker processes or Ray nodes by name)."""
    tasks = list(tasks)
    if not tasks:
        return iter(())
    if executor == "ray":
        return _ray_map(fn, tasks, workers)
    if workers == 1 or len(tasks) == 1:
        return map(fn, tasks)
    return _pool_map(fn, tasks, min(workers, len(tasks)))


def _worker_init(parent_pid):
    """A pool worker: it dies with its parent (a kill -9 of the suite or the certification leaves no
    orphan) and leaves Ctrl-C to the parent."""
    import signal

    from throwing.environment import die_with_parent

    die_with_parent(parent_pid)
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _pool_map(fn, tasks, workers):
    """Yield fn(task) for every task from a process pool of `workers` (closed and joined on exit)."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    from throwing.environment import children_ignore_hangup

    ctx = mp.get_context("spawn")  # no fork of a process holding torch / OpenMP threads
    with children_ignore_hangup():  # a hang-up of the process group is this process's to answer
        ex = ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_init,
                                 initargs=(os.getpid(),))
        futs = {ex.submit(fn, t): t for t in tasks}
    done = False
    try:
        for f in as_completed(futs):
            yield f.result()
        done = True
    finally:
        if not done:  # Ctrl-C, an error, or the caller stopped: the running tasks stop now (results so far are kept)
            for p in list((getattr(ex, "_processes", None) or {}).values()):
                p.terminate()
        ex.shutdown(wait=True, cancel_futures=True)


def _ray_map(fn, tasks, workers):
    """Yield fn(task) for every task as Ray tasks on RAY_ADDRESS (a local instance when unset)."""
    try:
        import ray
    except ImportError:
        raise FieldError("executor", "ray needs Ray: pip install -e \".[cluster]\"") from None
    started = not ray.is_initialized()
    if started:
        address = os.environ.get("RAY_ADDRESS", "").strip()
        kw = {} if address else {"num_cpus": workers, "include_dashboard": False}
        try:
            ray.init(log_to_driver=False, **kw)
        except ConnectionError as e:  # RAY_ADDRESS=auto finds a running cluster only; it starts none
            raise UserError(f"RAY_ADDRESS={address}: no Ray cluster answers ({str(e).splitlines()[0][:100]}); "
                            "start one with 'ray start --head', or unset RAY_ADDRESS for a local one") from None
    try:
        remote = ray.remote(num_cpus=1)(fn)
        pending = [remote.remote(t) for t in tasks]
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            yield ray.get(ready[0])
    finally:
        if started:
            ray.shutdown()


@contextlib.contextmanager
def resumable(what: str, folder):
    """Ctrl-C or SIGTERM inside the block: :class:`throwing.errors.Interrupted` (exit 130) saying that the
    finished `what` are kept in `folder` and that the same command resumes (the suite's runs, the
    rooms' certificates: each is saved as it arrives)."""
    try:
        yield
    except KeyboardInterrupt:
        raise Interrupted(f"interrupted; the finished {what} are kept in {folder}: rerun the same command to "
                          "resume") from None
