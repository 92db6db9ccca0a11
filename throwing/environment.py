"""The environment variables the project reads, parsed in one place with bounded types, as flags are.

- ``THROWING_THREADS``: torch intra-op threads of training and generation, an integer in
  [1, :data:`MAX_THREADS`] (default 1: these small networks gain little from a second thread, and
  oversubscribed threads slow a shared machine down).
- ``THROWING_MEMORY_LIMIT``: bytes a command may use (the size checks before allocating), a finite
  number in [1, :data:`MAX_MEMORY`] (default: the memory available).
- ``THROWING_CACHE``: the folder of computed caches (the planner's archive features), a path; ``off``
  turns caching off (default ``$XDG_CACHE_HOME/throwing-cgan``, else ``~/.cache/throwing-cgan``).
- ``MUJOCO_GL``: MuJoCo's OpenGL back end for rendering, one of :data:`GL_BACKENDS` (the project sets
  ``osmesa`` where it is unset and there is no display).

:func:`check_all` runs at the start of every command (``app.cli.main``), so a bad value is one
line and exit 2 before any work, never a traceback or a crash half-way.
"""

from __future__ import annotations

import math
import contextlib
import os

from .errors import UserError

MAX_THREADS = 256
MAX_MEMORY = float(1 << 60)
#: "disable": no OpenGL (what a command that never renders sets; rendering then fails with one line).
GL_BACKENDS = ("osmesa", "egl", "glfw", "disable")


def threads() -> int:
    """THROWING_THREADS as an integer in [1, MAX_THREADS] (1 where unset)."""
    raw = os.environ.get("THROWING_THREADS")
    if raw is None:
        return 1
    text = raw.strip()
    # plain ASCII digits only: int() would also take '1_0' and other scripts' digits
    if not (text.isascii() and text.isdigit()):
        raise UserError(f"THROWING_THREADS must be an integer from 1 to {MAX_THREADS}, got {raw!r}")
    n = int(text)
    if not 1 <= n <= MAX_THREADS:
        raise UserError(f"THROWING_THREADS must be an integer from 1 to {MAX_THREADS}, got {raw!r}")
    return n


def memory_limit() -> int | None:
    """THROWING_MEMORY_LIMIT in bytes (None where unset)."""
    raw = os.environ.get("THROWING_MEMORY_LIMIT")
    if raw is None or raw == "":
        return None
    try:
        v = float(raw)
    except (ValueError, OverflowError):
        v = math.nan
    if not (math.isfinite(v) and 1 <= v <= MAX_MEMORY):
        raise UserError(f"THROWING_MEMORY_LIMIT must be a number of bytes from 1 to 2^60, got {raw!r}")
    return int(v)


def mujoco_gl() -> str | None:
    """MUJOCO_GL where set, checked against GL_BACKENDS (exactly: MuJoCo does not fold case)."""
    raw = os.environ.get("MUJOCO_GL")
    if raw is None:
        return None
    if raw not in GL_BACKENDS:  # MuJoCo and dm_control read it in lower case only
        hint = f" (lower case: MUJOCO_GL={raw.lower()})" if raw.lower() in GL_BACKENDS else ""
        raise UserError(f"MUJOCO_GL must be one of {', '.join(GL_BACKENDS)}, got {raw!r}{hint}")
    return raw


#: Seconds `suite --executor ray` waits for RAY_ADDRESS to answer before it gives up.
RAY_CONNECT_TIMEOUT = 5.0


def ray_address() -> tuple[str, str, int] | None:
    """RAY_ADDRESS as (scheme, host, port), scheme "ray" for ``ray://HOST:PORT`` (Ray's client) or
    "gcs" for ``HOST:PORT``; None where unset or ``auto`` / ``local`` (Ray finds a running cluster, or
    for ``local`` starts one; a missing cluster is then a one-line error of ``suite --executor ray``)."""
    raw = os.environ.get("RAY_ADDRESS")
    if raw is None or raw.strip() in ("", "auto", "local"):
        return None
    scheme, rest = ("ray", raw[len("ray://"):]) if raw.startswith("ray://") else ("gcs", raw)
    host, _, port = rest.rpartition(":")
    if not host or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise UserError(f"RAY_ADDRESS must be HOST:PORT or ray://HOST:PORT, got {raw!r}")
    return scheme, host, int(port)


def check_ray_reachable():
    """Before a Ray suite: RAY_ADDRESS parses, Ray's client is installed for ray://, and something
    answers at the address within RAY_CONNECT_TIMEOUT (else Ray retries for minutes); one line
    otherwise."""
    import socket

    addr = ray_address()
    if addr is None:
        return
    scheme, host, port = addr
    if scheme == "ray":
        try:
            import grpc  # noqa: F401 -- what ray[client] adds
        except ImportError:
            raise UserError("RAY_ADDRESS ray://... needs Ray's client: pip install 'ray[client]'") from None
    try:
        socket.create_connection((host, port), timeout=RAY_CONNECT_TIMEOUT).close()
    except OSError as e:
        raise UserError(f"RAY_ADDRESS {host}:{port}: nothing answers within {RAY_CONNECT_TIMEOUT:g} s "
                        f"({e.strerror or e.__class__.__name__}); start Ray there or unset RAY_ADDRESS") from None


def cache_dir():
    """THROWING_CACHE as a Path, None where it is ``off`` (caching off)."""
    from pathlib import Path

    raw = os.environ.get("THROWING_CACHE")
    if raw is not None:
        raw = raw.strip()
        if raw.lower() == "off":
            return None
        if not raw or "\0" in raw or len(raw) > 4096:
            raise UserError(f"THROWING_CACHE must be a folder's path or 'off', got {raw[:60]!r}")
        return Path(raw)
    base = os.environ.get("XDG_CACHE_HOME", "").strip()
    return (Path(base) if base else Path.home() / ".cache") / "throwing-cgan"


def check_all():
    """Parse every variable above; UserError (one line naming it) at the first bad one."""
    threads()
    memory_limit()
    cache_dir()
    mujoco_gl()


@contextlib.contextmanager
def children_ignore_hangup():
    """Processes started inside this block (workers, multiprocessing's resource tracker) start with
    SIGHUP ignored: a process keeps an ignored signal across exec. A closed terminal hangs up the
    whole process group, and only the command itself should answer it (it saves and stops, as for
    SIGTERM); a worker or tracker killed by it would print tracebacks. Only in the main thread (where
    signal handlers can be set); elsewhere a no-op."""
    import signal
    import threading

    if not hasattr(signal, "SIGHUP") or threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.signal(signal.SIGHUP, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGHUP, old)


def exec_dies_with_parent():
    """A ``preexec_fn`` for a child that runs another program (``python -m throwing ...``): the kernel
    kills it when this process dies, even by kill -9 (``PR_SET_PDEATHSIG`` survives exec; Linux only,
    elsewhere nothing)."""
    import signal
    import sys

    if sys.platform.startswith("linux"):
        try:
            import ctypes

            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass


def die_with_parent(parent_pid: int | None = None):
    """End this (worker) process when its parent dies, even by kill -9: on Linux at once
    (``prctl(PR_SET_PDEATHSIG, SIGKILL)``: the kernel kills it when the parent's thread that started
    it ends), elsewhere within a second (a thread watching the parent's pid); at once if the parent
    has already gone. `parent_pid`: the parent's pid as the parent saw it (default: the current
    parent). Every pool of this project calls it in its workers (``throwing data``, the suite's and
    the certification's executors, ``throwing serve``)."""
    import signal
    import sys
    import threading
    import time

    parent_pid = os.getppid() if parent_pid is None else int(parent_pid)
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):  # no prctl: the watch below still ends it
            pass
    if os.getppid() != parent_pid:  # the parent had gone before the line above
        os._exit(1)

    def watch():
        while True:
            time.sleep(1.0)
            if os.getppid() != parent_pid:
                os._exit(1)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()
