"""Signals and child processes: Ctrl-C, SIGTERM and SIGHUP clean up (exit status 130, one line, no
partial file; `serve` too), a second signal during the clean-up is ignored, a closed stdout pipe
ends quietly, a hang-up of the whole process group is clean, worker pools never hang, and no child
outlives its parent (`data`'s workers, the executors' pool, `load`'s server)."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from conftest import save_motions


# ---------------------------------------------------------------- SIGTERM, SIGHUP, a closed pipe
def test_sigterm_during_final_write_leaves_no_temporary_file(tmp_path):
    src = save_motions(tmp_path / "m.npz")
    code = ("import os, signal, sys, numpy as np\n"
            "real = np.savez\n"
            "def slow(f, **a):\n"
            "    real(f, **a); os.kill(os.getpid(), signal.SIGTERM)\n"
            "np.savez = slow\n"
            "from app import cli\n"
            f"sys.exit(cli.main(['simulate', {str(src)!r}, '--out', {str(tmp_path / 'r.npz')!r}]))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 130, proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.npz"]


def test_sighup_cleans_up_like_sigterm(tmp_path):
    """A SIGHUP during a write leaves no partial file and exits 130 with one line (was 129, work lost)."""
    code = ("import os, signal, sys, numpy as np\n"
            "real = np.savez\n"
            "def slow(f, **a):\n"
            "    real(f, **a); os.kill(os.getpid(), signal.SIGHUP)\n"
            "np.savez = slow\n"
            "from app import cli\n"
            f"sys.exit(cli.main(['data', '--size', '200', '--quiet', '--out', {str(tmp_path / 'd.npz')!r}]))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=180)
    assert proc.returncode == 130, proc.stderr
    assert "interrupted" in proc.stderr and proc.stderr.strip().count("\n") == 0
    assert not [p.name for p in tmp_path.iterdir() if p.name != "d.npz.partial.npz"]


def test_a_second_sigterm_during_cleanup_is_ignored():
    """The first SIGTERM raises KeyboardInterrupt (the clean-up starts); one arriving during the
    clean-up is ignored instead of interrupting it with a traceback (deterministic: both signals
    are sent by the process to itself, the second inside the clean-up)."""
    code = r'''
import os, signal, sys
from app import cli
signal.signal(signal.SIGTERM, cli._sigterm)
try:
    os.kill(os.getpid(), signal.SIGTERM)
    signal.pause()
except KeyboardInterrupt:
    os.kill(os.getpid(), signal.SIGTERM)   # the second one, during the clean-up
    print("cleaned up")
'''
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout.strip() == "cleaned up" and "Traceback" not in r.stderr, r.stderr


@pytest.mark.skipif(not hasattr(os, "pipe"), reason="needs pipes")
def test_closed_stdout_pipe_exits_quietly():
    r, w = os.pipe()
    os.close(r)  # the reader is gone before the command writes
    proc = subprocess.run([sys.executable, "-m", "throwing", "situations", "--json"], stdout=w,
                          stderr=subprocess.PIPE, text=True, timeout=120)
    os.close(w)
    assert proc.returncode == 141, proc.stderr
    assert "Traceback" not in proc.stderr and "BrokenPipe" not in proc.stderr


def test_a_hang_up_of_the_whole_process_group_is_clean(tmp_path):
    """A closed terminal hangs up the process group: the dataset's workers and multiprocessing's
    resource tracker ignore it, the command saves its progress and says so in one line."""
    import time

    out = tmp_path / "big.npz"
    proc = subprocess.Popen([sys.executable, "-m", "throwing", "data", "--size", "200000", "--workers", "2",
                             "--quiet", "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    partial = out.with_name(out.name + ".partial.npz")
    for _ in range(600):
        if partial.exists():
            break
        time.sleep(0.1)
    os.killpg(proc.pid, signal.SIGHUP)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert err.strip().count("\n") == 0 and "progress saved" in err and "Traceback" not in err, err


def test_a_hang_up_of_a_suites_process_group_is_clean(tmp_path, tiny_data):
    import time

    proc = subprocess.Popen([sys.executable, "-m", "throwing", "suite", "--methods", "action-centre", "--seeds",
                             "10", "--budget", "3200", "--workers", "2", "--out-dir", str(tmp_path / "sh"),
                             "--data", str(tiny_data), "--quiet", "--no-verify"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    for _ in range(900):
        if list((tmp_path / "sh").rglob("*.json")):
            break
        time.sleep(0.1)
    os.killpg(proc.pid, signal.SIGHUP)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert err.strip().count("\n") == 0 and "Traceback" not in err and "resource_tracker" not in err, err
    # the line says how to go on, as `data` and `train` do (it said "throwing suite: interrupted")
    assert "rerun the same command to resume" in err and str(tmp_path / "sh") in err, err


@pytest.mark.usefixtures("no_warnings")
@pytest.mark.parametrize("sig", ["SIGHUP", "SIGTERM"])
def test_serve_stops_cleanly_on_a_hangup(sig, tmp_path):
    """A closed terminal (SIGHUP) stops the server as SIGTERM does: one line, exit status 130, no
    uvicorn tracebacks (a KeyboardInterrupt broke into its event loop before). It runs as a new
    user's first `throwing serve` does, in a folder without out/: the default archive's folder is
    made (a fresh clone's CI failed on "--archive directory out does not exist" before)."""
    import os
    import signal
    import subprocess
    import sys

    pytest.importorskip("fastapi")
    pytest.importorskip("uvicorn")
    if not hasattr(signal, sig):
        pytest.skip(f"no {sig} here")
    p = subprocess.Popen([sys.executable, "-m", "throwing", "serve", "--port", "0", "--threads", "--workers", "1"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=tmp_path,
                         env={**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "osmesa")})
    try:
        line = p.stdout.readline()  # printed once the generator is loaded, just before uvicorn serves
        assert "studio at http://127.0.0.1:" in line, line + p.stderr.read()
        port = int(line.split("http://127.0.0.1:")[1].split("/")[0])
        import time

        for _ in range(200):  # until uvicorn listens (and so has its signal handlers in place)
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1).close()
                break
            except OSError:
                time.sleep(0.05)
        time.sleep(0.2)
        p.send_signal(getattr(signal, sig))
        out, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
            p.communicate()
    assert p.returncode == 130, err
    assert "Traceback" not in err and "CancelledError" not in err, err
    assert err.strip() == "throwing serve: interrupted", err
    assert (tmp_path / "out" / "archive.sqlite").is_file()


# ---------------------------------------------------------------- worker pools: no hang, no orphan
def test_data_more_workers_than_cores_does_not_hang(tmp_path):
    out = tmp_path / "d.npz"
    workers = (os.cpu_count() or 1) + 3
    p = subprocess.Popen([sys.executable, "-m", "throwing", "data", "--size", "48", "--bins", "2", "--quiet",
                          "--workers", str(workers), "--out", str(out)], start_new_session=True,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        _, err = p.communicate(timeout=240)
    except subprocess.TimeoutExpired:
        os.killpg(p.pid, signal.SIGKILL)
        p.communicate()
        pytest.fail(f"throwing data --workers {workers} hung")
    assert p.returncode == 0, err
    assert len(np.load(out)["landing_x"]) == 48


def _big_result(i):
    time.sleep(0.3)
    return b"x" * (8 << 20)  # far more than a pipe holds: the sender blocks until someone reads


def test_worker_pool_closes_while_workers_are_blocked_sending():
    """multiprocessing.Pool.terminate() can hang on this load (8 workers, 8 MB results, one read): a
    worker blocked writing holds the queue's lock that terminate() needs. _Workers kills instead."""
    import threading

    from training.dataset import _Workers

    for _ in range(2):
        pool = _Workers(8, fn=_big_result)
        for c in range(16):
            pool.submit(c, c)
        assert len(pool.result(0)) == 8 << 20
        t = threading.Thread(target=pool.close, daemon=True)
        t.start()
        t.join(60)
        assert not t.is_alive(), "closing the worker pool hung"
        assert all(p.exitcode is not None for p in pool.procs)


def _children(pid):
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as f:
                    if int(f.read().rsplit(")", 1)[1].split()[1]) == pid:
                        out.append(int(d))
            except (OSError, IndexError, ValueError):
                pass
    return out


def _alive(pids):
    alive = []
    for p in pids:
        try:
            with open(f"/proc/{p}/stat") as f:
                if f.read().rsplit(")", 1)[1].split()[0] != "Z":
                    alive.append(p)
        except OSError:
            pass
    return alive


def _orphans(pids, seconds):
    """The processes of `pids` still alive after up to `seconds` (killed, so a failing test leaves none)."""
    for _ in range(int(seconds * 10)):
        if not _alive(pids):
            break
        time.sleep(0.1)
    left = _alive(pids)
    for k in left:
        os.kill(k, signal.SIGKILL)
    return left


@pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="needs /proc")
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL])
def test_data_leaves_no_orphan_workers(tmp_path, sig):
    out = tmp_path / "d.npz"
    p = subprocess.Popen([sys.executable, "-m", "throwing", "data", "--size", "200000", "--workers", "2", "--quiet",
                          "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    kids = []
    for _ in range(300):
        kids = _children(p.pid)
        if len(kids) >= 2 and out.with_name(out.name + ".lock").exists():
            break
        time.sleep(0.1)
    time.sleep(1.0)
    kids = _children(p.pid)
    assert kids, "no worker processes seen"
    p.send_signal(sig)
    _, err = p.communicate(timeout=120)
    assert p.returncode == (130 if sig == signal.SIGTERM else -signal.SIGKILL), err
    assert not _orphans(kids, 10), f"orphaned workers after {sig.name}"


@pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="needs /proc")
def test_the_executors_pool_leaves_no_orphan_workers():
    """The suite's and the certification's local executor (search.executors): a kill -9 of the
    process that maps the tasks ends its workers too."""
    code = ("import time\nfrom search.executors import map_tasks\n"
            "for _ in map_tasks(time.sleep, [60.0] * 4, 'local', 2):\n    pass\n")
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    kids = []
    for _ in range(300):
        kids = [k for k in _children(p.pid) if "spawn_main" in open(f"/proc/{k}/cmdline").read()]
        if len(kids) >= 2:
            break
        time.sleep(0.1)
    assert len(kids) >= 2, "no worker processes seen"
    time.sleep(1.0)  # the workers have run their initializer
    p.kill()
    p.communicate(timeout=60)
    assert not _orphans(kids, 5), "orphaned executor workers after SIGKILL"


@pytest.mark.skipif(not os.path.isdir("/proc/self"), reason="needs /proc")
def test_a_killed_load_leaves_no_server_behind():
    """kill -9 of `throwing load` ended it alone: its `throwing serve` (and the server's workers)
    went on holding the port under PID 1. The server now dies with it (--parent-pid)."""
    p = subprocess.Popen([sys.executable, "-m", "throwing", "load", "--clients", "1", "--plans", "2", "--l1-only",
                          "--workers", "1"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    kids = []
    for _ in range(300):
        kids = [k for k in _children(p.pid) if b"serve" in open(f"/proc/{k}/cmdline", "rb").read()]
        if kids:
            break
        time.sleep(0.1)
    assert kids, "no server process seen"
    time.sleep(3.0)  # the server is past its start (imports, --parent-pid), loading its generator
    kids += _children(kids[0])
    p.kill()
    p.communicate(timeout=60)
    assert not _orphans(kids, 5), "throwing load's server outlived it"


def test_a_program_a_command_runs_dies_with_it():
    """`throwing demo` runs its steps as `python -m throwing ...`; kill -9 of the demo left the step
    running under PID 1. A child started with `exec_dies_with_parent` ends with its parent."""
    if not sys.platform.startswith("linux"):
        pytest.skip("PR_SET_PDEATHSIG is Linux's")
    parent = subprocess.Popen([sys.executable, "-c", (
        "import subprocess, sys\n"
        "from throwing.environment import exec_dies_with_parent\n"
        "p = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(60)'], preexec_fn=exec_dies_with_parent)\n"
        "print(p.pid, flush=True)\n"
        "p.wait()\n")], stdout=subprocess.PIPE, text=True)
    child = int(parent.stdout.readline())
    os.kill(parent.pid, signal.SIGKILL)
    parent.wait(timeout=30)
    for _ in range(100):
        try:
            os.kill(child, 0)
        except ProcessLookupError:
            return
        try:
            with open(f"/proc/{child}/stat") as f:
                if f.read().rsplit(")", 1)[1].split()[0] == "Z":
                    return  # gone, waiting for its new parent to reap it
        except OSError:
            return
        time.sleep(0.1)
    os.kill(child, signal.SIGKILL)
    pytest.fail("the child outlived its parent")
