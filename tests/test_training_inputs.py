"""What the training commands read and where they write: `ablation` never writes onto its inputs
and refuses a damaged ablation.json before any training, and an interrupted one says how to
resume it; `report --figures` stays inside the report's folder; `losses` reads only regular,
bounded, real event files and a well-formed losses.csv (one line otherwise, no figure);
`train --out/--logdir` under a file says it is not a directory."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import struct
import subprocess

import numpy as np
import pytest

from throwing import fileio
from throwing.errors import Interrupted

from conftest import bad_cli, main_cli, run_cli


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    from training.dataset import DataConfig, generate

    path = tmp_path_factory.mktemp("data") / "d.npz"
    generate(DataConfig(size=400, seed=5), path, workers=1, progress=False)
    return path


# ---------------------------------------------------------------- ablation: outputs against inputs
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


def test_ablation_refuses_a_damaged_results_file_before_any_training(tmp_path, data):
    """A tampered ablation.json gave AttributeError / KeyError after training had run: now one line
    naming the problem before anything is trained (never silently rebuilt: it holds the rows of the
    variants not asked for this time)."""
    out = tmp_path / "abl"
    out.mkdir()
    good = {"config": "abl-x", "changes": {}, "mean_error_pct": 3.0, "valid_pct": 90.0, "drop_pct": 1.0,
            "train_seconds": 2.0, "valid_error_pct": None, "landing_std_cm_fixed_target": 1.0, "min_ratio": 0.5,
            "recall": 0.7, "cells_covered": 3, "cells_with_data": 4}
    damaged = {
        "a list": [1, 2],
        "a row that is a number": {"abl-x": 3},
        "a missing field": {"abl-x": {k: v for k, v in good.items() if k != "mean_error_pct"}},
        "a number as text": {"abl-x": {**good, "valid_pct": "90"}},
        "changes that are a list": {"abl-x": {**good, "changes": ["x"]}},
        "a row under another name": {"abl-y": good},
        "a bool for a number": {"abl-x": {**good, "drop_pct": True}},
    }
    for why, content in damaged.items():
        (out / "ablation.json").write_text(json.dumps(content))
        err = bad_cli(["ablation", "--data", data, "--heldout", data, "--out-dir", out, "--variants", "abl-base",
                       "--max-steps", "1", "--quiet"])
        assert "ablation.json is damaged" in err, (why, err)
        assert not (out / "abl-base").exists(), why  # refused before any training
    (out / "ablation.json").write_text("{not json")
    assert "not valid JSON" in bad_cli(["ablation", "--data", data, "--heldout", data, "--out-dir", out,
                                        "--variants", "abl-base", "--quiet"])
    from training import ablation

    assert ablation.check_results({"abl-x": good}, "p") == {"abl-x": good}


def test_an_interrupted_ablation_says_to_rerun_the_ablation(tmp_path, data, monkeypatch):
    """An interrupted `ablation` said to resume with `throwing train --resume` (and named --out);
    rerunning the same `ablation` command is what resumes it."""
    from training import ablation, cgan, runs

    tiny = dataclasses.replace(cgan.CONFIGS["quick-paper"], name="abl-base", hidden=16, depth=2, batch_size=64,
                               epochs=1.0, checkpoint_every=1e9)
    monkeypatch.setitem(cgan.CONFIGS, "abl-base", tiny)
    real_ok = runs.losses_ok
    calls = []

    def interrupt_once(values, threshold):  # Ctrl-C arrives during the first step
        if not calls:
            os.kill(os.getpid(), signal.SIGINT)
        calls.append(1)
        return real_ok(values, threshold)

    monkeypatch.setattr(runs, "losses_ok", interrupt_once)
    out = tmp_path / "abl"
    with pytest.raises(Interrupted) as e:
        ablation.run(["abl-base"], data, data, out, n_eval=50, n_coverage=40, progress=False)
    msg = str(e.value)
    assert "throwing ablation" in msg and f"--out-dir {out}" in msg and "train --resume" not in msg, msg
    assert (out / "abl-base" / "state.pt").exists()
    monkeypatch.setattr(runs, "losses_ok", real_ok)
    results = ablation.run(["abl-base"], data, data, out, n_eval=50, n_coverage=40, progress=False)
    assert results["abl-base"]["steps"] == tiny.total_steps(400)  # the rerun resumed and finished it


# ---------------------------------------------------------------- report --figures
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


# ---------------------------------------------------------------- losses
FIELDS = ("step", "epoch", "loss_d", "loss_g", "wasserstein", "seconds")


def _tb_available():
    from training import runs

    return runs.tensorboard_available()


needs_tb = pytest.mark.skipif(not _tb_available(), reason="the optional package tensorboard is not installed")


def _fake_run(folder, tb=True, steps=(10, 20, 30)):
    """A run folder `losses` reads: a generator.pt (only its presence is checked), losses.csv and,
    with `tb`, TensorBoard event files written by the run's own logger."""
    from training import runs

    folder.mkdir()
    (folder / "generator.pt").write_bytes(b"")
    rows = [(s, s / 10, 0.5, -0.2, 0.1, float(s)) for s in steps]
    runs.write_csv(folder / "losses.csv", rows, FIELDS)
    if tb:
        log = runs.TrainLog(folder, FIELDS)
        for r in rows:
            log.row(r)
        log.close()
    return folder


@needs_tb
def test_losses_reads_only_regular_event_files(tmp_path):
    """A FIFO among a run's event files hung `throwing losses` (a subprocess: a hang fails the test
    on its timeout instead of hanging it)."""
    run = _fake_run(tmp_path / "run")
    os.mkfifo(run / "tb" / "events.out.tfevents.0.fifo")
    out = tmp_path / "l.png"
    try:
        r = run_cli("losses", "--run", run, "--out", out, timeout=120)
    except subprocess.TimeoutExpired:
        pytest.fail("throwing losses hung on a FIFO among the event files")
    assert r.returncode == 2 and "is not a regular file" in r.stderr and r.stderr.strip().count("\n") == 0, r.stderr
    assert not out.exists()


@needs_tb
def test_losses_on_damaged_event_files_is_one_line_and_draws_nothing(tmp_path):
    """A random or truncated event file exited 0 with an empty figure."""
    run = _fake_run(tmp_path / "run")
    out = tmp_path / "l.png"
    main_cli("losses", "--run", run, "--out", out, check=0)  # the real files draw
    assert out.stat().st_size > 1000
    out.unlink()
    (event,) = (run / "tb").iterdir()
    good = event.read_bytes()
    event.write_bytes(np.random.default_rng(0).bytes(5000))
    assert "is not a TensorBoard event file" in bad_cli(["losses", "--run", run, "--out", out], leftover=out)
    first = 12 + struct.unpack("<Q", good[:8])[0] + 4  # a record: length, its CRC, data, its CRC
    event.write_bytes(good[:first + 5])  # the first record (the file version) and part of the next
    assert "hold no scalars" in bad_cli(["losses", "--run", run, "--out", out], leftover=out)
    event.write_bytes(b"")
    assert "hold no scalars" in bad_cli(["losses", "--run", run, "--out", out], leftover=out)
    event.write_bytes(good[:-3])  # a writer killed in its last record: the complete ones are drawn
    main_cli("losses", "--run", run, "--out", out, check=0)


@needs_tb
def test_losses_on_a_malformed_losses_csv_is_one_line(tmp_path):
    """`losses` on a run without event files converts its losses.csv; a malformed one gave ValueError."""
    run = _fake_run(tmp_path / "run", tb=False)
    out = tmp_path / "l.png"
    main_cli("losses", "--run", run, "--out", out, check=0)
    out.unlink()
    for text, why in (("step,loss_d\n10,abc\n", "not a number"), ("step,loss_d\n10\n", "has 1 values"),
                      ("step,loss_d\n10,inf\n", "not finite"), ("step,loss_d\n-10,1\n", "whole number"),
                      ("loss_d\n1\n", "'step' first"), ("", "empty"), ("step,loss_d\n10.5,1\n", "whole number")):
        (run / "losses.csv").write_text(text)
        err = bad_cli(["losses", "--run", run, "--out", out], leftover=out)
        assert why in err, (text, err)
    (run / "losses.csv").write_bytes(b"\xff\xfe\x00garbage")
    assert "not a CSV file" in bad_cli(["losses", "--run", run, "--out", out], leftover=out)
    (run / "losses.csv").write_text("step,loss_d\n1,0.5\n2,0.4\n")  # fewer than TB_EVERY steps
    assert "no row at a multiple of 10 steps" in bad_cli(["losses", "--run", run, "--out", out], leftover=out)
    (run / "losses.csv").unlink()
    os.mkfifo(run / "losses.csv")
    try:
        r = run_cli("losses", "--run", run, "--out", out, timeout=120)
    except subprocess.TimeoutExpired:
        pytest.fail("throwing losses hung on a losses.csv that is a FIFO")
    assert r.returncode == 2 and r.stderr.strip().count("\n") == 0, r.stderr


@needs_tb
def test_losses_figure_never_replaces_what_it_reads(tmp_path):
    run = _fake_run(tmp_path / "run")
    (event,) = (run / "tb").iterdir()
    link = tmp_path / "l.png"
    link.symlink_to(event)
    assert "is also an input" in bad_cli(["losses", "--run", run, "--out", link])


# ---------------------------------------------------------------- train --out / --logdir under a file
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
