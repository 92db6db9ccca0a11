import json
import os

import numpy as np
import pytest

from conftest import main_cli, random_motions, run_cli

REQUIRED_KEYS = {"link_lengths", "shoulder_height", "gravity", "duration", "n_primitives", "dt",
                 "joint_min", "joint_max", "velocity_min", "velocity_max", "bowl_normal_offset",
                 "target_range", "weight_range"}


def test_config_json():
    d = json.loads(main_cli("config", "--json", check=0).stdout)
    assert REQUIRED_KEYS <= set(d)
    assert sum(d["link_lengths"]) == pytest.approx(0.78)
    assert d["joint_max"][0] == pytest.approx(np.radians(105))
    assert d["velocity_max"][0] == pytest.approx(np.radians(120))
    assert d["target_range"] == [0.8, 1.4] and d["duration"] == 1.0 and d["n_primitives"] == 10


def test_simulate_round_trip(tmp_path, valid_motions):
    th, w = valid_motions
    src = tmp_path / "m.npz"
    np.savez(src, theta_init=th[:10], weights=w[:10])
    out = tmp_path / "r.npz"
    proc = main_cli("simulate", src, "--backend", "analytic", "--out", out, "--json", check=0)
    summary = json.loads(proc.stdout)
    assert summary["n"] == 10 and summary["valid"] == 10
    r = np.load(out)
    for key in ("landing_x", "released", "release_time", "valid"):
        assert r[key].shape == (10,)
    assert r["valid"].all() and r["released"].dtype == bool


@pytest.mark.parametrize("case,message", [
    ("missing", "no 'weights'"),
    ("shape", "shape"),
    ("dtype", "float"),
    ("nonfinite", "non-finite"),
    ("garbage", "not a readable"),
    ("absent", "does not exist"),
])
def test_simulate_bad_input(tmp_path, case, message):
    th, w = random_motions(4)
    src = tmp_path / "m.npz"
    if case == "missing":
        np.savez(src, theta_init=th)
    elif case == "shape":
        np.savez(src, theta_init=th, weights=w[:, :, :5])
    elif case == "dtype":
        np.savez(src, theta_init=th.astype(int), weights=w)
    elif case == "nonfinite":
        w[1, 1, 1] = np.nan
        np.savez(src, theta_init=th, weights=w)
    elif case == "garbage":
        src.write_bytes(b"not a zip file")
    out = tmp_path / "r.npz"
    proc = main_cli("simulate", src, "--out", out)
    assert proc.returncode == 2
    assert message in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
    assert not out.exists()


def test_unknown_backend_and_unwritable_output(tmp_path):
    th, w = random_motions(4)
    src = tmp_path / "m.npz"
    np.savez(src, theta_init=th, weights=w)
    proc = main_cli("simulate", src, "--backend", "bullet", "--out", tmp_path / "r.npz")
    assert proc.returncode == 2 and "invalid choice: 'bullet'" in proc.stderr
    proc = main_cli("simulate", src, "--out", tmp_path / "nodir" / "r.npz")
    assert proc.returncode == 2 and "does not exist" in proc.stderr
    ro = tmp_path / "ro"
    ro.mkdir()
    os.chmod(ro, 0o500)
    if os.access(ro, os.W_OK):  # root ignores permissions
        pytest.skip("running as a user that can write anywhere")
    proc = main_cli("simulate", src, "--out", ro / "r.npz")
    assert proc.returncode == 2 and "not writable" in proc.stderr


def test_data_bad_sizes(tmp_path):
    out = tmp_path / "d.npz"
    proc = main_cli("data", "--size", "0", "--out", out)
    assert proc.returncode == 2 and "--size" in proc.stderr and not out.exists()
    proc = main_cli("data", "--size", "10", "--bins", "24", "--out", out)
    assert proc.returncode == 2 and not out.exists()


def test_help_lists_commands():
    """`python -m throwing --help`, cold, in a process of its own: the entry point itself."""
    out = run_cli("--help", check=0).stdout
    for cmd in ("config", "simulate", "data", "bench"):
        assert cmd in out


def test_command_table_matches_the_modules():
    """app.cli.COMMANDS (what a cold command imports, and the listing's help) is what the modules
    register: the same names, each in its module, with the same one-line help."""
    import argparse
    import importlib

    from app import cli as app_cli

    for module in app_cli.COMMAND_MODULES:
        sub = argparse.ArgumentParser().add_subparsers()
        importlib.import_module(module).register(sub)
        helps = {a.dest: a.help for a in sub._choices_actions}
        mine = {name for name, (m, _) in app_cli.COMMANDS.items() if m == module}
        assert set(sub.choices) == mine, module
        for name in mine:
            assert helps[name] == app_cli.COMMANDS[name][1], name


def test_a_command_imports_only_its_module():
    import subprocess
    import sys

    code = ("import sys; from app import cli; cli.build_parser('config'); "
            "print(','.join(m for m in ('torch', 'cma', 'mujoco', 'search.engine', 'training.generators') "
            "if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == ""
