"""Outputs land whole or not at all, under write errors: a file-size limit (RLIMIT_FSIZE, with
SIGXFSZ ignored so writes fail with EFBIG, as on a full disk) in a child process. Every output of
``render`` (PNG, GIF, MP4 through ffmpeg) and the checkpoint of ``train`` is written to a temporary
file and moved into place only when complete: a write error is one line, exit 2, and the old
file stays. ``fileio.outputs_together`` lands several outputs together or none of them."""

from __future__ import annotations

import json
import os
import resource
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from throwing import fileio
from throwing.errors import UserError

from conftest import main_cli

ROOT = Path(__file__).resolve().parents[1]


def _limited(limit_bytes):
    """A preexec_fn: files of the child may not grow past `limit_bytes` (writes beyond fail with EFBIG)."""

    def pre():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, resource.RLIM_INFINITY))
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)

    return pre


def _run_limited(args, limit_bytes, cwd, timeout=300):
    env = dict(os.environ, MUJOCO_GL="osmesa")
    return subprocess.run(args, preexec_fn=_limited(limit_bytes), capture_output=True, text=True, cwd=cwd,
                          env=env, timeout=timeout)


def _leftovers(folder, keep):
    return sorted(p.name for p in Path(folder).iterdir() if p.name not in keep)


@pytest.fixture
def motion_file(tmp_path, valid_motions):
    th, w = valid_motions
    path = tmp_path / "m.npz"
    fileio.save_npz(path, theta_init=th[:1], weights=w[:1], target=np.array([1.0]))
    return path


# ---------------------------------------------------------------- render
def test_render_mp4_under_a_file_size_limit_is_one_line_and_keeps_the_old_video(tmp_path, motion_file):
    """`(ulimit -f 20; throwing render m.npz --out keep.mp4)` exited 0 with its success line and left a
    20 KB unplayable file in place of the good keep.mp4 (imageio ignores ffmpeg's exit status)."""
    old = tmp_path / "keep.mp4"
    old.write_bytes(b"the good video that was there")
    r = _run_limited([sys.executable, "-m", "throwing", "render", str(motion_file), "--backend", "analytic",
                      "--out", str(old)], 20 * 1024, cwd=tmp_path)
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    assert r.stderr.strip().count("\n") == 0 and "cannot write" in r.stderr and "keep.mp4" in r.stderr, r.stderr
    assert "->" not in r.stdout  # no success line
    assert old.read_bytes() == b"the good video that was there"
    assert _leftovers(tmp_path, {"m.npz", "keep.mp4", "MUJOCO_LOG.TXT"}) == []


def test_every_render_format_keeps_the_old_file_on_a_write_error(tmp_path, motion_file):
    """PNG, GIF and MP4 under a 4 KB file-size limit (small frames: one child process for the three):
    a one-line UserError each, the old file untouched, no temporary file left. (The GIF used to print
    a 20-line "Exception ignored" traceback.)"""
    script = textwrap.dedent(f"""
        import json, sys
        from throwing import render
        from throwing.errors import UserError
        out = {{}}
        for ext in ("png", "gif", "mp4"):
            try:
                render.render({str(motion_file)!r}, "keep." + ext, backend="analytic", width=160, height=96)
                out[ext] = "written"
            except UserError as e:
                out[ext] = "UserError: " + str(e)
        sys.stdout.write(json.dumps(out))
    """)
    for ext in ("png", "gif", "mp4"):
        (tmp_path / f"keep.{ext}").write_bytes(b"old " + ext.encode())
    r = _run_limited([sys.executable, "-c", script], 4 * 1024, cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "Exception ignored" not in r.stderr and "Traceback" not in r.stderr, r.stderr
    got = json.loads(r.stdout)
    for ext in ("png", "gif", "mp4"):
        assert got[ext].startswith("UserError: cannot write keep." + ext), got
        assert "\n" not in got[ext]
        assert (tmp_path / f"keep.{ext}").read_bytes() == b"old " + ext.encode()
    assert _leftovers(tmp_path, {"m.npz", "keep.png", "keep.gif", "keep.mp4", "MUJOCO_LOG.TXT"}) == []


def test_the_mp4_writer_checks_ffmpegs_exit_status(tmp_path, monkeypatch):
    """ffmpeg failing (here: an option it refuses) is a one-line UserError, not a truncated video."""
    from throwing import render

    monkeypatch.setattr(render, "MP4_CRF", "not-a-number")
    frames = [np.zeros((32, 48, 3), np.uint8)] * 3
    out = tmp_path / "v.mp4"
    out.write_bytes(b"old")
    with pytest.raises(UserError, match=r"cannot write .*v\.mp4: ffmpeg exited with status"):
        render._write_video(out, frames)
    assert out.read_bytes() == b"old" and _leftovers(tmp_path, {"v.mp4"}) == []
    monkeypatch.undo()
    render._write_video(out, frames)  # and the real command writes an MP4
    data = out.read_bytes()
    assert data[4:8] == b"ftyp" and len(data) > 100 and _leftovers(tmp_path, {"v.mp4"}) == []


# ---------------------------------------------------------------- train
@pytest.fixture(scope="module")
def small_data(tmp_path_factory):
    from training.dataset import DataConfig, generate

    path = tmp_path_factory.mktemp("data") / "d.npz"
    generate(DataConfig(size=400, seed=5), path, workers=1, progress=False)
    return path


def test_train_under_a_file_size_limit_is_one_line_and_keeps_the_last_checkpoint(tmp_path, small_data):
    """`throwing train` under a file-size limit gave torch's RuntimeError traceback (torch's own file
    writer); now the checkpoint is serialised in memory and written atomically: one line, exit 2,
    state.pt and generator.pt as they were."""
    run = tmp_path / "run"
    main_cli("train", "--data", small_data, "--out", run, "--config", "abl-base", "--max-steps", "2", "--quiet",
             check=0)
    before = {n: (run / n).read_bytes() for n in ("state.pt", "generator.pt", "losses.csv", "losses.png")}
    r = _run_limited([sys.executable, "-m", "throwing", "train", "--data", str(small_data), "--out", str(run),
                      "--config", "abl-base", "--max-steps", "2", "--quiet", "--resume"], 1024 * 1024, cwd=tmp_path)
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert r.stderr.strip().count("\n") == 0 and "cannot write" in r.stderr, r.stderr
    assert "the last checkpoint (step 2) is kept" in r.stderr, r.stderr
    assert {n: (run / n).read_bytes() for n in before} == before
    assert [p.name for p in run.iterdir() if p.name.startswith(".")] == []  # no temporary file


def test_run_files_keep_their_format(tmp_path):
    """The run files, now made in memory and written by fileio.write_bytes, are what they were:
    torch files torch reads, losses.csv with its CRLF rows (csv's own), read back by read_losses_csv."""
    from training import runs

    path = tmp_path / "state.pt"
    runs.atomic_torch_save(path, {"step": 1, "key": {}})
    assert fileio.load_torch(path)["step"] == 1
    runs.write_csv(tmp_path / "losses.csv", [(1, 0.5, 2.0)], ("step", "loss", "seconds"))
    assert (tmp_path / "losses.csv").read_bytes() == b"step,loss,seconds\r\n1,0.5,2.0\r\n"
    assert runs.read_losses_csv(tmp_path / "losses.csv") == (("step", "loss", "seconds"), [(1, 0.5, 2.0)])
    assert _leftovers(tmp_path, {"state.pt", "losses.csv"}) == []


# ---------------------------------------------------------------- several outputs together
def test_outputs_together_land_together(tmp_path):
    a, b = tmp_path / "m.npz", tmp_path / "p.png"
    with fileio.outputs_together():
        fileio.save_text(a, "motion")
        assert not a.exists()  # staged, not in place yet
        fileio.write_bytes(b, b"plot")
    assert a.read_text() == "motion" and b.read_bytes() == b"plot"
    assert _leftovers(tmp_path, {"m.npz", "p.png"}) == []


@pytest.mark.parametrize("failure", ["oserror", "exception", "interrupt"])
def test_outputs_together_land_not_at_all_on_an_error(tmp_path, failure):
    """`search --out m.npz --plot p.png`: the plot failing left m.npz written. In the block, a failing
    second output (a write error, any exception, Ctrl-C) leaves every old output and no temporary."""
    a, b = tmp_path / "m.npz", tmp_path / "p.png"
    a.write_text("old motion")

    def fail(tmp):
        Path(tmp).write_bytes(b"half a plot")
        if failure == "oserror":
            raise OSError(27, "File too large")
        if failure == "exception":
            raise RuntimeError("the plot failed")
        raise KeyboardInterrupt

    expected = {"oserror": UserError, "exception": RuntimeError, "interrupt": KeyboardInterrupt}[failure]
    with pytest.raises(expected):
        with fileio.outputs_together():
            fileio.save_text(a, "new motion")
            fileio.atomic_write(b, fail)
    assert a.read_text() == "old motion" and not b.exists()
    assert _leftovers(tmp_path, {"m.npz"}) == []


def test_outputs_together_nested_and_rewritten(tmp_path):
    a = tmp_path / "a.json"
    with fileio.outputs_together():
        fileio.save_json(a, {"v": 1})
        with fileio.outputs_together():  # an inner block joins the outer one
            fileio.save_json(a, {"v": 2})  # the later write lands
        assert not a.exists()
    assert json.loads(a.read_text()) == {"v": 2} and _leftovers(tmp_path, {"a.json"}) == []
    fileio.save_json(a, {"v": 3})  # outside any block: in place at once, as always
    assert json.loads(a.read_text()) == {"v": 3}


def test_losses_under_a_file_size_limit_is_one_line(tmp_path):
    """`(ulimit -f 10; throwing losses --run paper --out l.png)` exited 2 with its line, but TensorBoard's
    writer thread (converting the shipped run's losses.csv) added an 18-line "Exception in thread"."""
    pytest.importorskip("tensorboard")
    old = tmp_path / "l.png"
    old.write_bytes(b"the figure that was there")
    r = _run_limited([sys.executable, "-m", "throwing", "losses", "--run", "paper", "--out", str(old)], 10 * 1024,
                     cwd=tmp_path)
    assert r.returncode == 2, (r.returncode, r.stdout, r.stderr)
    assert r.stderr.strip().count("\n") == 0 and "Traceback" not in r.stderr, r.stderr
    assert old.read_bytes() == b"the figure that was there"
