"""Tests of the conditional-flow family (training/flow.py) and of the generator interface that
every family implements (training/generators.py). Tiny datasets and budgets."""

from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from throwing import analytic, fileio
from throwing.errors import UserError
from throwing.spec import DEFAULT_SPEC
from training import cgan, flow, generators
from training.dataset import DataConfig, generate as make_dataset

TINY = dataclasses.replace(flow.CONFIGS["flow-quick"], name="tiny-flow", transforms=2, hidden=32, batch_size=64,
                           epochs=3.0, sample_batch=32, sample_start=0.3, checkpoint_every=1e9)
TINY_GAN = dataclasses.replace(cgan.CONFIGS["quick"], name="tiny", hidden=32, depth=2, batch_size=64, epochs=1.0,
                               checkpoint_every=1e9)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    path = tmp_path_factory.mktemp("data") / "data.npz"
    make_dataset(DataConfig(size=480, seed=5), path, workers=1, progress=False)
    return path


@pytest.fixture(scope="module")
def run(data, tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "flow"
    summary = flow.train(data, out, TINY, progress=False, evaluate_after=False)
    return out, summary


@pytest.fixture(scope="module")
def gan_run(data, tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "gan"
    cgan.train(data, out, TINY_GAN, progress=False, evaluate_after=False)
    return out


def _cli(*args):
    env = dict(os.environ, THROWING_THREADS="1")
    return subprocess.run([sys.executable, "-m", "throwing", *map(str, args)], capture_output=True, text=True,
                          env=env, timeout=180)


def _bad(args, leftover=None):
    r = _cli(*args)
    assert r.returncode == 2, (r.returncode, r.stderr)
    assert r.stderr.strip().count("\n") == 0 and "error" in r.stderr, r.stderr
    if leftover is not None:
        assert not Path(leftover).exists()
    return r.stderr


# ---------------------------------------------------------------- the interface, for every family
def _families(run, gan_run, data):
    from search.standin import from_dataset

    return {"flow": generators.load_generator(run[0]), "cwgan-gp": generators.load_generator(gan_run),
            "standin": from_dataset(data, latent_dim=3)}


def test_every_family_implements_the_interface(run, gan_run, data):
    for name, gen in _families(run, gan_run, data).items():
        d = gen.latent_dim
        assert isinstance(d, int) and d > 0, name
        assert tuple(gen.target_range) == DEFAULT_SPEC.target_range, name
        z = np.random.default_rng(0).uniform(-1, 1, (40, d))
        th, w = gen.generate(z, 1.05)
        assert th.shape == (40, 3) and w.shape == (40, 3, DEFAULT_SPEC.n_primitives), name
        assert th.dtype == np.float64 and np.isfinite(th).all() and np.isfinite(w).all(), name
        th2, w2 = gen.generate(z, np.full(40, 1.05))  # scalar and per-row targets agree; deterministic
        assert np.array_equal(th, th2) and np.array_equal(w, w2), name
        with pytest.raises(UserError, match="shape"):
            gen.generate(np.zeros((2, d + 1)), 1.0)


def test_flow_latent_is_its_base_distribution(run):
    """z ~ U[-1, 1]^33 through the inverse normal CDF gives standard-normal base points, and the
    flow's inverse of a generated motion gives its base point back (an invertible generator)."""
    gen = generators.load_generator(run[0])
    assert gen.family == "flow" and gen.latent_dim == DEFAULT_SPEC.motion_dim
    z = torch.as_tensor(np.random.default_rng(1).uniform(-1, 1, (20000, 33)))
    e = flow.base_from_uniform(z).numpy()
    assert abs(e.mean()) < 0.02 and abs(e.std() - 1) < 0.02
    zt = torch.as_tensor(np.random.default_rng(2).uniform(-1, 1, (8, 33)), dtype=torch.float32)
    target = torch.full((8,), 1.1)
    with torch.no_grad():
        e = flow.base_from_uniform(zt, gen.temperature)
        s = gen.model.sample_standardised(e, target)
        back = gen.model.flow(gen.model.condition(target)).transform(s)
    np.testing.assert_allclose(back.numpy(), e.numpy(), atol=1e-3)


def test_flow_run_dir_and_generation(run, data):
    out, summary = run
    for name in ("generator.pt", "state.pt", "config.json", "losses.csv", "losses.png", "dataset_meta.json"):
        assert (out / name).exists(), name
    assert summary["done"] and summary["steps"] == TINY.total_steps(480)
    rows = (out / "losses.csv").read_text().strip().splitlines()
    assert rows[0].split(",") == list(flow.CSV_FIELDS) and len(rows) - 1 == summary["steps"]
    gen = generators.load_generator(out / "generator.pt")
    th, w = gen.generate(np.random.default_rng(0).uniform(-1, 1, (200, 33)), 1.0)
    r = analytic.simulate(th, w)
    assert r["released"].mean() > 0.2  # even a tiny flow makes throws that release the ball


def test_flow_resume_is_identical(data, run, tmp_path):
    full, summary = run
    part = tmp_path / "part"
    first = flow.train(data, part, TINY, progress=False, max_steps=summary["steps"] // 2, evaluate_after=False)
    assert not first["done"]
    with pytest.raises(UserError, match="--resume"):
        flow.train(data, part, TINY, progress=False, evaluate_after=False)
    flow.train(data, part, TINY, resume=True, progress=False, evaluate_after=False)
    a = torch.load(full / "generator.pt", weights_only=True)["state_dict"]
    b = torch.load(part / "generator.pt", weights_only=True)["state_dict"]
    for k in a:
        assert torch.allclose(a[k], b[k], atol=1e-5), k
    with pytest.raises(UserError, match="another config"):
        flow.train(data, part, dataclasses.replace(TINY, lr=1e-2), resume=True, progress=False)


def test_state_with_code_is_refused(data, run, tmp_path):
    """A state.pt holding a pickled object is never executed on --resume (weights_only=True)."""
    part = tmp_path / "evil"
    flow.train(data, part, TINY, progress=False, max_steps=1, evaluate_after=False)
    marker = tmp_path / "pwned"

    class Evil:
        def __reduce__(self):
            return (os.system, (f"touch {marker}",))

    torch.save({"key": {}, "step": 0, "evil": Evil()}, part / "state.pt")
    with pytest.raises(UserError, match="corrupt or unreadable"):
        flow.train(data, part, TINY, resume=True, progress=False)
    assert not marker.exists()


def test_flow_checkpoint_errors(run, tmp_path):
    out, _ = run
    m = tmp_path / "m.npz"
    _bad(["generate", "--checkpoint", tmp_path / "missing", "--n", 5, "--target", 1.0, "--out", m], m)
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes((out / "generator.pt").read_bytes()[:400])
    assert "corrupt" in _bad(["generate", "--checkpoint", corrupt, "--n", 5, "--target", 1.0, "--out", m], m)
    obj = torch.load(out / "generator.pt", weights_only=True)
    torch.save(dict(obj, spec_fingerprint="0" * 16), tmp_path / "spec.pt")
    assert "another task spec" in _bad(["generate", "--checkpoint", tmp_path / "spec.pt", "--n", 5, "--target",
                                        1.0, "--out", m], m)
    torch.save(dict(obj, architecture=dict(obj["architecture"], hidden=7)), tmp_path / "arch.pt")
    assert "architecture" in _bad(["generate", "--checkpoint", tmp_path / "arch.pt", "--n", 5, "--target", 1.0,
                                   "--out", m], m)
    torch.save(dict(obj, family="vae"), tmp_path / "family.pt")
    assert "unknown family" in _bad(["generate", "--checkpoint", tmp_path / "family.pt", "--n", 5, "--target",
                                     1.0, "--out", m], m)


def test_train_cli_picks_the_family(data, tmp_path):
    assert "belongs to family" in _bad(["train", "--data", data, "--out", tmp_path / "r", "--family", "cwgan-gp",
                                        "--config", "flow-quick"], tmp_path / "r")
    _bad(["train", "--data", data, "--out", tmp_path / "r", "--family", "vae"], tmp_path / "r")
    r = _cli("train", "--data", data, "--out", tmp_path / "r", "--config", "flow-quick", "--max-steps", 2, "--quiet")
    assert r.returncode == 0, r.stderr
    assert "flow flow-quick: 2/" in r.stdout
    assert generators.load_generator(tmp_path / "r").family == "flow"


def test_shipped_generators_load():
    names = generators.shipped_names()
    assert generators.DEFAULT_NAME in names
    for name in names:
        gen = generators.load_generator(name)
        assert gen.name == name
        th, _ = gen.generate(np.zeros((2, gen.latent_dim)), 1.2)
        assert fileio.flatten(th, np.zeros((2, 3, 10))).shape == (2, 33)
