"""Inputs of the command line, each refused before any work as `conftest.bad_cli` checks (exit
status 2, one line naming the flag, the key or the file, no traceback): bad values and flags, the
environment (variables, streams, a display), files (npz headers and members, datasets, checkpoints
and other pickles, report inputs, ablation results, TensorBoard event files and losses.csv, FIFOs
and devices where a file is read, sizes checked before anything is allocated) and rooms (situations
and their TOML)."""

from __future__ import annotations

import json
import os
import struct
import subprocess
import sys
import zipfile

import numpy as np
import pytest

from conftest import EXTREME_MOTION, bad_cli, dataset_file, fake_run, main_cli, random_motions, run_cli, save_motions, \
    tensorboard_available
from throwing import situation as S
from throwing.errors import SEED_MAX, UserError

needs_tb = pytest.mark.skipif(not tensorboard_available(), reason="the optional package tensorboard is not installed")


# ---------------------------------------------------------------- bad values and flags
def test_workers_must_be_positive(tmp_path):
    assert "--workers" in bad_cli(["data", "--size", 48, "--workers", -1, "--out", tmp_path / "d.npz"])
    assert "--workers" in bad_cli(["data", "--size", 48, "--workers", 0, "--out", tmp_path / "d.npz"])


def test_nonsense_flags(tmp_path):
    src = save_motions(tmp_path / "m.npz")
    out = tmp_path / "r.png"
    assert "--behind-x-min" in bad_cli(["render", src, "--behind-x-min", "nan", "--out", out])
    assert "--floor-min-height" in bad_cli(["render", src, "--floor-min-height", "inf", "--out", out])
    assert "behind_x_min" in bad_cli(["render", src, "--behind-x-min", "0.5", "--front-x-max", "0.2", "--out", out])
    s = tmp_path / "s.npz"
    assert "--restarts" in bad_cli(["search", "--situation", "l1", "--target", 1.0, "--restarts", -1, "--out", s])
    assert "--target" in bad_cli(["search", "--situation", "l1", "--target", "nan", "--out", s])
    assert "--popsize" in bad_cli(["search", "--situation", "l1", "--target", 1.0, "--popsize", 1, "--out", s])
    assert "--n" in bad_cli(["evaluate", "--n", 0])
    assert "--refine-steps" in bad_cli(["evaluate", "--n", 10, "--refine-steps", -1])
    assert not out.exists() and not s.exists()


def test_seeds_and_epochs_bounded(tmp_path):
    data = dataset_file(tmp_path / "d.npz", size=256)  # one batch of flow-quick: the old code got as far as RUN_DIR
    assert "--seed" in bad_cli(["search", "--situation", "l1", "--target", 1.0, "--seed", SEED_MAX + 1, "--out",
                                tmp_path / "s.npz"])
    for args in (["--seed", str(2**64)], ["--epochs", "nan"], ["--epochs", "inf"], ["--epochs", "1e300"],
                 ["--epochs", "-1"], ["--max-steps", "0"]):
        run = tmp_path / "run"
        bad_cli(["train", "--data", data, "--out", run, "--config", "flow-quick", *args])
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


def test_suite_refuses_seeds_past_the_bound_before_any_work_and_leaves_no_folder(tmp_path):
    from conftest import bad_cli

    out = tmp_path / "new" / "suite"
    err = bad_cli(["suite", "--seed", 4294967, "--seeds", 3, "--cells", "l1@1.00", "--methods", "action-centre",
                   "--out-dir", out, "--quiet"])
    assert "above the largest seed" in err and not (tmp_path / "new").exists()


def test_temperature_is_bounded_everywhere():
    """--temperature 1e300 used to overflow into NaN motions and numpy warnings: it is a number in (0, 10]."""
    from conftest import bad_cli
    from throwing.errors import UserError
    from training.generators import load_generator

    assert "must be <= 10" in bad_cli(["evaluate", "--checkpoint", "flow", "--temperature", "1e300", "--n", 5])
    assert "must be <= 10" in bad_cli(["search", "--situation", "l1", "--target", 1.0, "--checkpoint", "flow",
                                       "--temperature", "1e300"])
    with pytest.raises(UserError, match="temperature"):
        load_generator("flow", temperature=1e300)


def test_demo_out_dir_under_a_file_and_servo_on_analytic_are_one_line(tmp_path):
    from conftest import bad_cli

    f = tmp_path / "afile"
    f.write_text("x")
    assert "is not a directory" in bad_cli(["demo", "--out-dir", f / "x"])
    assert "applies to the mujoco backend" in bad_cli(["evaluate", "--robot", "servo", "--n", 5])
    m = tmp_path / "m.npz"
    from conftest import random_motions

    import numpy as np

    th, w = random_motions(3)
    np.savez(m, theta_init=th, weights=w)
    assert "applies to the mujoco backend" in bad_cli(["simulate", m, "--robot", "servo", "--out", tmp_path / "r.npz"],
                                                      leftover=tmp_path / "r.npz")


def test_suite_generators_sharing_a_folder_name_are_refused(tmp_path):
    import shutil

    from conftest import bad_cli
    from training.generators import SHIPPED

    for sub in ("a", "b"):
        shutil.copytree(SHIPPED["cgan"], tmp_path / sub / "run")
    err = bad_cli(["suite", "--generators", tmp_path / "a" / "run", tmp_path / "b" / "run", "--list"])
    assert "both give the method name 'run'" in err


def test_paths_and_keys_the_system_or_the_parser_cannot_take_are_one_line(tmp_path, tiny_data):
    esc = tmp_path / "esc.toml"
    esc.write_text('name = "x"\n' + ".".join(['"\\""'] * 200) + " = 1\n")
    assert "nested more than" in bad_cli(["search", "--situation", esc, "--target", 1.0])
    assert "too long" in bad_cli(["simulate", tmp_path / ("b" * 300 + ".npz"), "--out", tmp_path / "s.npz"])
    assert "too long" in bad_cli(["train", "--data", tiny_data, "--out", tmp_path / ("b" * 300), "--config", "quick"])
    (tmp_path / "rtb").mkdir()
    (tmp_path / "rtb" / "tb").write_text("")
    assert "not a directory" in bad_cli(["train", "--data", tiny_data, "--out", tmp_path / "rtb", "--config", "quick",
                                         "--max-steps", 1])
    assert sorted(p.name for p in (tmp_path / "rtb").iterdir()) == ["tb"]
    assert "\\n" in bad_cli(["simulate", tmp_path / "no\nsuch.npz", "--out", tmp_path / "x.npz"])  # one line
    S.from_dict({"name": "x", "landing_tolerance": 0.3}, where="t")  # the bound itself is allowed
    r = bad_cli(["suite", "--methods", "action-centre", "--cells", "plain@0.82", "--seeds", 1, "--budget", 64,
                 "--out-dir", tmp_path / "sD", "--data", tmp_path / "none.npz", "--no-verify"])
    assert "does not exist" in r and not (tmp_path / "sD").exists()


# ---------------------------------------------------------------- the environment
@pytest.mark.parametrize("var, value", [("THROWING_THREADS", "abc"), ("THROWING_THREADS", ""),
                                        ("THROWING_THREADS", "1.5"), ("THROWING_THREADS", "-1"),
                                        ("THROWING_THREADS", "100000"), ("THROWING_MEMORY_LIMIT", "1e400"),
                                        ("THROWING_MEMORY_LIMIT", "inf"), ("THROWING_MEMORY_LIMIT", "-1"),
                                        ("MUJOCO_GL", "garbage"), ("MUJOCO_GL", "OSMESA"),
                                        ("THROWING_THREADS", "1_0"), ("THROWING_THREADS", "\u0661\u0662")])
def test_bad_environment_variables_are_one_line_errors(monkeypatch, capsys, var, value):
    from app import cli

    monkeypatch.setenv(var, value)
    assert cli.main(["config"]) == 2
    err = capsys.readouterr().err
    assert var in err and err.strip().count("\n") == 0


@pytest.mark.parametrize("address, needle", [("garbage", "must be HOST:PORT"), ("garbage:1", "nothing answers"),
                                             ("127.0.0.1:1", "nothing answers"), ("ray://127.0.0.1:1", "nothing answers")])
def test_bad_ray_address_is_one_line_in_seconds(tmp_path, monkeypatch, address, needle):
    pytest.importorskip("ray")
    from conftest import bad_cli

    monkeypatch.setenv("RAY_ADDRESS", address)
    err = bad_cli(["suite", "--executor", "ray", "--seeds", 1, "--cells", "l1@1.00", "--methods", "action-centre",
                   "--out-dir", tmp_path / "o", "--quiet"])
    assert needle in err


def test_odd_environment_and_output_streams_are_one_line(tmp_path):
    """MUJOCO_GL in upper case (dm_control then failed with a traceback); stdout closed (`>&-`) or
    full (`> /dev/full`); a path longer than PATH_MAX; --inputs that is not a folder."""
    from conftest import random_motions, run_cli

    import numpy as np

    th, w = random_motions(2)
    np.savez(tmp_path / "m.npz", theta_init=th, weights=w)
    r = run_cli("simulate", tmp_path / "m.npz", "--backend", "mujoco", "--out", tmp_path / "s.npz",
                env={"MUJOCO_GL": "OSMESA"})
    assert r.returncode == 2 and "lower case" in r.stderr and r.stderr.strip().count("\n") == 0, r.stderr
    proc = subprocess.run(f"{sys.executable} -m throwing simulate {tmp_path / 'm.npz'} --out "
                          f"{tmp_path / 's1.npz'} --json >&-", shell=True, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0 and "Traceback" not in proc.stderr, proc.stderr
    if os.path.exists("/dev/full"):
        proc = subprocess.run(f"{sys.executable} -m throwing simulate {tmp_path / 'm.npz'} --out "
                              f"{tmp_path / 's2.npz'} --json > /dev/full", shell=True, capture_output=True,
                              text=True, timeout=120)
        assert proc.returncode == 2 and "cannot write its output" in proc.stderr, proc.stderr
        assert proc.stderr.strip().count("\n") == 0
    long = tmp_path.joinpath(*["d" * 140] * 30) / "x.npz"
    assert "too long" in bad_cli(["simulate", tmp_path / "m.npz", "--out", long])
    assert "is not a folder" in bad_cli(["report", "--inputs", tmp_path / "m.npz", "--out", tmp_path / "r.md"])
    assert not (tmp_path / "r.md").exists()


def test_an_unusable_display_or_gl_is_one_line_without_glfw_noise(tmp_path):
    """`view` with a display that cannot be opened, and `render` under MUJOCO_GL=glfw without one:
    exit 2, one line, no GLFW warnings, no MUJOCO_LOG.TXT left in the working folder."""
    from conftest import random_motions, run_cli

    import numpy as np

    th, w = random_motions(2)
    np.savez(tmp_path / "m.npz", theta_init=th, weights=w)
    r = run_cli("view", "m.npz", env={"DISPLAY": ":97", "WAYLAND_DISPLAY": ""}, cwd=tmp_path)
    assert r.returncode == 2 and "cannot be opened" in r.stderr and "throwing render" in r.stderr, r.stderr
    assert r.stderr.strip().count("\n") == 0 and "GLFW" not in r.stderr.split("(")[0], r.stderr
    r = run_cli("render", "m.npz", "--out", "r.png", env={"MUJOCO_GL": "glfw", "DISPLAY": ""}, cwd=tmp_path)
    assert r.returncode == 2 and "off-screen rendering is not available" in r.stderr, r.stderr
    assert r.stderr.strip().count("\n") == 0 and "GLFWError" not in r.stderr, r.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.npz"]


# ---------------------------------------------------------------- files: npz, datasets, FIFOs, sizes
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
    err = bad_cli(["simulate", src, "--out", tmp_path / "r.npz"])
    assert "theta_init" in err and "TiB" in err


def test_npy_named_npz_and_odd_members(tmp_path):
    src = tmp_path / "m.npz"
    np.save(tmp_path / "m.npy", np.zeros((3, 3)))
    (tmp_path / "m.npy").rename(src)
    assert "not an .npz" in bad_cli(["simulate", src, "--out", tmp_path / "r.npz"])
    obj = tmp_path / "obj.npz"
    np.savez(obj, theta_init=np.array([{"a": 1}], dtype=object), weights=np.zeros((1, 3, 10)))
    assert "theta_init" in bad_cli(["simulate", obj, "--out", tmp_path / "r.npz"])


def test_sizes_are_checked_before_allocating(tmp_path):
    src = save_motions(tmp_path / "m.npz", n=2000)
    small_memory = {"THROWING_MEMORY_LIMIT": str(50 * 2**20)}
    err = bad_cli(["simulate", src, "--trajectories", "--out", tmp_path / "r.npz"], env=small_memory)
    assert "memory" in err and "MiB" in err
    assert not (tmp_path / "r.npz").exists()
    assert "memory" in bad_cli(["search", "--situation", "l1", "--target", 1.0, "--popsize", 2_000_000, "--out",
                                tmp_path / "s.npz"], env=small_memory)
    assert "memory" in bad_cli(["generate", "--n", 100_000_000, "--target", 1.0, "--out", tmp_path / "g.npz"],
                                env=small_memory)
    assert "--size" in bad_cli(["data", "--size", 10**30, "--out", tmp_path / "d.npz"])
    assert "memory" in bad_cli(["data", "--size", 10**9, "--out", tmp_path / "d.npz"], env=small_memory)


def test_render_bad_file_contents(tmp_path):
    th, w = random_motions(3)
    out = tmp_path / "r.png"
    for name, extra in [("t1", {"target": np.ones(2)}), ("t2", {"target": np.array(["a", "b", "c"])})]:
        src = tmp_path / f"{name}.npz"
        np.savez(src, theta_init=th, weights=w, **extra)
        assert "target" in bad_cli(["render", src, "--out", out])
    src = tmp_path / "lx.npz"
    np.savez(src, theta_init=th, weights=w, landing_x=np.array(["a", "b", "c"]))
    assert "landing_x" in bad_cli(["render", src, "--near", 1.0, "--out", out])
    src = tmp_path / "meta.npz"
    np.savez(src, theta_init=th, weights=w, meta=np.array(json.dumps({"situation": {"behind_x_min": "x"}})))
    assert "behind_x_min" in bad_cli(["render", src, "--out", out])
    src = tmp_path / "meta2.npz"
    np.savez(src, theta_init=th, weights=w, meta=np.array(json.dumps({"situation": "wall"})))
    assert "situation" in bad_cli(["render", src, "--out", out])
    assert "--near" in bad_cli(["render", src, "--near", "nan", "--out", out])
    assert "--near" in bad_cli(["render", src, "--near", "inf", "--out", out])
    assert not out.exists()


def test_dataset_with_bad_contents(tmp_path):
    from training import dataset

    p = dataset_file(tmp_path / "a.npz")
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


def test_a_zero_row_dataset_is_refused_by_every_reader(tmp_path, tiny_data):
    import numpy as np

    from throwing import fileio

    d = fileio.load_npz(tiny_data, "dataset")
    empty = tmp_path / "empty.npz"
    fileio.save_npz(empty, meta=d["meta"], theta_init=d["theta_init"][:0], weights=d["weights"][:0],
                    landing_x=d["landing_x"][:0], **{k: np.asarray(v)[:0] for k, v in d.items()
                                                      if k not in ("meta", "theta_init", "weights", "landing_x")
                                                      and np.ndim(v) and len(v) == len(d["theta_init"])})
    for args in (["train", "--data", empty, "--out", tmp_path / "run", "--max-steps", 1],
                 ["robot", "--data", empty, "--out-dir", tmp_path / "rb"],
                 ["suite", "--cells", "l1@1.00", "--methods", "dataset-cma", "--seeds", 1, "--data", empty,
                  "--out-dir", tmp_path / "s", "--no-verify", "--quiet"]):
        assert "holds no throws" in bad_cli([*args]), args


def test_fifos_devices_and_deep_keys_where_a_file_is_read_are_one_line(tmp_path):
    """A FIFO as a checkpoint, a training state or a situation; /dev/zero as a situation; a small TOML
    file with a key 20,000 levels deep (1.6 GB in tomllib): refused at once, in one line."""
    from throwing import fileio

    (tmp_path / "f").mkdir()
    os.mkfifo(tmp_path / "f" / "generator.pt")
    assert "not a regular file" in bad_cli(["generate", "--checkpoint", tmp_path / "f", "--n", 3, "--target", 1.0,
                                            "--out", tmp_path / "o.npz"])
    os.mkfifo(tmp_path / "state.pt")
    with pytest.raises(UserError, match="not a regular file"):
        fileio.load_torch(tmp_path / "state.pt", "training state")
    os.mkfifo(tmp_path / "ff.toml")
    deep = tmp_path / "k.toml"
    deep.write_text("a" + ".a" * 20000 + " = 1\n")
    for situation, words in ((tmp_path / "ff.toml", "not a regular file"), ("/dev/zero", "not a regular file"),
                             (deep, "nested more than")):
        assert words in bad_cli(["search", "--situation", situation, "--target", 1.0, "--max-updates", 1,
                                 "--popsize", 8])
    big = tmp_path / "big.toml"
    big.write_text("# " + "x" * (S.MAX_TOML_BYTES + 10) + "\n")
    with pytest.raises(UserError, match="more than a situation file can be"):
        S.load(big)
    with pytest.raises(UserError, match="landing_tolerance"):
        S.from_dict({"name": "x", "landing_tolerance": 1e29}, where="t")


def test_bounded_reads_allocate_what_the_file_holds(tmp_path):
    """A generator loads under a 3 GB address-space limit (the read used to reserve its 4 GiB bound)."""
    import resource

    def limit():
        resource.setrlimit(resource.RLIMIT_AS, (3 * 1024 ** 3, 3 * 1024 ** 3))

    proc = subprocess.run([sys.executable, "-m", "throwing", "generate", "--n", "3", "--target", "1.0", "--out",
                           str(tmp_path / "m.npz")], capture_output=True, text=True, timeout=180, preexec_fn=limit)
    assert proc.returncode == 0, proc.stderr


# ---------------------------------------------------------------- files: checkpoints and other pickles
def test_state_holding_a_list_is_refused(tmp_path):
    import torch
    from training import runs

    torch.save([1, 2, 3], tmp_path / "state.pt")
    with pytest.raises(UserError, match="not a training state"):
        runs.load_state(tmp_path / "state.pt")


@pytest.mark.parametrize("change, words", [
    (lambda o: o.pop("target_range"), "target_range"),
    (lambda o: o.__setitem__("target_range", [0.8]), "target_range"),
    (lambda o: o.__setitem__("target_range", [float("nan"), 1.4]), "target_range"),
    (lambda o: o.__setitem__("architecture", "big"), "architecture"),
    (lambda o: next(iter(o["state_dict"].values())).fill_(float("nan")), "NaN"),
])
def test_checkpoints_with_odd_fields_are_refused(tmp_path, change, words):
    import torch

    from training.generators import SHIPPED, load_generator

    obj = torch.load(SHIPPED["cgan"] / "generator.pt", map_location="cpu", weights_only=True)
    change(obj)
    (tmp_path / "ck").mkdir()
    torch.save(obj, tmp_path / "ck" / "generator.pt")
    with pytest.raises(UserError, match=words) as e:
        load_generator(tmp_path / "ck")
    assert "\n" not in str(e.value)


def test_a_checkpoint_whose_data_box_is_inside_out_is_refused(tmp_path):
    import torch

    from training.generators import SHIPPED

    obj = torch.load(SHIPPED["cgan"] / "generator.pt", weights_only=True)
    sd = dict(obj["state_dict"], hi=obj["state_dict"]["lo"] - 1)
    torch.save(dict(obj, state_dict=sd), tmp_path / "box.pt")
    assert "not a box" in bad_cli(["generate", "--checkpoint", tmp_path / "box.pt", "--n", 3, "--target", 1.0,
                                   "--out", tmp_path / "o.npz"])


def test_checkpoint_sizes_and_copies_are_checked_before_building(tmp_path):
    import shutil

    import torch

    from training.generators import SHIPPED

    obj = torch.load(SHIPPED["cgan"] / "generator.pt", weights_only=True)
    torch.save(dict(obj, architecture=dict(obj["architecture"], depth=10 ** 6)), tmp_path / "deep.pt")
    assert "architecture 'depth'" in bad_cli(["generate", "--checkpoint", tmp_path / "deep.pt", "--n", 3, "--target",
                                              1.0, "--out", tmp_path / "o.npz"])
    torch.save(dict(obj, architecture=dict(obj["architecture"], hidden=8000)), tmp_path / "wide.pt")
    assert "implies about" in bad_cli(["generate", "--checkpoint", tmp_path / "wide.pt", "--n", 3, "--target", 1.0,
                                       "--out", tmp_path / "o.npz"])
    sd = dict(obj["state_dict"], target_range=torch.tensor([1.4, 0.8]))
    torch.save(dict(obj, state_dict=sd), tmp_path / "range.pt")
    assert "target_range differs" in bad_cli(["generate", "--checkpoint", tmp_path / "range.pt", "--n", 3, "--target",
                                              1.0, "--out", tmp_path / "o.npz"])
    shutil.copytree(SHIPPED["flow-surrogate"], tmp_path / "fs")
    os.unlink(tmp_path / "fs" / "base.pt")
    os.mkfifo(tmp_path / "fs" / "base.pt")
    assert "not a regular file" in bad_cli(["generate", "--checkpoint", tmp_path / "fs", "--n", 3, "--target", 1.0,
                                            "--out", tmp_path / "o.npz"])


# ---------------------------------------------------------------- files: report inputs, ablation results, losses
def test_report_input_that_is_a_fifo_is_refused(tmp_path):
    inputs = tmp_path / "in"
    inputs.mkdir()
    os.mkfifo(inputs / "bench.json")
    assert "not a regular file" in bad_cli(["report", "--inputs", inputs, "--out", tmp_path / "R.md"])


@pytest.mark.parametrize("content", ["[1, 2, 3]", '{"rows": "none"}', '{"mean_error_pct": "high"}', "42"])
def test_report_inputs_of_the_wrong_shape_are_one_line(tmp_path, content):
    from conftest import bad_cli

    inputs = tmp_path / "in"
    inputs.mkdir()
    for name in ("bench.json", "evaluation.json"):
        (inputs / name).write_text(content)
    out = tmp_path / "R.md"
    err = bad_cli(["report", "--inputs", inputs, "--out", out, "--data", tmp_path / "none.npz"], leftover=out)
    assert "report input" in err or "does not have the shape" in err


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


@needs_tb
def test_losses_reads_only_regular_event_files(tmp_path):
    """A FIFO among a run's event files hung `throwing losses` (a subprocess: a hang fails the test
    on its timeout instead of hanging it)."""
    run = fake_run(tmp_path / "run")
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
    run = fake_run(tmp_path / "run")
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
    run = fake_run(tmp_path / "run", tb=False)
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


# ---------------------------------------------------------------- rooms: situations and their TOML
@pytest.mark.parametrize("d,message", [
    ({"joint_angle_weight": -1.0}, "joint_angle_weight"),
    ({"behind_x_min": 0.5, "front_x_max": 0.2}, "behind_x_min"),
    ({"floor_min_height": 5.0}, "floor_min_height"),
    ({"velocity_max": [1e-300, 1e-300, 1e-300]}, "velocity_max"),
    ({"behind_x_min": 2.0}, "behind_x_min"),
    ({"landing_tolerance": float("inf")}, "landing_tolerance"),
    ({"floor_min_height": 0.93, "ceiling_z": 0.9301}, "leaves less than"),  # thinner than the held ball
    ({"floor_min_height": 0.93, "ceiling_z": 0.935}, "leaves less than"),
])
def test_impossible_or_nonsense_situations(d, message):
    from throwing import situation

    with pytest.raises(UserError, match=message):
        situation.from_dict(d)


def test_builtin_situations_still_load():
    from throwing import situation

    for name in situation.builtin_names() + situation.battery_names():
        situation.load(name)


@pytest.mark.parametrize("name", ["/abs/escaped", "../../../escaped", "a/b", "..", ".hidden", "x" * 65, ""])
def test_situation_names_are_path_safe(name):
    with pytest.raises(UserError, match="key 'name'"):
        S.from_dict({"name": name})


def test_a_file_name_with_odd_characters_gives_a_safe_name(tmp_path):
    f = tmp_path / "my room (v2).toml"
    f.write_text("ceiling_z = 1.5\n")
    assert S.load(f).name == "my_room__v2_"


@pytest.mark.parametrize("body, words", [
    ({"box": [{"x": [1.5, 1e20], "z": [0, 1]}]}, "outside the workspace"),
    ({"box": [{"x": [-1e300, -0.4], "z": [0, 1]}]}, "outside the workspace"),
    ({"ceiling_z": 1e308}, "outside the workspace"),
    ({"box": [{"x": [1.0, 1.1], "z": [0, 5e-324]}]}, "at least 1 mm"),
    ({"basket": {"x": [1.0, 1e9], "height": 0.1}}, "outside the workspace"),
    ({"floor_min_height": -1e30}, "outside the workspace"),
])
def test_absurd_rooms_are_refused(body, words, tmp_path):
    with pytest.raises(UserError, match=words):
        S.from_dict(body)
    toml = tmp_path / "r.toml"
    toml.write_text(S.to_toml(body))
    assert words.split()[0] in bad_cli(["search", "--situation", str(toml), "--target", "1.1", "--quiet"])


def test_a_solid_of_exactly_the_least_size_as_written_is_taken():
    """x = [1.5, 1.501] is 1 mm as written, and the schema's "at least 0.001 m", but 1.501 - 1.5 is
    0.000999999... in floating point: it was refused."""
    from throwing.situation import Basket, Box, from_dict

    assert Box(1.5, 1.501, 0.0, 1.0).x1 == 1.501
    assert Basket(1.0, 1.2, 0.001).height == 0.001
    assert from_dict({"box": [{"x": [1.5, 1.501], "z": [0.0, 0.301]}]}).box[0].z1 == 0.301
    with pytest.raises(ValueError, match="at least 1 mm"):
        Box(1.5, 1.5009, 0.0, 1.0)


@pytest.mark.parametrize("text", [
    "a" + ".a" * 16 + " = 1\n",
    "[" + ".".join(["t"] * 17) + "]\nx = 1\n",
    "[[" + " . ".join(["t"] * 17) + "]]\nx = 1\n",
    ".".join(['"q.\\"r"', "'l.i.t'", "bare"] * 6) + " = 1\n",
    "x = {" + ".".join(["k"] * 17) + " = 1}\n",
    "s = '''it's'''''\n" + ".".join(["k"] * 17) + " = 1\n",
])
def test_deep_keys_are_refused_before_tomllib(text):
    with pytest.raises(UserError, match="nested more than 16 levels"):
        S.parse_toml(text)
    assert S.key_depth_exceeded(text)


@pytest.mark.parametrize("text", [
    'description = "' + ".".join(["a"] * 40) + '"\n',
    "description = '" + " . ".join(["a"] * 40) + "'\n",
    'description = """\n' + ".".join(["a"] * 40) + '\n"""\n',
    "# " + ".".join(["a"] * 40) + "\nname = \"x\"\n",
    "".join(f"a{i}.b.c = 1\nx{i} = [1.5, 2.5, 3.5, 4.5]\n" for i in range(20)),
])
def test_dotted_values_and_comments_are_no_deep_keys(text):
    """Strings and comments are skipped: a dotted description is a value (the old pattern refused these)."""
    assert not S.key_depth_exceeded(text)
    S.parse_toml(text)


def test_the_key_depth_check_is_linear():
    """The old pattern took ~13 s on a 24,000-character bare run and grew with its square (minutes at
    200,000 characters, holding the GIL): these texts of 200,000 characters would not finish. No time is
    asserted; the test simply finishes. Within the file size, a 30,000-character description and comment parse."""
    for text in ("# " + "a" * 200_000, "a" * 200_000 + "= 1", 'description = "' + "a" * 200_000 + '"',
                 'description = "' + "a." * 100_000 + '"', "a." * 15 + "a" * 200_000 + " = 1", '"' * 200_000,
                 "'" * 200_000, '"\\' * 100_000, "x = '''" + "a." * 100_000):
        assert not S.key_depth_exceeded(text)
    assert S.key_depth_exceeded("a. " * 16 + "a" * 200_000 + " = 1")
    long = "a" * 30_000
    assert S.parse_toml(f'description = "{long}"\n# {long}\n')["description"] == long


@pytest.mark.parametrize("text", [
    "ceiling_z = " + "9" * 5000 + "\n",
    "targets = [" + "1" * 5000 + "]\n",
    "[[box]]\nx = [1, " + "7" * 5000 + "]\nz = [0, 1]\n",
])
def test_integers_python_cannot_convert_are_not_valid_toml(text, tmp_path):
    """tomllib raised a bare ValueError for more than 4,300 digits: the service answered 500, the command
    printed a traceback and exited 1. Now the file readers' one-line error, exit status 2."""
    with pytest.raises(UserError, match="is not valid TOML: .*4300 digits") as e:
        S.parse_toml(text, "the TOML")
    assert "\n" not in str(e.value) and str(e.value).startswith("the TOML")
    f = tmp_path / "bigint.toml"
    f.write_text(text)
    assert "not valid TOML" in bad_cli(["search", "--situation", f, "--target", "1.0"])


def test_a_huge_hexadecimal_integer_is_one_line(tmp_path):
    """0x and 4,000 digits pass tomllib (a power-of-two base has no limit) but cannot be printed in
    decimal: the message about it could not be made (a ValueError), now it names its size."""
    f = tmp_path / "hex.toml"
    f.write_text("ceiling_z = 0x" + "f" * 4000 + "\n")
    with pytest.raises(UserError, match="key 'ceiling_z' must be finite, got an integer of about 4817 digits"):
        S.load(f)
    assert "ceiling_z" in bad_cli(["search", "--situation", f, "--target", "1.0"])


def test_an_extreme_motion_is_one_line_to_render_and_quiet_to_simulate(tmp_path):
    """Finite angles near 1e308 release with an infinite velocity on analytic: render drew a flight with
    no end (a traceback, exit 1) and simulate printed numpy's "Mean of empty slice" warnings."""
    import json as _json

    b = _json.loads(EXTREME_MOTION)
    m = tmp_path / "m.npz"
    np.savez(m, theta_init=np.array([b["theta_init"]]), weights=np.array([b["weights"]]))
    err = bad_cli(["render", m, "--backend", "analytic", "--out", tmp_path / "x.png"], leftover=tmp_path / "x.png")
    assert "not finite" in err
    r = main_cli("simulate", m, "--out", tmp_path / "s.npz", "--json", check=0)
    assert r.stderr == "" and _json.loads(r.stdout)["landing_x_mean"] is None


# ---------------------------------------------------------------- the sixth re-check's input findings
def test_an_error_from_deep_in_the_library_names_the_command_s_own_flag():
    """`search --max-evaluations 1` said "--budget of 1 evaluations ...", a flag search does not have."""
    line = bad_cli(["search", "--situation", "l1", "--target", 1.0, "--method", "cma", "--max-evaluations", 1])
    assert "--max-evaluations of 1 evaluations" in line and "--budget" not in line


def test_target_role_condition_refuses_a_stated_landing_window():
    """A request's target_role condition dropped the situation's landing_tolerance in silence, while a
    basket (and the same two keys in one file) were refused."""
    from search import engine
    from throwing import situation

    line = bad_cli(["search", "--situation", "compare", "--target", 1.0, "--target-role", "condition"])
    assert "landing_tolerance 0.1 m" in line and "--target-role window" in line
    with pytest.raises(UserError, match="landing_tolerance"):
        engine.with_target_role(situation.load("compare"), "condition")
    fence = situation.from_dict({"box": [{"x": [0.9, 0.95], "z": [0, 0.6]}]})  # the default window: dropped
    assert engine.with_target_role(fence, "condition").window(1.0) is None


@pytest.mark.parametrize("field", ["bowl_normal_offset", "bowl_wall", "bowl_arc", "ball_spin", "servo_bandwidth",
                                   "servo_friction_vel", "trial_ball_mass", "trial_ball_radius", "trial_friction",
                                   "trial_ball_offset", "trial_noise_q", "trial_noise_qd"])
def test_every_task_spec_field_is_checked(field):
    """Twelve fields took any value: a NaN bowl_normal_offset gave NaN landings in silence, 'x' numpy's
    UFuncTypeError, an infinite ball_spin simulated."""
    from throwing.spec import TaskSpec

    for bad in (float("nan"), float("inf"), -7.0, 1e308, "x", None):
        with pytest.raises(UserError, match=f"TaskSpec.{field} must be"):
            TaskSpec(**{field: bad})


# ---------------------------------------------------------------- the seventh re-check's input findings
def test_action_space_options_are_refused_where_nothing_reads_them():
    """`--action-sigma` and `--action-start` were ignored in silence in the latent space."""
    base = ["search", "--situation", "l1", "--target", 1.0, "--method", "cma"]
    assert "--action-sigma applies to the action space only (--space action)" in bad_cli([*base, "--action-sigma", 0.01])
    assert "--action-start applies to the action space only" in bad_cli([*base, "--action-start", "zero"])
    assert "--action-start applies to method cma" in bad_cli(["search", "--situation", "l1", "--target", 1.0,
                                                              "--space", "action", "--action-start", "zero"])


def test_a_situation_holds_at_most_max_targets():
    """20,000 targets made a room too big for the archive: 422 after the search, only with --archive."""
    from throwing import situation

    with pytest.raises(UserError, match="more than a situation may"):
        situation.from_dict({"targets": [1.0] * (situation.MAX_TARGETS + 1)})
    assert len(situation.from_dict({"targets": [1.0] * situation.MAX_TARGETS}).targets) == situation.MAX_TARGETS


def test_rooms_draw_checks_its_arguments_in_python_too():
    """The command line refused them; `throwing.rooms.draw` took them (colliding names, no bound, raw errors)."""
    from throwing import rooms

    for kw, words in ((dict(n=3, prefix="a" * 70), "prefix"), (dict(n=-1), "n must be positive"),
                      (dict(n=2.5), "n must be an integer"), (dict(n=2, seed=float("nan")), "seed"),
                      (dict(n=10 ** 12), "n must be <="), (dict(n=1, prefix="../x"), "prefix")):
        with pytest.raises(UserError, match=words):
            rooms.draw(**kw)
    with pytest.raises(UserError, match="index must be >= 0"):
        rooms.draw_one(0, -5)


def test_small_python_and_command_line_edges():
    from search.plan_store import PlanStore

    for bad in (None, 5):
        with pytest.raises(UserError, match="must be a path"):
            PlanStore(bad)
    # a negative number in e-notation is a value, not an option (argparse knew only -1 and -.5)
    line = bad_cli(["search", "--situation", "l1", "--target", 1.0, "--seed", "-1e3"])
    assert "must be an integer, got '-1e3'" in line and "expected one argument" not in line


def test_a_task_spec_the_simulators_cannot_model_is_refused():
    """The eighth re-check: a duration shorter than dt (NaN landings on both simulators), a ball bigger
    than the bowl (the simulators disagreed, servo NaN), a zero torque limit and a 1 nm ball (MJCF
    errors naming no field) were accepted; numpy numbers were refused with a misleading rule."""
    import numpy as np

    from throwing.spec import DEFAULT_SPEC, TaskSpec

    for kw, words in ((dict(duration=1e-12), "duration must be at least one dt"),
                      (dict(ball_radius=0.5), r"ball_radius \(0.5 m\) must be smaller than bowl_radius"),
                      (dict(servo_torque_limit=(0, 30, 8)), "servo_torque_limit must be > 0"),
                      (dict(ball_radius=1e-9, bowl_radius=1e-9), "ball_radius must be at least")):
        with pytest.raises(UserError, match=words):
            TaskSpec(**kw)
    spec = TaskSpec(link_lengths=np.array([0.3, 0.3, 0.18]), dt=np.float64(0.005))
    assert spec.fingerprint() == DEFAULT_SPEC.fingerprint() and type(spec.dt) is float


def test_model_check_of_a_missing_folder_and_an_action_s_error_line(tmp_path):
    assert bad_cli(["model", "--check", "--dir", tmp_path / "none"]).startswith("throwing model: error: --dir")
    assert bad_cli(["rooms", "draw", "--prefix", "../x"]).startswith("throwing rooms draw: error:")


def test_the_ninth_re_check_s_inputs(tmp_path, monkeypatch):
    """A ceiling or box within the link radius of the shoulder (never clean, searched to the end), a
    MuJoCo step that overruns the backend's chunk (IndexError) or exceeds dt, links MuJoCo refuses,
    `search --archive none` (it made a file called none), and the memory bound of a population that
    cannot occur (popsize 4,096, budget 200,000: 200,000 candidates counted)."""
    from search import engine
    from throwing import situation
    from throwing.spec import TaskSpec

    for room, words in (({"ceiling_z": 0.91}, "not above the shoulder"),
                        ({"box": [{"x": [0.005, 0.3], "z": [0, 1.5]}]}, "within the link radius")):
        with pytest.raises(UserError, match=words):
            situation.from_dict(room)
    situation.from_dict({"ceiling_z": 0.93})
    for kw, words in ((dict(mj_timestep=1e-5), "mj_timestep must give"), (dict(mj_timestep=0.9), "mj_timestep"),
                      (dict(link_lengths=(0.3, 0.3, 0.05)), "link_lengths must be at least")):
        with pytest.raises(UserError, match=words):
            TaskSpec(**kw)
    monkeypatch.chdir(tmp_path)
    r = main_cli("search", "--situation", "l1", "--target", 1.0, "--archive", "none", "--quiet", "--json")
    assert r.returncode in (0, 1) and not (tmp_path / "none").exists() and "archive_id" not in r.stdout, r.stderr
    seen = []
    monkeypatch.setattr("throwing.fileio.check_memory", lambda n, what: seen.append(what))
    engine.check_population(4096, restarts=4, budget=200_000)
    assert seen == ["a CMA-ES population of 65,536 candidates"]  # 4,096 x 2^4, the largest that fits


def test_a_float_refused_for_its_range_is_shown_as_it_is():
    from throwing.errors import check_real_array

    with pytest.raises(UserError, match="got 1.0000001"):
        check_real_array([1.0000001], "z", within=(-1, 1))
