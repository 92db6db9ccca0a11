"""Outputs: one check of every output before any work (never one of the command's inputs, even named
through a link, a run's or a suite's folder, or a checkpoint folder; never a device, a FIFO or a
folder; a name the file system can hold, in a folder that can be written), atomic writes that land
whole or not at all (a full disk, a file-size limit in a child process: one line, exit 2, the old
file kept; several outputs together or none), no half-made run or demo folder, strict JSON and quiet
output on extreme motions.

A refusal is `conftest.bad_cli`'s: exit status 2, one line, no traceback."""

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

from conftest import bad_cli, dataset_file, fake_run, main_cli, save_motions, tensorboard_available, tiny_suite
from throwing import fileio
from throwing import situation as S
from throwing.errors import UserError

needs_tb = pytest.mark.skipif(not tensorboard_available(), reason="the optional package tensorboard is not installed")


def _strict_json(text):
    """json.loads that refuses NaN / Infinity (what a strict JSON reader does)."""
    def bad(name):
        raise ValueError(f"not JSON: {name}")
    return json.loads(text, parse_constant=bad)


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


# ---------------------------------------------------------------- one output check, before any work
def test_output_that_is_an_input_is_refused(tmp_path):
    src = save_motions(tmp_path / "m.npz")
    before = src.read_bytes()
    assert "input" in bad_cli(["simulate", src, "--out", src])
    assert "input" in bad_cli(["simulate", src, "--out", tmp_path / "." / "m.npz"])
    assert src.read_bytes() == before
    sit = tmp_path / "s.toml"
    sit.write_text('name = "s"\nfloor_min_height = 0.1\n')
    assert "input" in bad_cli(["search", "--situation", sit, "--target", 1.0, "--space", "action", "--out", sit])
    assert "--plot" in bad_cli(["search", "--situation", "l1", "--target", 1.0, "--space", "action", "--out",
                                tmp_path / "p.npz", "--plot", tmp_path / "p.npz"])
    assert sit.read_text().startswith('name = "s"')
    bad_cli(["render", src, "--out", tmp_path / "m.png", "--situation", tmp_path / "m.png"])


def test_non_regular_outputs_are_refused(tmp_path):
    src = save_motions(tmp_path / "m.npz")
    # A private twin of /dev/null (never the real one: code without this check would replace it).
    null = tmp_path / "null"
    try:
        os.mknod(null, 0o666 | __import__("stat").S_IFCHR, os.makedev(1, 3))
    except (PermissionError, OSError):
        null = None
    if null is not None:
        assert "not a regular file" in bad_cli(["simulate", src, "--out", null])
        assert null.exists() and not null.is_file()
    fifo = tmp_path / "fifo.npz"
    os.mkfifo(fifo)
    assert "not a regular file" in bad_cli(["simulate", src, "--out", fifo])
    assert not fifo.is_file()


def test_output_symlink_is_written_through(tmp_path):
    src = save_motions(tmp_path / "m.npz")
    target = tmp_path / "real.npz"
    target.write_bytes(b"old")
    link = tmp_path / "link.npz"
    link.symlink_to(target)
    main_cli("simulate", src, "--out", link, check=0)
    assert link.is_symlink() and len(np.load(target)["landing_x"]) == 6
    # a link to an input is an input
    link2 = tmp_path / "in.npz"
    link2.symlink_to(src)
    assert "input" in bad_cli(["simulate", src, "--out", link2])


def test_long_output_names(tmp_path):
    src = save_motions(tmp_path / "m.npz")
    ok = tmp_path / ("a" * 250 + ".npz")  # legal name; its temporary name must still fit
    main_cli("simulate", src, "--out", ok, check=0)
    assert len(np.load(ok)["landing_x"]) == 6
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
    assert "too long" in bad_cli(["simulate", src, "--out", tmp_path / ("b" * 256 + ".npz")])
    # data also writes OUT.partial.npz and OUT.lock beside OUT: refused before any work
    assert "too long" in bad_cli(["data", "--size", 48, "--out", tmp_path / ("c" * 248 + ".npz")])


def test_unwritable_output_directory(tmp_path, unwritable_dir):
    src = save_motions(tmp_path / "m.npz")
    assert "not writable" in bad_cli(["simulate", src, "--out", unwritable_dir / "r.npz"])
    assert "not writable" in bad_cli(["evaluate", "--n", 10, "--out-dir", unwritable_dir / "ev"])
    assert "not writable" in bad_cli(["evaluate", "--n", 10, "--out-dir", unwritable_dir])
    assert "not writable" in bad_cli(["train", "--data", src, "--out", unwritable_dir / "run"])
    assert "not writable" in bad_cli(["compare", "--n", 10, "--out-dir", unwritable_dir / "cmp"])


def test_an_output_named_like_a_folder_is_refused(tmp_path):
    from throwing import fileio

    with pytest.raises(UserError, match="names a folder"):
        fileio.check_output(str(tmp_path / "newdir") + "/")
    assert not (tmp_path / "newdir").exists()


def test_search_plot_must_be_a_png(tmp_path):
    assert ".png" in bad_cli(["search", "--situation", "l1", "--target", 1.0, "--quiet", "--plot", tmp_path / "p.jpg"])
    assert not (tmp_path / "p.jpg").exists()


def test_train_folders_under_a_file_say_it_is_not_a_directory(tmp_path, data):
    """`train --logdir d.npz/sub` said "directory d.npz does not exist" when d.npz is a file."""
    err = bad_cli(["train", "--data", data, "--out", tmp_path / "run", "--logdir", f"{data}/sub", "--max-steps", "1"])
    assert f"{data} is not a directory" in err and "does not exist" not in err, err
    err = bad_cli(["train", "--data", data, "--out", f"{data}/sub/run", "--max-steps", "1"])
    assert f"{data} is not a directory" in err, err
    err = bad_cli(["ablation", "--data", data, "--heldout", data, "--out-dir", f"{data}/abl"])
    assert f"{data} is not a directory" in err, err
    assert not (tmp_path / "run").exists()
    fileio.check_parent_folder(tmp_path / "new" / "deeper" / "x")  # a missing folder is not this error


# ---------------------------------------------------------------- outputs never replace an input
def test_outputs_never_replace_a_file_the_command_reads(tmp_path):
    import shutil

    from conftest import bad_cli
    from training.generators import SHIPPED

    ck, fs = tmp_path / "ck", tmp_path / "fs"
    shutil.copytree(SHIPPED["cgan"], ck)
    shutil.copytree(SHIPPED["flow-surrogate"], fs)
    before = {p: p.read_bytes() for p in (ck / "generator.pt", fs / "base.pt")}
    assert "also an input" in bad_cli(["generate", "--checkpoint", ck, "--n", 2, "--target", 1.0,
                                       "--out", ck / "generator.pt"])
    assert "also an input" in bad_cli(["search", "--situation", "l1", "--target", 1.0, "--checkpoint", fs,
                                       "--out", fs / "base.pt", "--quiet"])
    s = tmp_path / "S"
    s.mkdir()
    (s / "s.toml").write_text('name = "s"\ntargets = [1.0]\n')
    assert "also an input" in bad_cli(["search-battery", "--situations", s, "--out", s / "s.toml", "--seeds", 1])
    data = tmp_path / "d.npz"
    from training.dataset import DataConfig, generate as make_dataset

    make_dataset(DataConfig(size=200, seed=1), data, workers=1, progress=False)
    keep = data.read_bytes()
    assert "also an input" in bad_cli(["suite", "--data", data, "--report", data, "--out-dir", tmp_path / "o",
                                       "--seeds", 1, "--quiet"])
    rb = tmp_path / "rb"
    rb.mkdir()
    shutil.copy(data, rb / "robot.npz")
    assert "also an input" in bad_cli(["robot", "--data", rb / "robot.npz", "--out-dir", rb, "--n", 5])
    for p, b in before.items():
        assert p.read_bytes() == b
    assert data.read_bytes() == keep and (rb / "robot.npz").read_bytes() == keep
    assert (s / "s.toml").read_text().startswith('name = "s"')


def test_outputs_inside_a_run_or_suite_folder_never_replace_an_input(tmp_path, tiny_data):
    """A dataset named RUN_DIR/config.json or OUT_DIR/suite.json, a situation file named as the report,
    a figures folder that is a file: refused before any work, the input intact."""
    import shutil

    (tmp_path / "r").mkdir()
    shutil.copy(tiny_data, tmp_path / "r" / "config.json")
    assert "is also an input" in bad_cli(["train", "--config", "flow-quick", "--data", tmp_path / "r" / "config.json",
                                          "--out", tmp_path / "r", "--max-steps", 1])
    situations = tmp_path / "S"
    situations.mkdir()
    shutil.copy(S.BUILTIN_DIR / "battery" / "plain.toml", situations)
    suite = ["suite", "--situations", situations, "--targets", 1.0, "--methods", "action-centre", "--seeds", 1,
             "--budget", 64, "--workers", 1, "--quiet", "--no-verify"]
    assert "is also an input" in bad_cli([*suite, "--data", tiny_data, "--out-dir", tmp_path / "su",
                                          "--report", situations / "plain.toml"])
    for name in ("suite.json", "SUITE.md"):
        folder = tmp_path / f"su-{name}"
        folder.mkdir()
        shutil.copy(tiny_data, folder / name)
        assert "is also an input" in bad_cli([*suite, "--data", folder / name, "--out-dir", folder])
        assert (folder / name).read_bytes() == tiny_data.read_bytes()
    (tmp_path / "su").mkdir()
    (tmp_path / "su" / "x.npz").write_bytes(b"x")
    assert "is not a folder" in bad_cli([*suite, "--data", tiny_data, "--out-dir", tmp_path / "su", "--figures",
                                         "x.npz"])
    assert (situations / "plain.toml").read_text().startswith("description")


def test_links_in_output_folders_never_write_onto_an_input(tmp_path, tiny_data):
    """coverage.png linked to the checkpoint, a suite run file linked to the dataset, a report figure
    linked to a stage output, the report named as its own input: refused or replaced as links."""
    import json
    import shutil

    from training.generators import SHIPPED

    shutil.copytree(SHIPPED["cgan"], tmp_path / "ck")
    before = (tmp_path / "ck" / "generator.pt").read_bytes()
    (tmp_path / "cov").mkdir()
    os.symlink(tmp_path / "ck" / "generator.pt", tmp_path / "cov" / "coverage.png")
    # a link among a command's own files: refused whatever it points at (checked before the inputs)
    assert "is a symbolic link" in bad_cli(["coverage", "--checkpoint", tmp_path / "ck", "--data", tiny_data, "--n", 20,
                                            "--cells", "plain@0.82", "--out-dir", tmp_path / "cov", "--quiet"])
    assert (tmp_path / "ck" / "generator.pt").read_bytes() == before
    data = tmp_path / "dS.npz"
    shutil.copy(tiny_data, data)
    run = tmp_path / "s2" / "runs" / "action-centre" / "l1@1.00" / "0.json"
    run.parent.mkdir(parents=True)
    os.symlink(data, run)
    r = tiny_suite(tmp_path / "s2", data)
    assert r.returncode == 0, r.stderr
    assert data.read_bytes() == tiny_data.read_bytes() and not run.is_symlink() and json.loads(run.read_text())
    (tmp_path / "I").mkdir()
    (tmp_path / "I" / "evaluation.json").write_text(json.dumps({"mean_error_pct": 1.0}))
    assert "is also an input" in bad_cli(["report", "--inputs", tmp_path / "I", "--out",
                                          tmp_path / "I" / "evaluation.json", "--data", tiny_data])
    out = tmp_path / "nd" / "sub" / "R.md"
    assert "is also an input" in bad_cli(["report", "--inputs", tmp_path / "I", "--out", out, "--data", out])
    assert not (tmp_path / "nd").exists()  # refused before any folder is left behind


def test_demo_log_that_is_a_fifo_or_a_folder_and_demo_json(tmp_path):
    from conftest import main_cli

    (tmp_path / "F").mkdir()
    os.mkfifo(tmp_path / "F" / "demo.log")
    assert "not a regular file" in bad_cli(["demo", "--out-dir", tmp_path / "F", "--no-video"])
    (tmp_path / "D" / "demo.log").mkdir(parents=True)
    assert "is a directory" in bad_cli(["demo", "--out-dir", tmp_path / "D", "--no-video"])
    import json

    r = main_cli("demo", "--dry-run", "--json", "--out-dir", tmp_path / "j", check=0)
    assert json.loads(r.stdout)["commands"][0].startswith("throwing search")
    assert not (tmp_path / "j").exists()


def test_train_refuses_a_folder_that_holds_a_generator(tmp_path):
    import shutil

    from training.generators import SHIPPED

    ck = tmp_path / "ck"
    shutil.copytree(SHIPPED["cgan"], ck)
    before = (ck / "generator.pt").read_bytes()
    data = tmp_path / "d.npz"
    subprocess.run([sys.executable, "-m", "throwing", "data", "--size", "300", "--quiet", "--out", str(data)],
                   check=True, capture_output=True)
    assert "already holds a generator" in bad_cli(["train", "--data", data, "--out", ck, "--config", "quick",
                                                   "--max-steps", 1])
    assert (ck / "generator.pt").read_bytes() == before
    assert "input" in bad_cli(["train", "--data", data, "--out", ck, "--config", "flow-surrogate", "--base", ck,
                               "--max-steps", 1])


def test_ablation_never_trains_onto_its_dataset(tmp_path, data):
    """`cp d.npz abl2/abl-base/losses.csv; throwing ablation --data abl2/abl-base/losses.csv ...
    --out-dir abl2 --variants abl-base` replaced the dataset with a 3 KB CSV."""
    run_dir = tmp_path / "abl2" / "abl-base"
    run_dir.mkdir(parents=True)
    for name in ("losses.csv", "config.json", "evaluation.png"):
        copy = run_dir / name
        copy.write_bytes(data.read_bytes())
        for flag in ("--data", "--heldout"):
            args = ["--data", data, "--heldout", data]
            args[args.index(flag) + 1] = copy
            err = bad_cli(["ablation", *args, "--out-dir", tmp_path / "abl2", "--variants", "abl-base",
                           "--max-steps", "1", "--quiet"])
            assert "is also an input" in err and name in err, err
        assert copy.read_bytes() == data.read_bytes()
        copy.unlink()
    assert sorted(p.name for p in run_dir.iterdir()) == []  # nothing trained


def test_report_figures_stay_inside_the_reports_folder(tmp_path):
    """`throwing report --figures ../../x` wrote the figures outside the report's folder."""
    (tmp_path / "inputs").mkdir()
    (tmp_path / "inputs" / "primitives.png").write_bytes(b"png")
    reports = tmp_path / "a" / "b" / "reports"
    for figures in ("../../x", "../figs", str(tmp_path / "abs"), "ok/../../x"):
        err = bad_cli(["report", "--inputs", tmp_path / "inputs", "--out", reports / "REPORT.md",
                       "--data", tmp_path / "none.npz", "--figures", figures])
        assert "leaves the report's folder" in err, err
    assert not (tmp_path / "a").exists() and not (tmp_path / "x").exists() and not (tmp_path / "abs").exists()
    reports.mkdir(parents=True)
    (tmp_path / "elsewhere").mkdir()
    (reports / "figs").symlink_to(tmp_path / "elsewhere")
    err = bad_cli(["report", "--inputs", tmp_path / "inputs", "--out", reports / "REPORT.md",
                   "--data", tmp_path / "none.npz", "--figures", "figs"])
    assert "through a symlink" in err
    assert not any((tmp_path / "elsewhere").iterdir()) and not (reports / "REPORT.md").exists()
    main_cli("report", "--inputs", tmp_path / "inputs", "--out", reports / "REPORT.md", "--data",
             tmp_path / "none.npz", "--figures", "pics/v1", check=0)
    assert (reports / "pics" / "v1" / "primitives.png").read_bytes() == b"png"
    assert "](pics/v1/primitives.png)" in (reports / "REPORT.md").read_text()


def test_a_refused_report_leaves_no_folder(tmp_path):
    """A dataset refused while the report is written (an object array): the folders the report made
    for itself go again (it left REPORT's folder and an empty figures/ behind)."""
    bad = tmp_path / "pick.npz"
    np.savez(bad, theta_init=np.array([object()], dtype=object))
    (tmp_path / "inputs").mkdir()
    for flag in ("--data", "--data-paper"):
        err = bad_cli(["report", "--inputs", tmp_path / "inputs", "--out", tmp_path / "r" / "REPORT.md", flag, bad])
        assert "Python objects" in err and not (tmp_path / "r").exists(), err


@needs_tb
def test_losses_figure_never_replaces_what_it_reads(tmp_path):
    run = fake_run(tmp_path / "run")
    (event,) = (run / "tb").iterdir()
    link = tmp_path / "l.png"
    link.symlink_to(event)
    assert "is also an input" in bad_cli(["losses", "--run", run, "--out", link])


# ---------------------------------------------------------------- atomic: whole or not at all, no half-made folder
def test_disk_full_is_one_line_and_leaves_nothing(tmp_path, monkeypatch):
    def full(tmp):
        raise OSError(28, "No space left on device")

    with pytest.raises(UserError, match="No space left"):
        fileio.atomic_write(tmp_path / "x.npz", full)
    assert list(tmp_path.iterdir()) == []


def test_train_leaves_no_half_made_run_dir(tmp_path, monkeypatch, capsys):
    from pathlib import Path

    from app import cli
    from training import flow

    data = dataset_file(tmp_path / "d.npz")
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


def test_demo_leaves_no_folder_on_a_refusal_a_dry_run_or_a_failed_step(tmp_path):
    """A target out of range is refused before the folder is made; --dry-run makes nothing; a step
    that fails (here: rendering without a usable GL) removes the folder the demo made."""
    from conftest import bad_cli, run_cli

    assert "outside the range" in bad_cli(["demo", "--out-dir", tmp_path / "a" / "b", "--target", 7])
    r = run_cli("demo", "--out-dir", tmp_path / "dry", "--dry-run", check=0)
    assert "throwing search" in r.stdout
    r = run_cli("demo", "--out-dir", tmp_path / "new" / "demo", "--no-video", env={"MUJOCO_GL": "glfw", "DISPLAY": ""})
    # stderr: the steps as they run (progress), then the one-line error
    errors = [ln for ln in r.stderr.strip().splitlines() if "error" in ln]
    assert r.returncode == 2 and len(errors) == 1 and "step failed" in errors[0], r.stderr
    assert r.stderr.strip().splitlines()[-1] == errors[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == []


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


# ---------------------------------------------------------------- write errors: a file-size limit in a child process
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


def test_train_under_a_file_size_limit_is_one_line_and_keeps_the_last_checkpoint(tmp_path, data):
    """`throwing train` under a file-size limit gave torch's RuntimeError traceback (torch's own file
    writer); now the checkpoint is serialised in memory and written atomically: one line, exit 2,
    state.pt and generator.pt as they were."""
    run = tmp_path / "run"
    main_cli("train", "--data", data, "--out", run, "--config", "abl-base", "--max-steps", "2", "--quiet",
             check=0)
    before = {n: (run / n).read_bytes() for n in ("state.pt", "generator.pt", "losses.csv", "losses.png")}
    r = _run_limited([sys.executable, "-m", "throwing", "train", "--data", str(data), "--out", str(run),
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


# ---------------------------------------------------------------- quiet on extreme motions, strict JSON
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


def test_robot_with_one_unstable_throw_draws_its_figure(tmp_path, tiny_data):
    from conftest import main_cli

    import numpy as np

    d = np.load(tiny_data)
    th, w = d["theta_init"][:5].copy(), d["weights"][:5].copy()
    w[0] = 1e300  # finite: simulated, unstable on MuJoCo
    np.savez(tmp_path / "ext.npz", theta_init=th, weights=w, landing_x=d["landing_x"][:5])
    main_cli("robot", "--data", tmp_path / "ext.npz", "--n", 5, "--out-dir", tmp_path / "rb", "--json", check=0)
    assert (tmp_path / "rb" / "robot.png").is_file()


# ---------------------------------------------------------------- folders a command writes its own files in
def test_a_link_inside_an_output_folder_is_never_written_through(tmp_path):
    """`model --dir D` with D/arm.xml a link to a dataset replaced the dataset with XML; `rooms draw`
    wrote a room file through a link onto another file. A command's own files in its folder are
    written there: a link among them is refused before any work, its target untouched."""
    victim = tmp_path / "precious.txt"
    victim.write_text("keep")
    (tmp_path / "models").mkdir()
    (tmp_path / "models" / "arm.xml").symlink_to(victim)
    assert "is a symbolic link" in bad_cli(["model", "--dir", tmp_path / "models"])
    assert not (tmp_path / "models" / "scene.xml").exists()
    from throwing import rooms

    name = rooms.draw(1, seed=5)[0].name
    (tmp_path / "rooms").mkdir()
    (tmp_path / "rooms" / f"{name}.toml").symlink_to(victim)
    assert "is a symbolic link" in bad_cli(["rooms", "draw", "--n", 1, "--seed", 5, "--out-dir", tmp_path / "rooms"])
    assert victim.read_text() == "keep"


def test_rooms_draw_writes_every_room_file_or_none(tmp_path, monkeypatch):
    """On a full disk `rooms draw --n 400` left 16 of its 400 files in a folder it had made."""
    from app import cli

    calls = []
    real = fileio.save_text

    def fills_up(path, text):
        calls.append(path)
        if len(calls) == 5:
            raise UserError(f"cannot write {path}: No space left on device")
        return real(path, text)

    monkeypatch.setattr(fileio, "save_text", fills_up)
    assert cli.main(["rooms", "draw", "--n", "8", "--seed", "1", "--out-dir", str(tmp_path / "new")]) == 2
    assert not (tmp_path / "new").exists()
    (tmp_path / "old").mkdir()
    (tmp_path / "old" / "mine.toml").write_text("x")
    calls.clear()
    assert cli.main(["rooms", "draw", "--n", "8", "--seed", "1", "--out-dir", str(tmp_path / "old")]) == 2
    assert sorted(p.name for p in (tmp_path / "old").iterdir()) == ["mine.toml"]


def test_model_check_reads_only_regular_files(tmp_path):
    """`model --check` hung on a FIFO and raised IsADirectoryError / UnicodeDecodeError tracebacks."""
    d = tmp_path / "m"
    assert main_cli("model", "--dir", d).returncode == 0
    assert main_cli("model", "--check", "--dir", d).returncode == 0
    (d / "arm.xml").unlink()
    os.mkfifo(d / "arm.xml")
    assert "is not a regular file" in bad_cli(["model", "--check", "--dir", d])
    (d / "arm.xml").unlink()
    (d / "arm.xml").mkdir()
    assert "is not a regular file" in bad_cli(["model", "--check", "--dir", d])
    (d / "arm.xml").rmdir()
    (d / "arm.xml").write_bytes(os.urandom(3000))
    r = main_cli("model", "--check", "--dir", d)
    assert r.returncode == 1 and "arm.xml differs" in r.stderr and "Traceback" not in r.stderr, r.stderr


def test_outputs_in_a_folder_land_together_or_not_at_all(tmp_path):
    """The one rule behind evaluate, compare, report, suite's report, robot-experiments, model and rooms
    draw (a full disk left half-made folders and old files beside new ones)."""
    from throwing.errors import WriteError

    new = tmp_path / "a" / "new"
    with pytest.raises(UserError, match="disk full"):
        with fileio.outputs_in(new) as out:
            fileio.save_text(out / "one.txt", "1")
            raise WriteError("disk full")
    assert not (tmp_path / "a").exists()
    old = tmp_path / "old"
    old.mkdir()
    for name in ("one.txt", "two.txt"):
        (old / name).write_text("old")
    with pytest.raises(UserError):
        with fileio.outputs_in(old):
            fileio.save_text(old / "one.txt", "new")
            raise WriteError("disk full")
    assert [(old / n).read_text() for n in ("one.txt", "two.txt")] == ["old", "old"]
    (old / "two.txt").unlink()
    (old / "two.txt").symlink_to(tmp_path / "elsewhere.txt")
    with pytest.raises(UserError, match="is a symbolic link"):
        with fileio.outputs_in(old):
            fileio.save_text(old / "one.txt", "new")
            fileio.save_text(old / "two.txt", "new")
    assert (old / "one.txt").read_text() == "old" and not (tmp_path / "elsewhere.txt").exists()
    with fileio.outputs_in(old):
        fileio.save_text(old / "one.txt", "new")
        assert (old / "one.txt").read_text() == "old"  # staged until the block ends
        assert fileio.written(old / "one.txt").read_text() == "new"
    assert (old / "one.txt").read_text() == "new"


def test_evaluate_and_compare_write_all_their_files_or_none(tmp_path, monkeypatch, tiny_data):
    from throwing import compare as compare_mod
    from throwing.errors import WriteError
    from training import evaluation

    def full(*a, **k):
        raise WriteError("cannot write the figure: No space left on device")

    monkeypatch.setattr(evaluation, "plot_accuracy", full)
    with pytest.raises(UserError, match="No space left"):
        evaluation.evaluate("flow", n=20, out_dir=tmp_path / "ev")
    assert not (tmp_path / "ev").exists()
    (tmp_path / "ev2").mkdir()
    (tmp_path / "ev2" / "evaluation.json").write_text("old")
    with pytest.raises(UserError, match="No space left"):
        evaluation.evaluate("flow", n=20, out_dir=tmp_path / "ev2")
    assert (tmp_path / "ev2" / "evaluation.json").read_text() == "old"
    monkeypatch.setattr(compare_mod, "plot", full)
    assert "No space left" in bad_cli(["compare", "--data", tiny_data, "--n", 5, "--out-dir", tmp_path / "c", "--quiet"])
    assert not (tmp_path / "c").exists()


def test_the_suite_writes_nothing_through_a_link(tmp_path, tiny_data):
    """A suite figure linked to a file elsewhere was replaced by a PNG; OUT_DIR/runs linked to a folder
    elsewhere received the run files."""
    victim = tmp_path / "v.txt"
    victim.write_text("keep")
    (tmp_path / "figs").mkdir()
    (tmp_path / "figs" / "ecdf.png").symlink_to(victim)
    suite = ["suite", "--cells", "l1@1.00", "--methods", "action-centre", "--seeds", 1, "--budget", 64, "--data",
             tiny_data, "--workers", 1, "--quiet", "--no-verify"]
    assert "is a symbolic link" in bad_cli([*suite, "--out-dir", tmp_path / "s", "--report", tmp_path / "S.md",
                                            "--figures", "figs"])
    assert victim.read_text() == "keep"
    (tmp_path / "s2").mkdir()
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "s2" / "runs").symlink_to(tmp_path / "elsewhere")
    assert "is a symbolic link" in bad_cli([*suite, "--out-dir", tmp_path / "s2"])
    assert list((tmp_path / "elsewhere").iterdir()) == []


def test_train_never_writes_through_a_linked_tb_folder(tmp_path, tiny_data):
    """`train --out RUN` with RUN/tb a link wrote its TensorBoard files into the folder it named."""
    (tmp_path / "run").mkdir()
    (tmp_path / "else").mkdir()
    (tmp_path / "run" / "tb").symlink_to(tmp_path / "else")
    assert "its tb is a symbolic link" in bad_cli(["train", "--data", tiny_data, "--out", tmp_path / "run",
                                                   "--config", "flow-quick", "--max-steps", 1, "--quiet"])
    assert list((tmp_path / "else").iterdir()) == []
