"""The installable package: a non-editable wheel works outside the repository.

The wheel has no ``models/``: the MJCF is generated from the spec in memory there
(:func:`throwing.model.model_dir_for`); these tests check that this gives the same compiled model
as the files, and that an installed wheel simulates on MuJoCo from another directory.
"""

import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import numpy as np
import pytest

from throwing import fileio, model, mujoco_backend
from throwing.spec import DEFAULT_SPEC

ROOT = Path(__file__).resolve().parent.parent


def _arrays(m):
    """Every numeric array of a compiled MjModel, by name."""
    out = {}
    for name in dir(m):
        if name.startswith("_"):
            continue
        try:
            v = getattr(m, name)
        except Exception:  # noqa: BLE001 -- some attributes are not readable
            continue
        if isinstance(v, np.ndarray) and v.dtype != object:
            out[name] = v
    return out


def test_in_memory_model_equals_files():
    files = model.build(DEFAULT_SPEC, model_dir=model.MODELS_DIR).model
    memory = model.build(DEFAULT_SPEC, model_dir=None).model
    a, b = _arrays(files), _arrays(memory)
    assert len(a) > 100 and a.keys() == b.keys()
    differ = [k for k in a if a[k].shape != b[k].shape or not np.array_equal(a[k], b[k], equal_nan=True)]
    assert differ == []


def test_in_memory_model_simulates_the_same(valid_motions, monkeypatch):
    th, w = valid_motions[0][:24], valid_motions[1][:24]
    with_files = mujoco_backend.simulate(th, w)
    monkeypatch.setattr(model, "model_dir_for", lambda spec=DEFAULT_SPEC: None)
    mujoco_backend._cached_model.cache_clear()
    try:
        in_memory = mujoco_backend.simulate(th, w)
    finally:
        mujoco_backend._cached_model.cache_clear()
    for k in ("landing_x", "release_time", "valid", "released"):
        assert np.array_equal(with_files[k], in_memory[k], equal_nan=True), k


def test_model_dir_for():
    assert model.model_dir_for(DEFAULT_SPEC) == model.MODELS_DIR  # a source checkout
    assert model.model_dir_for(DEFAULT_SPEC.replace(ball_radius=0.03)) is None


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    """A wheel built from a copy of the source tree (no build isolation: offline, no downloads)."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(
        ".venv", "out", ".git", "build", "*.egg-info", "__pycache__", ".pytest_cache", "data", "runs"))
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation",
                           "--no-index", "-w", str(tmp / "dist"), str(src)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    wheels = list((tmp / "dist").glob("throwing_cgan-*.whl"))
    assert len(wheels) == 1
    return wheels[0]


def test_wheel_ships_the_data(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    assert "throwing/situations/l1.toml" in names and "throwing/situations/battery/plain.toml" in names
    assert "training/checkpoints/flow/generator.pt" in names and "training/checkpoints/cgan/generator.pt" in names
    assert "throwing/envs/throw.py" in names and "throwing/objective.py" in names
    assert "app/studio/index.html" in names and "app/studio/studio.js" in names and "app/cli.py" in names
    assert not any(n.startswith("models/") for n in names)  # generated from the spec in memory


def test_installed_wheel_simulates_on_mujoco(wheel, tmp_path, valid_motions):
    """pip install (not editable) into a fresh venv, then `throwing simulate --backend mujoco` from
    another directory. The venv reuses this environment's dependencies (torch, mujoco, ...) by a
    .pth file instead of downloading them; the editable install's finder is not loaded there."""
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=120)
    py = venv / "bin" / "python"
    site = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                          capture_output=True, text=True, check=True).stdout.strip()
    Path(site, "_deps_from_test.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    proc = subprocess.run([str(py), "-m", "pip", "install", "-q", "--no-deps", "--no-index", str(wheel)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    work = tmp_path / "elsewhere"
    work.mkdir()
    fileio.save_npz(work / "motions.npz", theta_init=valid_motions[0][:3], weights=valid_motions[1][:3])
    where = subprocess.run([str(py), "-c", "import throwing, throwing.model as m; "
                            "print(throwing.__file__); print(m.model_dir_for())"],
                           capture_output=True, text=True, cwd=work, timeout=120)
    assert where.returncode == 0, where.stderr
    file_line, dir_line = where.stdout.split("\n")[:2]
    assert file_line.startswith(site) and dir_line == "None"  # the wheel's copy, no models/ there
    proc = subprocess.run([str(venv / "bin" / "throwing"), "simulate", "motions.npz", "--backend", "mujoco",
                           "--out", "result.npz", "--json"], capture_output=True, text=True, cwd=work, timeout=300)
    assert proc.returncode == 0, proc.stderr
    res = fileio.load_npz(work / "result.npz")
    here = mujoco_backend.simulate(valid_motions[0][:3], valid_motions[1][:3])
    assert np.array_equal(res["landing_x"], here["landing_x"], equal_nan=True)


LAYERS = {"throwing": 0, "training": 1, "search": 2, "app": 3}


def test_layers_import_strictly_downward():
    """throwing <- training <- search <- app: no module imports a package above its own (read from
    the source; an executable's ``__main__.py`` is an entry point, not a module of its layer)."""
    import ast

    root = Path(__file__).resolve().parents[1]
    climbing = []
    for pkg, rank in LAYERS.items():
        for f in sorted((root / pkg).rglob("*.py")):
            if f.name == "__main__.py":
                continue
            for node in ast.walk(ast.parse(f.read_text())):
                names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                         [node.module] if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module
                         else [])
                for name in names:
                    top = name.split(".")[0]
                    if LAYERS.get(top, -1) > rank:
                        climbing.append(f"{f.relative_to(root)}:{node.lineno} imports {name}")
    assert not climbing, "\n".join(climbing)
