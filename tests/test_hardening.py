"""Issue 11: no traceback, no hang, no lost work and no code execution under hostile input and faults.

Each test names the defect of issue 11 it holds (docs/reliability.md lists them)."""

import json
import os
import signal
import subprocess
import sys
import time
import zipfile

import numpy as np
import pytest

from conftest import main_cli, random_motions
from throwing import fileio
from throwing.errors import SEED_MAX, UserError


def _strict_json(text):
    """json.loads that refuses NaN / Infinity (what a strict JSON reader does)."""
    def bad(name):
        raise ValueError(f"not JSON: {name}")
    return json.loads(text, parse_constant=bad)


def _motions_file(path, n=6, seed=0, **extra):
    th, w = random_motions(n, seed)
    np.savez(path, theta_init=th, weights=w, **extra)
    return path


def _bad(*args, env=None, message=None):
    """The CLI exits 2 with one line on stderr (no traceback)."""
    proc = main_cli(*args, env=env)
    assert proc.returncode == 2, proc.stderr + proc.stdout
    assert "Traceback" not in proc.stderr and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    if message is not None:
        assert message in proc.stderr, proc.stderr
    return proc.stderr


@pytest.fixture
def unwritable_dir(tmp_path):
    """A directory that cannot be written (as root, chmod does not stop writes: use /sys)."""
    if os.geteuid() != 0:
        d = tmp_path / "ro"
        d.mkdir()
        d.chmod(0o555)
        yield d
        d.chmod(0o755)
        return
    try:
        open("/sys/throwing-probe", "w").close()
    except OSError:
        yield __import__("pathlib").Path("/sys")
        return
    pytest.skip("no unwritable directory on this machine")


# ------------------------------------------------------------------ defect 2: worker pool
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


def test_workers_must_be_positive(tmp_path):
    _bad("data", "--size", 48, "--workers", -1, "--out", tmp_path / "d.npz", message="--workers")
    _bad("data", "--size", 48, "--workers", 0, "--out", tmp_path / "d.npz", message="--workers")


# ------------------------------------------------------------------ defect 3: outputs
def test_output_that_is_an_input_is_refused(tmp_path):
    src = _motions_file(tmp_path / "m.npz")
    before = src.read_bytes()
    _bad("simulate", src, "--out", src, message="input")
    _bad("simulate", src, "--out", tmp_path / "." / "m.npz", message="input")
    assert src.read_bytes() == before
    sit = tmp_path / "s.toml"
    sit.write_text('name = "s"\nfloor_min_height = 0.1\n')
    _bad("search", "--situation", sit, "--target", 1.0, "--space", "action", "--out", sit, message="input")
    _bad("search", "--situation", "l1", "--target", 1.0, "--space", "action", "--out", tmp_path / "p.npz",
         "--plot", tmp_path / "p.npz", message="--plot")
    assert sit.read_text().startswith('name = "s"')
    _bad("render", src, "--out", tmp_path / "m.png", "--situation", tmp_path / "m.png")


def test_non_regular_outputs_are_refused(tmp_path):
    src = _motions_file(tmp_path / "m.npz")
    # A private twin of /dev/null (never the real one: code without this check would replace it).
    null = tmp_path / "null"
    try:
        os.mknod(null, 0o666 | __import__("stat").S_IFCHR, os.makedev(1, 3))
    except (PermissionError, OSError):
        null = None
    if null is not None:
        _bad("simulate", src, "--out", null, message="not a regular file")
        assert null.exists() and not null.is_file()
    fifo = tmp_path / "fifo.npz"
    os.mkfifo(fifo)
    _bad("simulate", src, "--out", fifo, message="not a regular file")
    assert not fifo.is_file()


def test_output_symlink_is_written_through(tmp_path):
    src = _motions_file(tmp_path / "m.npz")
    target = tmp_path / "real.npz"
    target.write_bytes(b"old")
    link = tmp_path / "link.npz"
    link.symlink_to(target)
    main_cli("simulate", src, "--out", link, check=0)
    assert link.is_symlink() and len(np.load(target)["landing_x"]) == 6
    # a link to an input is an input
    link2 = tmp_path / "in.npz"
    link2.symlink_to(src)
    _bad("simulate", src, "--out", link2, message="input")


def test_long_output_names(tmp_path):
    src = _motions_file(tmp_path / "m.npz")
    ok = tmp_path / ("a" * 250 + ".npz")  # legal name; its temporary name must still fit
    main_cli("simulate", src, "--out", ok, check=0)
    assert len(np.load(ok)["landing_x"]) == 6
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
    _bad("simulate", src, "--out", tmp_path / ("b" * 256 + ".npz"), message="too long")
    # data also writes OUT.partial.npz and OUT.lock beside OUT: refused before any work
    _bad("data", "--size", 48, "--out", tmp_path / ("c" * 248 + ".npz"), message="too long")


def test_unwritable_output_directory(tmp_path, unwritable_dir):
    src = _motions_file(tmp_path / "m.npz")
    _bad("simulate", src, "--out", unwritable_dir / "r.npz", message="not writable")
    _bad("evaluate", "--n", 10, "--out-dir", unwritable_dir / "ev", message="not writable")
    _bad("evaluate", "--n", 10, "--out-dir", unwritable_dir, message="not writable")
    _bad("train", "--data", src, "--out", unwritable_dir / "run", message="not writable")
    _bad("compare", "--n", 10, "--out-dir", unwritable_dir / "cmp", message="not writable")


def test_disk_full_is_one_line_and_leaves_nothing(tmp_path, monkeypatch):
    def full(tmp):
        raise OSError(28, "No space left on device")

    with pytest.raises(UserError, match="No space left"):
        fileio.atomic_write(tmp_path / "x.npz", full)
    assert list(tmp_path.iterdir()) == []


def test_sigterm_during_final_write_leaves_no_temporary_file(tmp_path):
    src = _motions_file(tmp_path / "m.npz")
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


# ------------------------------------------------------------------ defect 4: lost work in data
def _small(**kw):
    from training import dataset

    return dataset.DataConfig(**{"size": 48, "n_bins": 2, "seed": 3, **kw})


def test_interrupt_while_finishing_keeps_the_work(tmp_path, monkeypatch):
    from throwing.errors import Interrupted
    from training import dataset

    ref = tmp_path / "ref.npz"
    dataset.generate(_small(), ref, workers=1, progress=False)
    out = tmp_path / "d.npz"
    real = dataset.situation_shares

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(dataset, "situation_shares", interrupted)
    with pytest.raises(Interrupted):
        dataset.generate(_small(), out, workers=1, progress=False)
    partial = out.with_name(out.name + ".partial.npz")
    assert partial.exists() and not out.exists()
    monkeypatch.setattr(dataset, "situation_shares", real)
    calls = []
    monkeypatch.setattr(dataset, "screen_chunk", lambda a: calls.append(a) or pytest.fail("re-screened"))
    dataset.generate(_small(), out, workers=1, progress=False)
    assert not partial.exists() and not calls
    a, b = np.load(ref), np.load(out)
    for k in ("theta_init", "weights", "landing_x"):
        np.testing.assert_array_equal(a[k], b[k])


def test_second_interrupt_while_saving_keeps_the_progress(tmp_path, monkeypatch):
    from throwing.errors import Interrupted
    from training import dataset

    out = tmp_path / "d.npz"
    real_screen, real_save = dataset.screen_chunk, np.savez
    n = {"chunks": 0}

    def screen(args):
        n["chunks"] += 1
        if n["chunks"] == 2:
            raise KeyboardInterrupt
        return real_screen(args)

    def save_with_second_ctrl_c(f, **arrays):
        os.kill(os.getpid(), signal.SIGINT)  # arrives while the progress is being written
        real_save(f, **arrays)

    monkeypatch.setattr(dataset, "screen_chunk", screen)
    monkeypatch.setattr(np, "savez", save_with_second_ctrl_c)
    with pytest.raises((Interrupted, KeyboardInterrupt)):
        dataset.generate(_small(size=100_000, n_bins=2), out, workers=1, progress=False)
    monkeypatch.setattr(np, "savez", real_save)
    d = fileio.load_npz(out.with_name(out.name + ".partial.npz"))
    assert d["meta"]["next_chunk"] == 1


def _default_sigint():
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_two_runs_cannot_share_an_output(tmp_path):
    out = tmp_path / "d.npz"
    args = [sys.executable, "-m", "throwing", "data", "--size", "200000", "--workers", "1", "--quiet",
            "--out", str(out)]
    # The child starts with Ctrl-C deliverable whatever the test process's signal state: in a full
    # CI run it once ignored both Ctrl-C below (inherited from the test process, never reproduced alone).
    a = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         preexec_fn=_default_sigint)
    lock = out.with_name(out.name + ".lock")
    try:
        for _ in range(600):
            if lock.exists() and lock.read_text().strip():
                break
            time.sleep(0.1)
        assert lock.exists(), "no lock file beside the output"
        err = _bad("data", "--size", "48", "--bins", "2", "--workers", "1", "--out", out)
        assert str(a.pid) in err and "lock" in err
        for _ in range(600):  # the refusal runs in-process in a moment: let the run save its progress once
            if out.with_name(out.name + ".partial.npz").exists():
                break
            time.sleep(0.1)
    finally:
        # Ctrl-C, and a second one if the first has not stopped it within a minute.
        aerr = None
        for wait in (60, 120):
            a.send_signal(signal.SIGINT)
            try:
                _, aerr = a.communicate(timeout=wait)
                break
            except subprocess.TimeoutExpired:
                continue
        else:
            a.kill()
            a.communicate()
            pytest.fail("the data run did not stop after two Ctrl-C")
    assert a.returncode == 130, aerr
    assert out.with_name(out.name + ".partial.npz").exists() and not lock.exists()


@pytest.mark.parametrize("tamper", ["no_seen", "no_next_chunk", "short_weights", "bad_count", "meta_list"])
def test_tampered_resume_file_is_reported(tmp_path, tamper):
    from training import dataset

    out = tmp_path / "d.npz"
    partial = out.with_name(out.name + ".partial.npz")
    state = dataset._State(_small(), dataset.DEFAULT_SPEC)
    state.add(*dataset.screen_chunk((3, 0, state.config.weight_range, state.spec)))
    state.save(partial)
    d = dict(np.load(partial))
    meta = json.loads(str(d["meta"]))
    if tamper == "no_seen":
        del d["seen"]
    elif tamper == "no_next_chunk":
        del meta["next_chunk"]
    elif tamper == "short_weights":
        d["weights"] = d["weights"][:-1]
    elif tamper == "bad_count":
        d["count"] = d["count"][:1]
    if tamper == "meta_list":
        d["meta"] = np.array("[1, 2]")
    else:
        d["meta"] = np.array(json.dumps(meta))
    np.savez(partial, **d)
    with pytest.raises(UserError, match="corrupt|JSON object") as e:
        dataset.generate(_small(), out, workers=1, progress=False)
    assert "delete" in str(e.value) or "JSON object" in str(e.value)


# ------------------------------------------------------------------ defect 5: one-line errors
def _npy_bytes(shape, dtype="<f8", payload=b"\0" * 64):
    header = repr({"descr": dtype, "fortran_order": False, "shape": tuple(shape)}).encode()
    header += b" " * (63 - (len(header) + 10) % 64) + b"\n"
    return b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little") + header + payload


def test_npz_header_claiming_huge_shape(tmp_path):
    src = tmp_path / "huge.npz"
    th, w = random_motions(2)
    with zipfile.ZipFile(src, "w") as z:
        z.writestr("theta_init.npy", _npy_bytes((10**12, 3)))
        z.writestr("weights.npy", _npy_bytes((2, 3, 10), payload=w.astype("<f8").tobytes()))
    err = _bad("simulate", src, "--out", tmp_path / "r.npz")
    assert "theta_init" in err and "TiB" in err


def test_npy_named_npz_and_odd_members(tmp_path):
    src = tmp_path / "m.npz"
    np.save(tmp_path / "m.npy", np.zeros((3, 3)))
    (tmp_path / "m.npy").rename(src)
    _bad("simulate", src, "--out", tmp_path / "r.npz", message="not an .npz")
    obj = tmp_path / "obj.npz"
    np.savez(obj, theta_init=np.array([{"a": 1}], dtype=object), weights=np.zeros((1, 3, 10)))
    _bad("simulate", obj, "--out", tmp_path / "r.npz", message="theta_init")


def test_sizes_are_checked_before_allocating(tmp_path):
    src = _motions_file(tmp_path / "m.npz", n=2000)
    small_memory = {"THROWING_MEMORY_LIMIT": str(50 * 2**20)}
    err = _bad("simulate", src, "--trajectories", "--out", tmp_path / "r.npz", env=small_memory)
    assert "memory" in err and "MiB" in err
    assert not (tmp_path / "r.npz").exists()
    _bad("search", "--situation", "l1", "--target", 1.0, "--popsize", 2_000_000, "--out", tmp_path / "s.npz",
         env=small_memory, message="memory")
    _bad("generate", "--n", 100_000_000, "--target", 1.0, "--out", tmp_path / "g.npz", env=small_memory,
         message="memory")
    _bad("data", "--size", 10**30, "--out", tmp_path / "d.npz", message="--size")
    _bad("data", "--size", 10**9, "--out", tmp_path / "d.npz", env=small_memory, message="memory")


def test_render_bad_file_contents(tmp_path):
    th, w = random_motions(3)
    out = tmp_path / "r.png"
    for name, extra in [("t1", {"target": np.ones(2)}), ("t2", {"target": np.array(["a", "b", "c"])})]:
        src = tmp_path / f"{name}.npz"
        np.savez(src, theta_init=th, weights=w, **extra)
        _bad("render", src, "--out", out, message="target")
    src = tmp_path / "lx.npz"
    np.savez(src, theta_init=th, weights=w, landing_x=np.array(["a", "b", "c"]))
    _bad("render", src, "--near", 1.0, "--out", out, message="landing_x")
    src = tmp_path / "meta.npz"
    np.savez(src, theta_init=th, weights=w, meta=np.array(json.dumps({"situation": {"behind_x_min": "x"}})))
    _bad("render", src, "--out", out, message="behind_x_min")
    src = tmp_path / "meta2.npz"
    np.savez(src, theta_init=th, weights=w, meta=np.array(json.dumps({"situation": "wall"})))
    _bad("render", src, "--out", out, message="situation")
    _bad("render", src, "--near", "nan", "--out", out, message="--near")
    _bad("render", src, "--near", "inf", "--out", out, message="--near")
    assert not out.exists()


def test_seeds_and_epochs_bounded(tmp_path):
    data = _dataset_file(tmp_path / "d.npz", size=256)  # one batch of flow-quick: the old code got as far as RUN_DIR
    _bad("search", "--situation", "l1", "--target", 1.0, "--seed", SEED_MAX + 1, "--out", tmp_path / "s.npz",
         message="--seed")
    for args in (["--seed", str(2**64)], ["--epochs", "nan"], ["--epochs", "inf"], ["--epochs", "1e300"],
                 ["--epochs", "-1"], ["--max-steps", "0"]):
        run = tmp_path / "run"
        _bad("train", "--data", data, "--out", run, "--config", "flow-quick", *args)
        assert not run.exists()


def test_largest_seed_works_for_search(tmp_path):
    from search import engine
    from throwing import situation

    res, _ = engine.search(situation.load("l1"), 1.0, space="action", seed=SEED_MAX, max_updates=1,
                           popsize=4, restarts=0, method="cma")
    assert res.updates == 1
    # the planner's sub-searches stay inside the seeds CMA-ES takes (a room the archive does not solve)
    fence = situation.from_dict({"name": "f", "box": [{"x": [0.85, 0.9], "z": [0.0, 0.9]}]})
    res, _ = engine.search(fence, 1.0, space="action", seed=SEED_MAX, max_updates=3, popsize=8)
    assert res.evaluations <= 24
    with pytest.raises(UserError, match="seed"):
        engine.search(situation.load("l1"), 1.0, space="action", seed=SEED_MAX + 1, max_updates=1, popsize=4)


def test_train_leaves_no_half_made_run_dir(tmp_path, monkeypatch, capsys):
    from pathlib import Path

    from app import cli
    from training import flow

    data = _dataset_file(tmp_path / "d.npz")
    run = tmp_path / "run"

    def fails_after_starting(data_path, run_dir, *a, **k):
        Path(run_dir).mkdir(exist_ok=True)
        (Path(run_dir) / "config.json").write_text("{}")
        raise UserError("something went wrong before the first checkpoint")

    monkeypatch.setattr(flow, "train", fails_after_starting)
    assert cli.main(["train", "--data", str(data), "--out", str(run), "--config", "flow-quick"]) == 2
    assert not run.exists()
    run.mkdir()  # an existing RUN_DIR is never removed
    assert cli.main(["train", "--data", str(data), "--out", str(run), "--config", "flow-quick"]) == 2
    assert run.exists()


def test_state_holding_a_list_is_refused(tmp_path):
    import torch
    from training import runs

    torch.save([1, 2, 3], tmp_path / "state.pt")
    with pytest.raises(UserError, match="not a training state"):
        runs.load_state(tmp_path / "state.pt")


def _dataset_file(path, size=24, **change):
    from training import dataset

    dataset.generate(_small(size=size), path, workers=1, progress=False)
    d = dict(np.load(path))
    d.update(change)
    np.savez(path, **d)
    return path


def test_dataset_with_bad_contents(tmp_path):
    from training import dataset

    p = _dataset_file(tmp_path / "a.npz")
    d = dict(np.load(p))
    for name, change, message in [
        ("strings", {"landing_x": np.array(["x"] * 24)}, "landing_x"),
        ("list", {"meta": np.array("[1, 2]")}, "JSON object"),
        ("far", {"landing_x": np.where(np.arange(24) == 0, 50.0, d["landing_x"])}, "target range"),
    ]:
        q = tmp_path / f"{name}.npz"
        np.savez(q, **{**d, **change})
        with pytest.raises(UserError, match=message):
            dataset.load_dataset(q)


# ------------------------------------------------------------------ defect 6: accepted nonsense
@pytest.mark.parametrize("d,message", [
    ({"joint_angle_weight": -1.0}, "joint_angle_weight"),
    ({"behind_x_min": 0.5, "front_x_max": 0.2}, "behind_x_min"),
    ({"floor_min_height": 5.0}, "floor_min_height"),
    ({"velocity_max": [1e-300, 1e-300, 1e-300]}, "velocity_max"),
    ({"behind_x_min": 2.0}, "behind_x_min"),
    ({"landing_tolerance": float("inf")}, "landing_tolerance"),
])
def test_impossible_or_nonsense_situations(d, message):
    from throwing import situation

    with pytest.raises(UserError, match=message):
        situation.from_dict(d)


def test_builtin_situations_still_load():
    from throwing import situation

    for name in situation.builtin_names() + situation.battery_names():
        situation.load(name)


def test_nonsense_flags(tmp_path):
    src = _motions_file(tmp_path / "m.npz")
    out = tmp_path / "r.png"
    _bad("render", src, "--behind-x-min", "nan", "--out", out, message="--behind-x-min")
    _bad("render", src, "--floor-min-height", "inf", "--out", out, message="--floor-min-height")
    _bad("render", src, "--behind-x-min", "0.5", "--front-x-max", "0.2", "--out", out, message="behind_x_min")
    s = tmp_path / "s.npz"
    _bad("search", "--situation", "l1", "--target", 1.0, "--restarts", -1, "--out", s, message="--restarts")
    _bad("search", "--situation", "l1", "--target", "nan", "--out", s, message="--target")
    _bad("search", "--situation", "l1", "--target", 1.0, "--popsize", 1, "--out", s, message="--popsize")
    _bad("evaluate", "--n", 0, message="--n")
    _bad("evaluate", "--n", 10, "--refine-steps", -1, message="--refine-steps")
    assert not out.exists() and not s.exists()


# ------------------------------------------------------------------ defect 7: noise
def _extreme_motions(path, n=20):
    rng = np.random.default_rng(0)
    th = rng.uniform(-1e3, 1e3, (n, 3))
    w = rng.uniform(-1, 1, (n, 3, 10)) * 10.0 ** rng.integers(0, 300, (n, 1, 1))
    np.savez(path, theta_init=th, weights=w)
    return path


def test_extreme_motions_are_quiet_and_json_is_strict(tmp_path):
    src = _extreme_motions(tmp_path / "x.npz")
    proc = main_cli("simulate", src, "--out", tmp_path / "r.npz", "--json", check=0)
    assert "Warning" not in proc.stderr and proc.stderr.strip() == "", proc.stderr
    s = _strict_json(proc.stdout)
    assert s["valid"] == 0
    proc = main_cli("simulate", src, "--backend", "mujoco", "--out", tmp_path / "r.npz", check=0)
    assert "unstable" not in proc.stderr and "Warning" not in proc.stderr, proc.stderr


def test_json_text_never_writes_nan_or_infinity(tmp_path):
    obj = {"a": float("inf"), "b": [float("nan"), np.float32(-np.inf), 1.5], "c": np.int64(3), "d": np.array([1.0, np.nan])}
    text = fileio.json_text(obj)
    assert _strict_json(text) == {"a": None, "b": [None, None, 1.5], "c": 3, "d": [1.0, None]}
    fileio.save_json(tmp_path / "x.json", obj)
    assert _strict_json((tmp_path / "x.json").read_text())["a"] is None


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
