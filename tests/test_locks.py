"""Locks, resume and interrupted jobs: one run per output (an flock file beside it, never somebody's
file, a symlink or a FIFO), work kept through Ctrl-C (while finishing, while saving, in an
ablation, which then says how to resume), and resume files that are damaged or tampered with
(`data`'s partial file, a training state, a suite's run files): reported in one line, or run again."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from conftest import bad_cli, data_config, tiny_suite
from throwing import fileio
from throwing.errors import Interrupted, UserError


# ---------------------------------------------------------------- one run per output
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
        err = bad_cli(["data", "--size", "48", "--bins", "2", "--workers", "1", "--out", out])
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


def test_lock_file_symlink_and_fifo_are_refused(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    out = tmp_path / "d.npz"
    os.symlink(victim, tmp_path / "d.npz.lock")
    assert "symlink" in bad_cli(["data", "--size", 50, "--quiet", "--out", out])
    assert victim.read_text() == "precious\n" and not out.exists()
    os.unlink(tmp_path / "d.npz.lock")
    os.mkfifo(tmp_path / "d.npz.lock")
    assert "not a regular file" in bad_cli(["data", "--size", 50, "--quiet", "--out", out])
    assert (tmp_path / "d.npz.lock").exists() and not out.exists()


def test_a_lock_path_that_is_somebodys_file_is_refused_not_truncated(tmp_path, tiny_data):
    import shutil

    shutil.copy(tiny_data, tmp_path / "run2.lock")  # a dataset that happens to be named like the lock
    assert "not a lock file" in bad_cli(["train", "--data", tmp_path / "run2.lock", "--out", tmp_path / "run2",
                                         "--config", "quick", "--max-steps", 1])
    assert (tmp_path / "run2.lock").read_bytes() == tiny_data.read_bytes()
    shutil.copy(tiny_data, tmp_path / "d3.npz")
    os.link(tmp_path / "d3.npz", tmp_path / "run3.lock")  # a hard link to an input
    assert "not a lock file" in bad_cli(["train", "--data", tmp_path / "d3.npz", "--out", tmp_path / "run3",
                                         "--config", "quick", "--max-steps", 1])
    assert (tmp_path / "d3.npz").read_bytes() == tiny_data.read_bytes()


def test_a_second_suite_on_one_out_dir_is_refused(tmp_path):
    from throwing import fileio

    out = tmp_path / "suite"
    with fileio.output_lock(out):
        err = bad_cli(["suite", "--cells", "l1@1.00", "--methods", "action-centre", "--seeds", 1, "--budget", 64,
                       "--out-dir", out, "--no-verify", "--quiet"])
    assert "another run" in err


# ---------------------------------------------------------------- interrupted work is kept
def test_interrupt_while_finishing_keeps_the_work(tmp_path, monkeypatch):
    from throwing.errors import Interrupted
    from training import dataset

    ref = tmp_path / "ref.npz"
    dataset.generate(data_config(), ref, workers=1, progress=False)
    out = tmp_path / "d.npz"
    real = dataset.situation_shares

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(dataset, "situation_shares", interrupted)
    with pytest.raises(Interrupted):
        dataset.generate(data_config(), out, workers=1, progress=False)
    partial = out.with_name(out.name + ".partial.npz")
    assert partial.exists() and not out.exists()
    monkeypatch.setattr(dataset, "situation_shares", real)
    calls = []
    monkeypatch.setattr(dataset, "screen_chunk", lambda a: calls.append(a) or pytest.fail("re-screened"))
    dataset.generate(data_config(), out, workers=1, progress=False)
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
        dataset.generate(data_config(size=100_000, n_bins=2), out, workers=1, progress=False)
    monkeypatch.setattr(np, "savez", real_save)
    d = fileio.load_npz(out.with_name(out.name + ".partial.npz"))
    assert d["meta"]["next_chunk"] == 1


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


# ---------------------------------------------------------------- damaged or tampered resume files
@pytest.mark.parametrize("tamper", ["no_seen", "no_next_chunk", "short_weights", "bad_count", "meta_list"])
def test_tampered_resume_file_is_reported(tmp_path, tamper):
    from training import dataset

    out = tmp_path / "d.npz"
    partial = out.with_name(out.name + ".partial.npz")
    state = dataset._State(data_config(), dataset.DEFAULT_SPEC)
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
        dataset.generate(data_config(), out, workers=1, progress=False)
    assert "delete" in str(e.value) or "JSON object" in str(e.value)


@pytest.mark.parametrize("tamper", ["missing-G", "step-negative", "step-string", "step-huge", "rows-bad",
                                    "weights-shape", "noise-bad", "G-list"])
def test_tampered_training_state_is_one_line_on_resume(tmp_path, tamper):
    import dataclasses

    import torch

    from throwing.errors import UserError
    from training import cgan
    from training.dataset import DataConfig, generate as make_dataset

    data = tmp_path / "d.npz"
    make_dataset(DataConfig(size=200, seed=2), data, workers=1, progress=False)
    cfg = dataclasses.replace(cgan.CONFIGS["quick-paper"], name="t", hidden=8, depth=1, batch_size=32, epochs=4.0,
                              checkpoint_every=1e9)
    out = tmp_path / "run"
    cgan.train(data, out, cfg, progress=False, max_steps=2, evaluate_after=False)
    st = torch.load(out / "state.pt", weights_only=True)
    if tamper == "missing-G":
        del st["G"]
    elif tamper == "step-negative":
        st["step"] = -3
    elif tamper == "step-string":
        st["step"] = "2"
    elif tamper == "step-huge":
        st["step"] = 10**15
    elif tamper == "rows-bad":
        st["rows"] = [[1, 2]]
    elif tamper == "weights-shape":
        st["G"]["net.0.weight"] = torch.zeros(3, 3)
    elif tamper == "noise-bad":
        st["noise"] = torch.zeros(3)
    elif tamper == "G-list":
        st["G"] = [1, 2, 3]
    torch.save(st, out / "state.pt")
    with pytest.raises(UserError, match="damaged or not this run's") as e:
        cgan.train(data, out, cfg, resume=True, progress=False, evaluate_after=False)
    assert "\n" not in str(e.value)


def test_suite_run_files_that_are_fifos_or_tampered_are_run_again(tmp_path, tiny_data):
    import json

    out = tmp_path / "s"
    run = out / "runs" / "action-centre" / "l1@1.00" / "0.json"
    run.parent.mkdir(parents=True)
    os.mkfifo(run)
    r = tiny_suite(out, tiny_data)  # hung before: it opened the FIFO to read it
    assert r.returncode == 2 and "not a regular file" in r.stderr and r.stderr.strip().count("\n") == 0
    os.unlink(run)
    r = tiny_suite(out, tiny_data)
    assert r.returncode == 0, r.stderr
    good = json.loads(run.read_text()) if run.is_file() else None
    assert good is not None and good["evaluations"] == 64
    run.write_text(json.dumps({**good, "solved": "yes", "evaluations": -5}))
    r = tiny_suite(out, tiny_data)
    assert r.returncode == 0, r.stderr
    again = json.loads(run.read_text())
    assert again["evaluations"] == 64 and isinstance(again["solved"], bool)


def test_tampered_suite_run_files_of_every_field_are_run_again():
    from search import suite

    task = {"key": "k", "budget": 64}
    good = {"format": suite.RUN_FORMAT, "key": "k", "method": "m", "cell": "c", "seed": 0, "backend": "analytic",
            "budget": 64, "solved": True, "evaluations": 64, "updates": 1, "restarts": 0, "stop_reason": "solved",
            "objective": 0.0, "landing_x": 1.0, "valid": True, "motion": [0.0] * 33, "seconds": 0.5}
    assert suite._run_file_ok(good, task)
    nan = float("nan")
    for change in ({"seconds": True}, {"seconds": -5}, {"seconds": nan}, {"evaluations": True},
                   {"motion": [nan] * 33}, {"objective": "0"}, {"landing_x": [1]}, {"valid": 1}, {"updates": -1},
                   {"stop_reason": 3}, {"valid": False}, {"landing_x": None}):
        assert not suite._run_file_ok({**good, **change}, task), change
    for gone in ("landing_x", "objective", "valid", "seconds"):
        assert not suite._run_file_ok({k: v for k, v in good.items() if k != gone}, task), gone
