"""Tests of the surrogate family (training/surrogate.py) and of its exact limit projection
(throwing.torchsim.LimitProjection). Tiny datasets and budgets."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from throwing import analytic, fileio
from throwing.errors import UserError
from throwing.spec import DEFAULT_SPEC
from throwing.torchsim import LimitProjection, TorchSim
from training import flow, generators, surrogate
from conftest import bad_cli, main_cli
from training.dataset import DataConfig, generate as make_dataset, load_dataset

TINY_FLOW = dataclasses.replace(flow.CONFIGS["flow-quick"], name="tiny-flow", transforms=2, hidden=32, batch_size=64,
                                epochs=2.0, sample_batch=32, sample_start=0.5, checkpoint_every=1e9)
TINY = dataclasses.replace(surrogate.CONFIGS["surrogate-quick"], name="tiny-surrogate", sample_counts=(1500, 500),
                           steps=150, batch_size=64, test_every=50, projection_iters=50,
                           checkpoint_every=1e9)


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    path = tmp_path_factory.mktemp("data") / "data.npz"
    make_dataset(DataConfig(size=400, seed=6), path, workers=1, progress=False)
    return path


@pytest.fixture(scope="module")
def base(data, tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "flow"
    flow.train(data, out, TINY_FLOW, progress=False, evaluate_after=False)
    return out


@pytest.fixture(scope="module")
def sur_run(data, base, tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "surrogate"
    cfg = dataclasses.replace(TINY, base=str(base))
    summary = surrogate.train(data, out, cfg, progress=False, evaluate_after=False)
    return out, summary, cfg


_cli, _bad = main_cli, bad_cli


def _sim(x):
    th, w = fileio.unflatten(np.asarray(x, dtype=np.float64), DEFAULT_SPEC)
    return analytic.simulate(th, w)


# ---------------------------------------------------------------- the exact projection
def test_projection_leaves_valid_motions_alone_and_fixes_every_limit(data):
    th, w, _, _ = load_dataset(data)
    x = torch.as_tensor(fileio.flatten(th, w))
    project = LimitProjection(dtype=torch.float64)
    # dataset throws are inside Table I with contact at t = 0: not moved at all (slack 0)
    assert torch.equal(project(x, slack=0.0), x)
    # pushed outside in every way: large weights (angles and speeds), tilted start (no contact)
    rng = np.random.default_rng(0)
    bad = x.clone()
    bad[:, 3:] *= torch.as_tensor(rng.uniform(1.0, 2.5, (len(x), 1)))
    third = len(x) // 3  # these start with the bowl facing down: psi0 = pi + 1 (mod 2 pi)
    psi0 = bad[:third, :3].sum(1) + DEFAULT_SPEC.bowl_normal_offset
    bad[:third, 0] += np.pi + 1 - torch.remainder(psi0, 2 * np.pi)
    before = _sim(bad.numpy())
    assert before["within_limits"].mean() < 0.5 and before["contact_at_start"].mean() < 0.9
    after = _sim(project(bad, slack=0.001, iters=50).numpy())  # far outside: more iterations
    assert after["within_limits"].all() and after["contact_at_start"].all()


def test_newton_layers_with_the_true_landing_land_on_target(data):
    # The family's layers with the simulator's own landing in place of the surrogate: the landing
    # error falls and Table I holds (what a perfect surrogate would give).
    th, w, landing, _ = load_dataset(data)
    x = torch.as_tensor(fileio.flatten(th, w))
    target = torch.as_tensor(np.clip(landing + np.random.default_rng(1).normal(0, 0.05, len(landing)), 0.8, 1.4))
    sim = TorchSim(dtype=torch.float64)
    true_landing = lambda m: sim(m[:, :3], m[:, 3:].reshape(len(m), 3, -1))["landing_x"]
    out = surrogate.layers(x, target, true_landing, LimitProjection(dtype=torch.float64), 3, 0.005, 0.001, 10)
    r = _sim(out.numpy())
    before = np.abs(landing - target.numpy())
    after = np.abs(np.where(r["released"], r["landing_x"], 0.0) - target.numpy())
    assert np.median(after) < 0.2 * np.median(before)
    assert r["within_limits"].all() and r["contact_at_start"].all()


# ---------------------------------------------------------------- the family
def test_surrogate_run_learns_the_landing_and_keeps_table_i(sur_run, base):
    out, summary, cfg = sur_run
    assert summary["done"] and summary["steps"] == cfg.steps
    for name in ("generator.pt", "base.pt", "state.pt", "config.json", "losses.csv", "losses.png",
                 "dataset_meta.json"):
        assert (out / name).exists(), name
    rows = np.genfromtxt(out / "losses.csv", delimiter=",", names=True)
    mae = rows["test_mae"][np.isfinite(rows["test_mae"])]
    assert len(mae) >= 2 and mae[-1] < mae[0]  # the held-out error falls
    gen = generators.load_generator(out)
    assert gen.family == "surrogate" and gen.latent_dim == 33 and gen.temperature == cfg.temperature
    z, t = generators.sample_inputs(300, 33, target_range=DEFAULT_SPEC.target_range, seed=3)
    th, w = gen.generate(z, t)
    r = analytic.simulate(th, w)
    # whatever the surrogate's accuracy, the last layer is the exact projection
    assert r["within_limits"].all() and r["contact_at_start"].all()
    # the interface: deterministic, scalar and per-row targets agree, the base's latent space
    th2, w2 = gen.generate(z, t)
    assert np.array_equal(th, th2) and np.array_equal(w, w2)
    a, b = gen.generate(z[:5], 1.1), gen.generate(z[:5], np.full(5, 1.1))
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    with pytest.raises(UserError, match="shape"):
        gen.generate(np.zeros((2, 34)), 1.0)
    # a temperature goes to the base, as for the corrector
    hot = generators.load_generator(out, temperature=1.2)
    assert hot.base.temperature == 1.2 and hot.name.endswith("@T1.2")


def test_surrogate_resume_is_identical(data, sur_run, tmp_path):
    full, summary, cfg = sur_run
    part = tmp_path / "part"
    surrogate.train(data, part, cfg, progress=False, max_steps=summary["steps"] // 2, evaluate_after=False)
    surrogate.train(data, part, cfg, resume=True, progress=False, evaluate_after=False)
    a = torch.load(full / "generator.pt", weights_only=True)["state_dict"]
    b = torch.load(part / "generator.pt", weights_only=True)["state_dict"]
    for k in a:
        assert torch.allclose(a[k], b[k], atol=1e-5), k
    with pytest.raises(UserError, match="another config"):
        surrogate.train(data, part, dataclasses.replace(cfg, hidden=16), resume=True, progress=False)


def test_surrogate_needs_a_flow_base(data, tmp_path):
    with pytest.raises(UserError, match="base distribution"):
        surrogate.train(data, tmp_path / "g", dataclasses.replace(TINY, base="cgan"), progress=False)
    assert not (tmp_path / "g" / "state.pt").exists()


def test_surrogate_through_the_cli_and_its_checkpoint_errors(data, base, sur_run, tmp_path):
    out = tmp_path / "cli"
    r = _cli("train", "--config", "surrogate-quick", "--data", data, "--out", out, "--base", base, "--epochs", 0.2,
             "--quiet")
    assert r.returncode == 0, r.stderr
    assert "surrogate surrogate-quick: 40/40 steps" in r.stdout and (out / "evaluation.json").exists()
    m = tmp_path / "m.npz"
    obj = torch.load(sur_run[0] / "generator.pt", weights_only=True)
    torch.save({k: v for k, v in obj.items() if k != "base"}, tmp_path / "nobase.pt")
    assert "base generator is missing" in _bad(["generate", "--checkpoint", tmp_path / "nobase.pt", "--n", 5,
                                                "--target", 1.0, "--out", m], m)
    base = torch.load(sur_run[0] / "base.pt", weights_only=True)
    # the base lives beside generator.pt: without it, or with another file there, nothing loads
    lone = tmp_path / "lone"
    lone.mkdir()
    torch.save(obj, lone / "generator.pt")
    assert "is missing" in _bad(["generate", "--checkpoint", lone, "--n", 5, "--target", 1.0, "--out", m], m)
    torch.save(dict(base, spec_fingerprint="0" * 16), lone / "base.pt")
    assert "sha256 differs" in _bad(["generate", "--checkpoint", lone, "--n", 5, "--target", 1.0, "--out", m], m)
    torch.save(dict(obj, base=dict(obj["base"], file="../base.pt")), tmp_path / "path.pt")
    assert "beside it" in _bad(["generate", "--checkpoint", tmp_path / "path.pt", "--n", 5, "--target", 1.0,
                                "--out", m], m)
    torch.save(dict(obj, base=dict(base, spec_fingerprint="0" * 16)), tmp_path / "basespec.pt")  # embedded
    assert "another task spec" in _bad(["generate", "--checkpoint", tmp_path / "basespec.pt", "--n", 5,
                                        "--target", 1.0, "--out", m], m)
    torch.save(dict(obj, base=obj), tmp_path / "nested.pt")
    assert "base must be a flow" in _bad(["generate", "--checkpoint", tmp_path / "nested.pt", "--n", 5,
                                          "--target", 1.0, "--out", m], m)
    torch.save(dict(obj, base=base, config=dict(obj["config"], newton_steps=10 ** 6)), tmp_path / "steps.pt")
    assert "settings" in _bad(["generate", "--checkpoint", tmp_path / "steps.pt", "--n", 5, "--target", 1.0,
                               "--out", m], m)
    (tmp_path / "junk.pt").write_bytes(b"not a checkpoint")
    _bad(["generate", "--checkpoint", tmp_path / "junk.pt", "--n", 5, "--target", 1.0, "--out", m], m)
    _bad(["train", "--config", "surrogate-quick", "--data", data, "--out", tmp_path / "x", "--base",
          tmp_path / "missing"], tmp_path / "x")
