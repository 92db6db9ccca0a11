"""Hardening II (issue 22), the classes fixed so far: a closed terminal (SIGHUP) cleans up like
SIGTERM, a closed stdout pipe ends quietly, and situation names cannot climb out of a folder."""

import os
import signal
import subprocess
import sys

import pytest

from throwing import situation as S
from throwing.errors import UserError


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


@pytest.mark.skipif(not hasattr(os, "pipe"), reason="needs pipes")
def test_closed_stdout_pipe_exits_quietly():
    r, w = os.pipe()
    os.close(r)  # the reader is gone before the command writes
    proc = subprocess.run([sys.executable, "-m", "throwing", "situations", "--json"], stdout=w,
                          stderr=subprocess.PIPE, text=True, timeout=120)
    os.close(w)
    assert proc.returncode == 141, proc.stderr
    assert "Traceback" not in proc.stderr and "BrokenPipe" not in proc.stderr


@pytest.mark.parametrize("name", ["/abs/escaped", "../../../escaped", "a/b", "..", ".hidden", "x" * 65, ""])
def test_situation_names_are_path_safe(name):
    with pytest.raises(UserError, match="key 'name'"):
        S.from_dict({"name": name})


def test_a_file_name_with_odd_characters_gives_a_safe_name(tmp_path):
    f = tmp_path / "my room (v2).toml"
    f.write_text("ceiling_z = 1.5\n")
    assert S.load(f).name == "my_room__v2_"


def _bad(*args):
    from conftest import bad_cli

    return bad_cli(list(args))


def test_lock_file_symlink_and_fifo_are_refused(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    out = tmp_path / "d.npz"
    os.symlink(victim, tmp_path / "d.npz.lock")
    assert "symlink" in _bad("data", "--size", 50, "--quiet", "--out", out)
    assert victim.read_text() == "precious\n" and not out.exists()
    os.unlink(tmp_path / "d.npz.lock")
    os.mkfifo(tmp_path / "d.npz.lock")
    assert "not a regular file" in _bad("data", "--size", 50, "--quiet", "--out", out)
    assert (tmp_path / "d.npz.lock").exists() and not out.exists()


def test_train_refuses_a_folder_that_holds_a_generator(tmp_path):
    import shutil

    from training.generators import SHIPPED

    ck = tmp_path / "ck"
    shutil.copytree(SHIPPED["default"], ck)
    before = (ck / "generator.pt").read_bytes()
    data = tmp_path / "d.npz"
    subprocess.run([sys.executable, "-m", "throwing", "data", "--size", "300", "--quiet", "--out", str(data)],
                   check=True, capture_output=True)
    assert "already holds a generator" in _bad("train", "--data", data, "--out", ck, "--config", "quick",
                                               "--max-steps", 1)
    assert (ck / "generator.pt").read_bytes() == before
    assert "input" in _bad("train", "--data", data, "--out", ck, "--config", "flow-surrogate", "--base", ck,
                           "--max-steps", 1)


def test_a_second_suite_on_one_out_dir_is_refused(tmp_path):
    from throwing import fileio

    out = tmp_path / "suite"
    with fileio.output_lock(out):
        err = _bad("suite", "--cells", "l1@1.00", "--methods", "action-centre", "--seeds", 1, "--budget", 64,
                   "--out-dir", out, "--no-verify", "--quiet")
    assert "another run" in err


@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory):
    path = tmp_path_factory.mktemp("h2") / "d.npz"
    subprocess.run([sys.executable, "-m", "throwing", "data", "--size", "300", "--quiet", "--out", str(path)],
                   check=True, capture_output=True)
    return path


def _tiny_suite(out, data):
    return subprocess.run([sys.executable, "-m", "throwing", "suite", "--cells", "l1@1.00", "--methods",
                           "action-centre", "--seeds", "1", "--budget", "64", "--out-dir", str(out), "--data",
                           str(data), "--no-verify", "--quiet", "--json", "--workers", "1"],
                          capture_output=True, text=True, timeout=300)


def test_suite_run_files_that_are_fifos_or_tampered_are_run_again(tmp_path, tiny_data):
    import json

    out = tmp_path / "s"
    run = out / "runs" / "action-centre" / "l1@1.00" / "0.json"
    run.parent.mkdir(parents=True)
    os.mkfifo(run)
    r = _tiny_suite(out, tiny_data)  # hung before: it opened the FIFO to read it
    assert r.returncode == 2 and "not a regular file" in r.stderr and r.stderr.strip().count("\n") == 0
    os.unlink(run)
    r = _tiny_suite(out, tiny_data)
    assert r.returncode == 0, r.stderr
    good = json.loads(run.read_text()) if run.is_file() else None
    assert good is not None and good["evaluations"] == 64
    run.write_text(json.dumps({**good, "solved": "yes", "evaluations": -5}))
    r = _tiny_suite(out, tiny_data)
    assert r.returncode == 0, r.stderr
    again = json.loads(run.read_text())
    assert again["evaluations"] == 64 and isinstance(again["solved"], bool)


def test_report_input_that_is_a_fifo_is_refused(tmp_path):
    inputs = tmp_path / "in"
    inputs.mkdir()
    os.mkfifo(inputs / "bench.json")
    assert "not a regular file" in _bad("report", "--inputs", inputs, "--out", tmp_path / "R.md")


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
        assert "holds no throws" in _bad(*args), args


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

    obj = torch.load(SHIPPED["default"] / "generator.pt", map_location="cpu", weights_only=True)
    change(obj)
    (tmp_path / "ck").mkdir()
    torch.save(obj, tmp_path / "ck" / "generator.pt")
    with pytest.raises(UserError, match=words) as e:
        load_generator(tmp_path / "ck")
    assert "\n" not in str(e.value)


def test_the_python_api_checks_its_arguments():
    import numpy as np

    from search import engine
    from throwing import analytic
    from training.generators import load_generator

    for a, b, words in [(np.zeros(3), np.zeros((1, 3, 10)), "shape"), (None, None, "real numbers"),
                        (np.zeros((2, 3)), np.zeros((1, 3, 10)), "2 and 1"),
                        (np.zeros((1, 3)) + 0j, np.zeros((1, 3, 10)), "real numbers")]:
        with pytest.raises(UserError, match=words):
            analytic.simulate(a, b)
    with pytest.raises(UserError, match="situation"):
        engine.search(3, 1.0, space="action")
    for bad in (float("inf"), float("nan")):
        with pytest.raises(UserError, match="max_updates"):
            engine.search("l1", 1.0, space="action", max_updates=bad)
    g = load_generator("default")
    with pytest.raises(UserError, match="finite"):
        g.generate(np.full((1, g.latent_dim), np.nan), 1.0)
    for t in (float("nan"), 100.0):
        with pytest.raises(UserError, match="target"):
            g.generate(np.zeros((1, g.latent_dim)), t)
    with pytest.raises(UserError, match="refine_steps"):
        load_generator("default", refine_steps=10**9)


def test_the_env_checks_actions_and_sizes():
    import gymnasium as gym
    import numpy as np

    import throwing.envs  # noqa: F401

    env = gym.make("throwing/Throw-v0")
    env.reset(seed=0)
    for a, words in [(np.zeros((2, 33)), "shape"), (np.full(33, np.nan), "finite"), (np.zeros(33) + 0j, "real")]:
        with pytest.raises(UserError, match=words):
            env.step(a)
    with pytest.raises(UserError, match="num_envs"):
        gym.make_vec("throwing/Throw-v0", num_envs=10**12, vectorization_mode="vector_entry_point")
    env.close()


def test_an_output_named_like_a_folder_is_refused(tmp_path):
    from throwing import fileio

    with pytest.raises(UserError, match="names a folder"):
        fileio.check_output(str(tmp_path / "newdir") + "/")
    assert not (tmp_path / "newdir").exists()


def test_search_plot_must_be_a_png(tmp_path):
    assert ".png" in _bad("search", "--situation", "l1", "--target", 1.0, "--quiet", "--plot", tmp_path / "p.jpg")
    assert not (tmp_path / "p.jpg").exists()


# ---------------------------------------------------------------- item 10: tampered state.pt on --resume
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


# ---------------------------------------------------------------- item 1: outputs onto inputs named indirectly
def test_outputs_never_replace_a_file_the_command_reads(tmp_path):
    import shutil

    from conftest import bad_cli
    from training.generators import SHIPPED

    ck, fs = tmp_path / "ck", tmp_path / "fs"
    shutil.copytree(SHIPPED["default"], ck)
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


# ---------------------------------------------------------------- item 14: report on corrupt input JSON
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


# ---------------------------------------------------------------- item 7: a bad RAY_ADDRESS
@pytest.mark.parametrize("address, needle", [("garbage", "must be HOST:PORT"), ("garbage:1", "nothing answers"),
                                             ("127.0.0.1:1", "nothing answers"), ("ray://127.0.0.1:1", "nothing answers")])
def test_bad_ray_address_is_one_line_in_seconds(tmp_path, monkeypatch, address, needle):
    pytest.importorskip("ray")
    from conftest import bad_cli

    monkeypatch.setenv("RAY_ADDRESS", address)
    err = bad_cli(["suite", "--executor", "ray", "--seeds", 1, "--cells", "l1@1.00", "--methods", "action-centre",
                   "--out-dir", tmp_path / "o", "--quiet"])
    assert needle in err


def test_suite_refuses_seeds_past_the_bound_before_any_work_and_leaves_no_folder(tmp_path):
    from conftest import bad_cli

    out = tmp_path / "new" / "suite"
    err = bad_cli(["suite", "--seed", 4294967, "--seeds", 3, "--cells", "l1@1.00", "--methods", "action-centre",
                   "--out-dir", out, "--quiet"])
    assert "above the largest seed" in err and not (tmp_path / "new").exists()


# ---------------------------------------------------------------- item 16: a second SIGTERM during clean-up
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


# ---------------------------------------------------------------- item 18 (part): smaller cases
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
        shutil.copytree(SHIPPED["default"], tmp_path / sub / "run")
    err = bad_cli(["suite", "--generators", tmp_path / "a" / "run", tmp_path / "b" / "run", "--list"])
    assert "both give the method name 'run'" in err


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


# ---------------------------------------------------------------- the acceptance re-check's cases
def test_outputs_inside_a_run_or_suite_folder_never_replace_an_input(tmp_path, tiny_data):
    """A dataset named RUN_DIR/config.json or OUT_DIR/suite.json, a situation file named as the report,
    a figures folder that is a file: refused before any work, the input intact."""
    import shutil

    (tmp_path / "r").mkdir()
    shutil.copy(tiny_data, tmp_path / "r" / "config.json")
    assert "is also an input" in _bad("train", "--config", "flow-quick", "--data", tmp_path / "r" / "config.json",
                                      "--out", tmp_path / "r", "--max-steps", 1)
    situations = tmp_path / "S"
    situations.mkdir()
    shutil.copy(S.BUILTIN_DIR / "battery" / "plain.toml", situations)
    suite = ["suite", "--situations", situations, "--targets", 1.0, "--methods", "action-centre", "--seeds", 1,
             "--budget", 64, "--workers", 1, "--quiet", "--no-verify"]
    assert "is also an input" in _bad(*suite, "--data", tiny_data, "--out-dir", tmp_path / "su",
                                      "--report", situations / "plain.toml")
    for name in ("suite.json", "SUITE.md"):
        folder = tmp_path / f"su-{name}"
        folder.mkdir()
        shutil.copy(tiny_data, folder / name)
        assert "is also an input" in _bad(*suite, "--data", folder / name, "--out-dir", folder)
        assert (folder / name).read_bytes() == tiny_data.read_bytes()
    (tmp_path / "su").mkdir()
    (tmp_path / "su" / "x.npz").write_bytes(b"x")
    assert "is not a folder" in _bad(*suite, "--data", tiny_data, "--out-dir", tmp_path / "su", "--figures", "x.npz")
    assert (situations / "plain.toml").read_text().startswith("description")


def test_fifos_devices_and_deep_keys_where_a_file_is_read_are_one_line(tmp_path):
    """A FIFO as a checkpoint, a training state or a situation; /dev/zero as a situation; a small TOML
    file with a key 20,000 levels deep (1.6 GB in tomllib): refused at once, in one line."""
    from throwing import fileio

    (tmp_path / "f").mkdir()
    os.mkfifo(tmp_path / "f" / "generator.pt")
    assert "not a regular file" in _bad("generate", "--checkpoint", tmp_path / "f", "--n", 3, "--target", 1.0,
                                        "--out", tmp_path / "o.npz")
    os.mkfifo(tmp_path / "state.pt")
    with pytest.raises(UserError, match="not a regular file"):
        fileio.load_torch(tmp_path / "state.pt", "training state")
    os.mkfifo(tmp_path / "ff.toml")
    deep = tmp_path / "k.toml"
    deep.write_text("a" + ".a" * 20000 + " = 1\n")
    for situation, words in ((tmp_path / "ff.toml", "not a regular file"), ("/dev/zero", "not a regular file"),
                             (deep, "nested more than")):
        assert words in _bad("search", "--situation", situation, "--target", 1.0, "--max-updates", 1,
                             "--popsize", 8)
    big = tmp_path / "big.toml"
    big.write_text("# " + "x" * (S.MAX_TOML_BYTES + 10) + "\n")
    with pytest.raises(UserError, match="more than a situation file can be"):
        S.load(big)
    with pytest.raises(UserError, match="landing_tolerance"):
        S.from_dict({"name": "x", "landing_tolerance": 1e29}, where="t")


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
    assert "too long" in _bad("simulate", tmp_path / "m.npz", "--out", long)
    assert "is not a folder" in _bad("report", "--inputs", tmp_path / "m.npz", "--out", tmp_path / "r.md")
    assert not (tmp_path / "r.md").exists()


def test_a_checkpoint_whose_data_box_is_inside_out_is_refused(tmp_path):
    import torch

    from training.generators import SHIPPED

    obj = torch.load(SHIPPED["default"] / "generator.pt", weights_only=True)
    sd = dict(obj["state_dict"], hi=obj["state_dict"]["lo"] - 1)
    torch.save(dict(obj, state_dict=sd), tmp_path / "box.pt")
    assert "not a box" in _bad("generate", "--checkpoint", tmp_path / "box.pt", "--n", 3, "--target", 1.0,
                               "--out", tmp_path / "o.npz")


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


# ---------------------------------------------------------------- the second re-check's cases
def test_a_lock_path_that_is_somebodys_file_is_refused_not_truncated(tmp_path, tiny_data):
    import shutil

    shutil.copy(tiny_data, tmp_path / "run2.lock")  # a dataset that happens to be named like the lock
    assert "not a lock file" in _bad("train", "--data", tmp_path / "run2.lock", "--out", tmp_path / "run2",
                                     "--config", "quick", "--max-steps", 1)
    assert (tmp_path / "run2.lock").read_bytes() == tiny_data.read_bytes()
    shutil.copy(tiny_data, tmp_path / "d3.npz")
    os.link(tmp_path / "d3.npz", tmp_path / "run3.lock")  # a hard link to an input
    assert "not a lock file" in _bad("train", "--data", tmp_path / "d3.npz", "--out", tmp_path / "run3",
                                     "--config", "quick", "--max-steps", 1)
    assert (tmp_path / "d3.npz").read_bytes() == tiny_data.read_bytes()


def test_links_in_output_folders_never_write_onto_an_input(tmp_path, tiny_data):
    """coverage.png linked to the checkpoint, a suite run file linked to the dataset, a report figure
    linked to a stage output, the report named as its own input: refused or replaced as links."""
    import json
    import shutil

    from training.generators import SHIPPED

    shutil.copytree(SHIPPED["default"], tmp_path / "ck")
    before = (tmp_path / "ck" / "generator.pt").read_bytes()
    (tmp_path / "cov").mkdir()
    os.symlink(tmp_path / "ck" / "generator.pt", tmp_path / "cov" / "coverage.png")
    assert "is also an input" in _bad("coverage", "--checkpoint", tmp_path / "ck", "--data", tiny_data, "--n", 20,
                                      "--cells", "plain@0.82", "--out-dir", tmp_path / "cov", "--quiet")
    assert (tmp_path / "ck" / "generator.pt").read_bytes() == before
    data = tmp_path / "dS.npz"
    shutil.copy(tiny_data, data)
    run = tmp_path / "s2" / "runs" / "action-centre" / "l1@1.00" / "0.json"
    run.parent.mkdir(parents=True)
    os.symlink(data, run)
    r = _tiny_suite(tmp_path / "s2", data)
    assert r.returncode == 0, r.stderr
    assert data.read_bytes() == tiny_data.read_bytes() and not run.is_symlink() and json.loads(run.read_text())
    (tmp_path / "I").mkdir()
    (tmp_path / "I" / "evaluation.json").write_text(json.dumps({"mean_error_pct": 1.0}))
    assert "is also an input" in _bad("report", "--inputs", tmp_path / "I", "--out", tmp_path / "I" / "evaluation.json",
                                      "--data", tiny_data)
    out = tmp_path / "nd" / "sub" / "R.md"
    assert "is also an input" in _bad("report", "--inputs", tmp_path / "I", "--out", out, "--data", out)
    assert not (tmp_path / "nd").exists()  # refused before any folder is left behind


def test_demo_log_that_is_a_fifo_or_a_folder_and_demo_json(tmp_path):
    from conftest import main_cli

    (tmp_path / "F").mkdir()
    os.mkfifo(tmp_path / "F" / "demo.log")
    assert "not a regular file" in _bad("demo", "--out-dir", tmp_path / "F", "--no-video")
    (tmp_path / "D" / "demo.log").mkdir(parents=True)
    assert "is a directory" in _bad("demo", "--out-dir", tmp_path / "D", "--no-video")
    import json

    r = main_cli("demo", "--dry-run", "--json", "--out-dir", tmp_path / "j", check=0)
    assert json.loads(r.stdout)["commands"][0].startswith("throwing search")
    assert not (tmp_path / "j").exists()


def test_bounded_reads_allocate_what_the_file_holds(tmp_path):
    """A generator loads under a 3 GB address-space limit (the read used to reserve its 4 GiB bound)."""
    import resource

    def limit():
        resource.setrlimit(resource.RLIMIT_AS, (3 * 1024 ** 3, 3 * 1024 ** 3))

    proc = subprocess.run([sys.executable, "-m", "throwing", "generate", "--n", "3", "--target", "1.0", "--out",
                           str(tmp_path / "m.npz")], capture_output=True, text=True, timeout=180, preexec_fn=limit)
    assert proc.returncode == 0, proc.stderr


def test_checkpoint_sizes_and_copies_are_checked_before_building(tmp_path):
    import shutil

    import torch

    from training.generators import SHIPPED

    obj = torch.load(SHIPPED["default"] / "generator.pt", weights_only=True)
    torch.save(dict(obj, architecture=dict(obj["architecture"], depth=10 ** 6)), tmp_path / "deep.pt")
    assert "architecture 'depth'" in _bad("generate", "--checkpoint", tmp_path / "deep.pt", "--n", 3, "--target",
                                          1.0, "--out", tmp_path / "o.npz")
    torch.save(dict(obj, architecture=dict(obj["architecture"], hidden=8000)), tmp_path / "wide.pt")
    assert "implies about" in _bad("generate", "--checkpoint", tmp_path / "wide.pt", "--n", 3, "--target", 1.0,
                                   "--out", tmp_path / "o.npz")
    sd = dict(obj["state_dict"], target_range=torch.tensor([1.4, 0.8]))
    torch.save(dict(obj, state_dict=sd), tmp_path / "range.pt")
    assert "target_range differs" in _bad("generate", "--checkpoint", tmp_path / "range.pt", "--n", 3, "--target",
                                          1.0, "--out", tmp_path / "o.npz")
    shutil.copytree(SHIPPED["flow-surrogate"], tmp_path / "fs")
    os.unlink(tmp_path / "fs" / "base.pt")
    os.mkfifo(tmp_path / "fs" / "base.pt")
    assert "not a regular file" in _bad("generate", "--checkpoint", tmp_path / "fs", "--n", 3, "--target", 1.0,
                                        "--out", tmp_path / "o.npz")


def test_paths_and_keys_the_system_or_the_parser_cannot_take_are_one_line(tmp_path, tiny_data):
    esc = tmp_path / "esc.toml"
    esc.write_text('name = "x"\n' + ".".join(['"\\""'] * 200) + " = 1\n")
    assert "nested more than" in _bad("search", "--situation", esc, "--target", 1.0)
    assert "too long" in _bad("simulate", tmp_path / ("b" * 300 + ".npz"), "--out", tmp_path / "s.npz")
    assert "too long" in _bad("train", "--data", tiny_data, "--out", tmp_path / ("b" * 300), "--config", "quick")
    (tmp_path / "rtb").mkdir()
    (tmp_path / "rtb" / "tb").write_text("")
    assert "not a directory" in _bad("train", "--data", tiny_data, "--out", tmp_path / "rtb", "--config", "quick",
                                     "--max-steps", 1)
    assert sorted(p.name for p in (tmp_path / "rtb").iterdir()) == ["tb"]
    assert "\\n" in _bad("simulate", tmp_path / "no\nsuch.npz", "--out", tmp_path / "x.npz")  # one line
    S.from_dict({"name": "x", "landing_tolerance": 0.3}, where="t")  # the bound itself is allowed
    r = _bad("suite", "--methods", "action-centre", "--cells", "plain@0.82", "--seeds", 1, "--budget", 64,
             "--out-dir", tmp_path / "sD", "--data", tmp_path / "none.npz", "--no-verify")
    assert "does not exist" in r and not (tmp_path / "sD").exists()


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


def test_robot_with_one_unstable_throw_draws_its_figure(tmp_path, tiny_data):
    from conftest import main_cli

    import numpy as np

    d = np.load(tiny_data)
    th, w = d["theta_init"][:5].copy(), d["weights"][:5].copy()
    w[0] = 1e300  # finite: simulated, unstable on MuJoCo
    np.savez(tmp_path / "ext.npz", theta_init=th, weights=w, landing_x=d["landing_x"][:5])
    main_cli("robot", "--data", tmp_path / "ext.npz", "--n", 5, "--out-dir", tmp_path / "rb", "--json", check=0)
    assert (tmp_path / "rb" / "robot.png").is_file()
