"""Tests of the cWGAN-GP (training/cgan.py): losses, shapes and ranges, checkpoints, resume, bad input.

Fast: tiny datasets and budgets (a few seconds of training in all).
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from conftest import bad_cli
from throwing import analytic, fileio
from throwing.errors import UserError
from throwing.spec import DEFAULT_SPEC
from training import cgan, generators, runs
from training.dataset import DataConfig, generate as make_dataset

TINY = dataclasses.replace(cgan.CONFIGS["quick"], name="tiny", hidden=32, depth=2, batch_size=64, epochs=2.0,
                           checkpoint_every=1e9)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    path = tmp_path_factory.mktemp("data") / "data.npz"
    make_dataset(DataConfig(size=480, seed=3), path, workers=1, progress=False)
    return path


@pytest.fixture(scope="module")
def run(data, tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "run"
    summary = cgan.train(data, out, TINY, progress=False, evaluate_after=False)
    return out, summary


#: The environment of every command here: one thread.
ONE_THREAD = {"THROWING_THREADS": "1"}


def _cli(*args, cwd=None):
    from conftest import main_cli

    return main_cli(*args, env=ONE_THREAD, cwd=cwd)


# ---------------------------------------------------------------- losses
def test_gradient_penalty_matches_hand_computation():
    """Tiny linear-tanh critic D(x, c) = a . tanh(W x + b c): gradient by hand."""
    torch.manual_seed(0)

    class Tiny(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.W = torch.nn.Parameter(torch.randn(4, 3))
            self.b = torch.nn.Parameter(torch.randn(4))
            self.a = torch.nn.Parameter(torch.randn(4))

        def forward(self, x, c):
            return torch.tanh(x @ self.W.T + c * self.b) @ self.a

    D = Tiny()
    real, fake = torch.randn(5, 3), torch.randn(5, 3)
    c, eps = torch.randn(5, 1), torch.rand(5, 1)
    gp = cgan.gradient_penalty(D, real, fake, c, eps)
    with torch.no_grad():
        xh = eps * real + (1 - eps) * fake
        h = torch.tanh(xh @ D.W.T + c * D.b)  # (5, 4)
        grad = ((1 - h**2) * D.a) @ D.W  # dD/dx = W^T (a * (1 - h^2))
        want = ((grad.norm(dim=1) - 1) ** 2).mean()
    assert torch.allclose(gp, want, atol=1e-6)
    # The penalty is differentiable w.r.t. the critic's parameters (create_graph).
    gp.backward()
    assert D.W.grad is not None and torch.isfinite(D.W.grad).all()


def test_gradient_penalty_is_not_taken_wrt_condition():
    """A critic depending only on c has zero gradient w.r.t. the motion: penalty (0 - 1)^2 = 1."""
    D = lambda x, c: (c**2).sum(1) + 0 * x.sum(1)
    gp = cgan.gradient_penalty(D, torch.randn(6, 3), torch.randn(6, 3), torch.randn(6, 1), torch.rand(6, 1))
    assert float(gp) == pytest.approx(1.0)


def test_critic_loss_is_the_papers():
    torch.manual_seed(1)
    _, D = cgan.build_networks({"latent_dim": 2, "hidden": 8, "depth": 1, "motion_dim": 33},
                               np.zeros(33), np.ones(33), (0.8, 1.4))
    real, fake, c, eps = torch.rand(7, 33), torch.rand(7, 33), torch.rand(7, 1), torch.rand(7, 1)
    loss, w, gp = cgan.critic_loss(D, real, fake, c, eps, 10.0)
    want = D(fake, c).mean() - D(real, c).mean() + 10 * cgan.gradient_penalty(D, real, fake, c, eps)
    assert torch.allclose(loss, want)
    assert torch.allclose(w, D(real, c).mean() - D(fake, c).mean())
    assert torch.allclose(cgan.generator_adversarial_loss(D, fake, c), -D(fake, c).mean())


def test_no_batch_norm_in_critic():
    _, D = cgan.build_networks(TINY.architecture(), np.zeros(33), np.ones(33), (0.8, 1.4))
    assert not any(isinstance(m, torch.nn.modules.batchnorm._BatchNorm) for m in D.modules())


# ---------------------------------------------------------------- training outputs, shapes, ranges
def test_run_dir_contents(run):
    out, summary = run
    for name in ("generator.pt", "state.pt", "config.json", "losses.csv", "losses.png", "dataset_meta.json"):
        assert (out / name).exists(), name
    rows = (out / "losses.csv").read_text().strip().splitlines()
    assert rows[0].split(",") == list(cgan.CSV_FIELDS)
    assert len(rows) - 1 == summary["steps"] == summary["total_steps"]
    assert json.loads((out / "config.json").read_text())["config"]["name"] == "tiny"


def test_generate_shapes_ranges_determinism(run):
    out, _ = run
    gen = generators.load_generator(out)
    assert gen.latent_dim == TINY.latent_dim and gen.target_range == DEFAULT_SPEC.target_range
    assert gen.spec_fingerprint == DEFAULT_SPEC.fingerprint()
    z = np.random.default_rng(0).uniform(-1, 1, (50, gen.latent_dim))
    th, w = gen.generate(z, 1.1)
    assert th.shape == (50, 3) and w.shape == (50, 3, DEFAULT_SPEC.n_primitives)
    assert th.dtype == np.float64 and w.dtype == np.float64
    lo, hi = np.asarray(gen.meta["lo"]), np.asarray(gen.meta["hi"])
    x = fileio.flatten(th, w)
    assert (x >= lo - 1e-5).all() and (x <= hi + 1e-5).all()
    th2, w2 = gen.generate(z, np.full(50, 1.1))
    assert np.array_equal(th, th2) and np.array_equal(w, w2)
    # Differentiable torch module.
    zt = torch.zeros(2, gen.latent_dim, requires_grad=True)
    gen.torch_module(zt, torch.tensor([1.0, 1.2])).sum().backward()
    assert zt.grad is not None


def test_checkpoint_round_trip(run, tmp_path):
    out, _ = run
    gen = generators.load_generator(out / "generator.pt")
    obj = torch.load(out / "generator.pt", weights_only=True)
    cgan._save_generator(tmp_path / "g.pt", gen.torch_module, obj["architecture"], obj["lo"], obj["hi"],
                         obj["target_range"], DEFAULT_SPEC, TINY, obj["step"], obj["total_steps"])
    gen2 = generators.load_generator(tmp_path / "g.pt")
    z = np.random.default_rng(1).uniform(-1, 1, (20, gen.latent_dim))
    a, b = gen.generate(z, 0.9), gen2.generate(z, 0.9)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])


def test_resume_gives_the_same_result(data, run, tmp_path):
    full, summary = run
    part = tmp_path / "part"
    first = cgan.train(data, part, TINY, progress=False, max_steps=summary["steps"] // 2 + 1, evaluate_after=False)
    assert not first["done"]
    with pytest.raises(UserError, match="already holds a run; pass `resume`"):
        cgan.train(data, part, TINY, progress=False, evaluate_after=False)
    second = cgan.train(data, part, TINY, resume=True, progress=False, evaluate_after=False)
    assert second["done"] and second["steps"] == summary["steps"]
    a = torch.load(full / "generator.pt", weights_only=True)["state_dict"]
    b = torch.load(part / "generator.pt", weights_only=True)["state_dict"]
    for k in a:
        assert torch.allclose(a[k], b[k], atol=1e-6), k
    assert (part / "losses.csv").read_text().count("\n") == (full / "losses.csv").read_text().count("\n")
    with pytest.raises(UserError, match="another config"):
        cgan.train(data, part, dataclasses.replace(TINY, lr=1e-3), resume=True, progress=False)


def test_nan_loss_stops_and_keeps_checkpoint(data, tmp_path, monkeypatch):
    out = tmp_path / "nan"
    cgan.train(data, out, TINY, progress=False, max_steps=2, evaluate_after=False)
    before = torch.load(out / "generator.pt", weights_only=True)["step"]
    monkeypatch.setattr(runs, "losses_ok", lambda values, threshold: False)  # the next loss "explodes"
    with pytest.raises(UserError, match="last good checkpoint"):
        cgan.train(data, out, TINY, resume=True, progress=False)
    assert torch.load(out / "generator.pt", weights_only=True)["step"] == before
    assert generators.load_generator(out).generate(np.zeros((1, TINY.latent_dim)), 1.0)[0].shape == (1, 3)


def test_generate_and_evaluate_cli(run, tmp_path):
    out, _ = run
    motions = tmp_path / "m.npz"
    r = _cli("generate", "--checkpoint", out, "--n", 30, "--target", 1.0, "--seed", 4, "--out", motions)
    assert r.returncode == 0, r.stderr
    d = fileio.load_npz(motions)
    assert d["theta_init"].shape == (30, 3) and d["z"].shape == (30, TINY.latent_dim)
    assert (d["target"] == 1.0).all()
    r2 = _cli("generate", "--checkpoint", out, "--n", 30, "--target", 1.0, "--seed", 4, "--out", tmp_path / "m2.npz")
    assert r2.returncode == 0
    assert np.array_equal(fileio.load_npz(tmp_path / "m2.npz")["weights"], d["weights"])
    r = _cli("simulate", motions, "--out", tmp_path / "res.npz")
    assert r.returncode == 0, r.stderr
    r = _cli("evaluate", "--checkpoint", out, "--n", 100, "--json", "--out-dir", tmp_path / "ev")
    assert r.returncode == 0, r.stderr
    ev = json.loads(r.stdout)
    for key in ("mean_error_cm", "mean_error_pct", "valid_fraction", "drop_fraction", "diversity"):
        assert key in ev
    assert (tmp_path / "ev" / "evaluation.json").exists() and (tmp_path / "ev" / "evaluation.png").exists()


# ---------------------------------------------------------------- bad input (exit 2, no output left)
def test_bad_datasets(data, tmp_path):
    bad_cli(["train", "--data", tmp_path / "missing.npz", "--out", tmp_path / "r1"], tmp_path / "r1", env=ONE_THREAD)
    trunc = tmp_path / "trunc.npz"
    trunc.write_bytes(Path(data).read_bytes()[:1000])
    bad_cli(["train", "--data", trunc, "--out", tmp_path / "r2"], tmp_path / "r2", env=ONE_THREAD)
    d = fileio.load_npz(data)
    meta = dict(d["meta"], spec_fingerprint="0" * 16)
    fileio.save_npz(tmp_path / "other.npz", meta=meta, theta_init=d["theta_init"], weights=d["weights"],
                    landing_x=d["landing_x"])
    assert "another task spec" in bad_cli(["train", "--data", tmp_path / "other.npz", "--out", tmp_path / "r3"],
                                          tmp_path / "r3", env=ONE_THREAD)
    w = d["weights"].copy()
    w[0, 0, 0] = np.nan
    fileio.save_npz(tmp_path / "nan.npz", meta=d["meta"], theta_init=d["theta_init"], weights=w,
                    landing_x=d["landing_x"])
    assert "non-finite" in bad_cli(["train", "--data", tmp_path / "nan.npz", "--out", tmp_path / "r4"], tmp_path / "r4",
                                   env=ONE_THREAD)
    bad_cli(["train", "--data", data, "--out", tmp_path / "r5", "--config", "nope"], tmp_path / "r5", env=ONE_THREAD)


def test_bad_checkpoints(run, tmp_path):
    out, _ = run
    m = tmp_path / "m.npz"
    bad_cli(["generate", "--checkpoint", tmp_path / "none", "--n", 5, "--target", 1.0, "--out", m], m, env=ONE_THREAD)
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes((out / "generator.pt").read_bytes()[:500])
    bad_cli(["generate", "--checkpoint", corrupt, "--n", 5, "--target", 1.0, "--out", m], m, env=ONE_THREAD)
    obj = torch.load(out / "generator.pt", weights_only=True)
    torch.save(dict(obj, spec_fingerprint="f" * 16), tmp_path / "spec.pt")
    assert "another task spec" in bad_cli(["evaluate", "--checkpoint", tmp_path / "spec.pt", "--n", 5,
                                           "--out-dir", tmp_path / "ev"], tmp_path / "ev", env=ONE_THREAD)
    torch.save(dict(obj, architecture=dict(obj["architecture"], hidden=17)), tmp_path / "arch.pt")
    assert "architecture" in bad_cli(["generate", "--checkpoint", tmp_path / "arch.pt", "--n", 5, "--target", 1.0,
                                      "--out", m], m, env=ONE_THREAD)
    assert "outside the range" in bad_cli(["generate", "--checkpoint", out, "--n", 5, "--target", 2.0, "--out", m], m,
                                          env=ONE_THREAD)
    r = _cli("generate", "--checkpoint", out, "--n", 5, "--target", 2.0, "--out", m, "--allow-extrapolation")
    assert r.returncode == 0 and m.exists()
    m.unlink()
    bad_cli(["generate", "--checkpoint", out, "--n", 0, "--target", 1.0, "--out", m], m, env=ONE_THREAD)
    bad_cli(["evaluate", "--checkpoint", out, "--backend", "nope"], tmp_path / "nothing", env=ONE_THREAD)


def test_default_checkpoint_loads_if_shipped():
    for name in generators.shipped_names():
        gen = generators.load_generator(name)
        th, w = gen.generate(np.zeros((3, gen.latent_dim)), 1.1)
        assert th.shape == (3, 3) and w.shape == (3, 3, DEFAULT_SPEC.n_primitives)
    gen = generators.load_generator()
    th, w = gen.generate(np.zeros((3, gen.latent_dim)), 1.1)
    assert th.shape == (3, 3)


def test_landing_refinement_moves_throws_onto_the_target():
    import numpy as np

    from training.generators import load_generator

    plain, refined = load_generator("diverse"), load_generator("diverse", refine_steps=3)
    rng = np.random.default_rng(0)
    z, target = rng.uniform(-1, 1, (200, plain.latent_dim)), rng.uniform(0.8, 1.4, 200)
    errs = []
    for gen in (plain, refined):
        th, w = gen.generate(z, target)
        assert th.shape == (200, 3) and w.shape == (200, 3, 10)
        r = analytic.simulate(th, w)
        errs.append(np.median(np.abs(np.where(r["released"], r["landing_x"], 0.0) - target)))
    assert errs[1] < 0.2 * errs[0] and errs[1] < 0.005
    # the refinement is deterministic and a property of the loaded generator
    np.testing.assert_array_equal(refined.generate(z[:5], target[:5])[1], refined.generate(z[:5], target[:5])[1])


def test_packed_critic_judges_groups_and_penalises_the_packed_gradient():
    """PacGAN (pack > 1): one critic value per group of `pack` throws; the gradient penalty uses the
    norm over the whole packed input (checked against a direct computation)."""
    arch = dict(TINY.architecture(), pack=4)
    _, D = cgan.build_networks(arch, np.zeros(33), np.ones(33), (0.8, 1.4))
    real, fake, c = torch.randn(8, 33), torch.randn(8, 33), torch.randn(8, 1)
    assert D(real, c).shape == (2,)
    eps = torch.rand(2, 1).repeat_interleave(4, 0)
    x_hat = (eps * real + (1 - eps) * fake).requires_grad_(True)
    (g,) = torch.autograd.grad(D(x_hat, c).sum(), x_hat)
    want = ((g.reshape(2, -1).norm(dim=1) - 1) ** 2).mean()
    assert torch.allclose(cgan.gradient_penalty(D, real, fake, c, eps), want, atol=1e-6)


def test_packed_training_runs(data, tmp_path):
    cfg = dataclasses.replace(TINY, pack=4)
    summary = cgan.train(data, tmp_path / "pac", cfg, progress=False, max_steps=3, evaluate_after=False)
    assert summary["steps"] == 3
    with pytest.raises(UserError, match="multiple of pack"):
        cgan.train(data, tmp_path / "pac3", dataclasses.replace(TINY, pack=3), progress=False)
