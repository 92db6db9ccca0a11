"""Tests of the conditional-flow family (training/flow.py) and of the generator interface that
every family implements (training/generators.py). Tiny datasets and budgets."""

from __future__ import annotations

import dataclasses
import os

import numpy as np
import pytest
import torch

from throwing import analytic, fileio
from throwing.errors import UserError
from throwing.spec import DEFAULT_SPEC
from training import cgan, corrector, flow, generators
from conftest import bad_cli, main_cli
from training.dataset import DataConfig, generate as make_dataset

TINY = dataclasses.replace(flow.CONFIGS["flow-quick"], name="tiny-flow", transforms=2, hidden=32, batch_size=64,
                           epochs=3.0, sample_batch=32, sample_start=0.3, checkpoint_every=1e9)
TINY_CORR = dataclasses.replace(corrector.CONFIGS["corrected-quick"], name="tiny-corr", epochs=20.0, batch_size=64,
                                base_temperature=1.0, temperature=None, checkpoint_every=1e9)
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


@pytest.fixture(scope="module")
def corr_run(data, run, tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "corrected"
    cfg = dataclasses.replace(TINY_CORR, base=str(run[0]))
    summary = corrector.train(data, out, cfg, progress=False, evaluate_after=False)
    return out, summary, cfg


_cli, _bad = main_cli, bad_cli


# ---------------------------------------------------------------- the interface, for every family
def _families(run, gan_run, corr_run, data):
    from search.standin import from_dataset

    return {"flow": generators.load_generator(run[0]), "cwgan-gp": generators.load_generator(gan_run),
            "corrected": generators.load_generator(corr_run[0]), "standin": from_dataset(data, latent_dim=3)}


def test_every_family_implements_the_interface(run, gan_run, corr_run, data):
    for name, gen in _families(run, gan_run, corr_run, data).items():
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
    with pytest.raises(UserError, match="already holds a run; pass `resume`"):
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


def test_a_finished_run_ends_with_its_evaluation(data, tmp_path):
    # corrected-quick on 480 throws is one step; the run then evaluates itself into RUN_DIR.
    r = _cli("train", "--data", data, "--out", tmp_path / "r", "--config", "corrected-quick", "--quiet")
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "r" / "evaluation.json").is_file()
    assert "mean error" in r.stdout


@pytest.mark.parametrize("which", ["tiny", "shipped"])
def test_the_fast_inverse_is_zukos(run, which):
    # training/flow_sampler.py computes the sampling direction pass by pass; it must give zuko's numbers.
    gen = generators.load_generator(run[0] if which == "tiny" else "flow")
    assert gen.fast_inverse is not None
    rng = np.random.default_rng(3)
    z, t = rng.uniform(-1, 1, (300, gen.latent_dim)), rng.uniform(0.8, 1.4, 300)
    fast = gen.motion_vectors(z, t)
    gen.fast_inverse = None
    slow = gen.motion_vectors(z, t)
    assert np.isfinite(fast).all()
    np.testing.assert_allclose(fast, slow, rtol=0, atol=1e-4 * np.abs(slow).max())


def test_shipped_generators_load():
    names = generators.shipped_names()
    assert generators.DEFAULT_NAME in names
    for name in names:
        gen = generators.load_generator(name)
        assert gen.name == name
        th, _ = gen.generate(np.zeros((2, gen.latent_dim)), 1.2)
        assert fileio.flatten(th, np.zeros((2, 3, 10))).shape == (2, 33)


# ---------------------------------------------------------------- the corrector (family "corrected")
def _landing_error(gen, z, target):
    th, w = gen.generate(z, target)
    r = analytic.simulate(th, w)
    return float(np.mean(np.abs(np.where(r["released"], r["landing_x"], 0.0) - target)))


def test_corrector_starts_as_its_base_and_lowers_the_landing_error(run, corr_run):
    out, summary, cfg = corr_run
    assert summary["done"] and (out / "generator.pt").exists() and (out / "losses.png").exists()
    base = generators.load_generator(run[0], temperature=1.0)
    gen = generators.load_generator(out)
    assert gen.family == "corrected" and gen.latent_dim == base.latent_dim == 33
    z, t = generators.sample_inputs(400, 33, target_range=DEFAULT_SPEC.target_range, seed=3)
    # a fresh corrector is the identity (its last layer starts at zero)
    fresh = corrector.Correction(corrector.build_net(cfg.architecture()), gen.model.mean.numpy(),
                                 gen.model.std.numpy(), gen.target_range)
    x = torch.as_tensor(base.motion_vectors(z, t), dtype=torch.float32)
    with torch.no_grad():
        assert torch.allclose(fresh.correct(x, torch.as_tensor(t, dtype=torch.float32)), x, atol=1e-5)
    # trained, it lands the same latent points closer to their targets
    assert _landing_error(gen, z, t) < 0.8 * _landing_error(base, z, t)


def test_corrector_refinement_target_pulls_towards_the_refined_throw(run, data, tmp_path):
    # refine_weight > 0 (off by default): C also regresses onto the base sample after Gauss-Newton
    # steps; trained on that term alone, it moves the base's throws towards their refined versions.
    cfg = dataclasses.replace(TINY_CORR, base=str(run[0]), consistency_weight=0.0, validity_weight=0.0,
                              anchor_weight=0.0, data_weight=0.0, refine_weight=10.0, refine_steps=2)
    corrector.train(data, tmp_path / "r", cfg, progress=False, evaluate_after=False)
    gen = generators.load_generator(tmp_path / "r")
    base = generators.load_generator(run[0], temperature=1.0)
    z, t = generators.sample_inputs(200, 33, target_range=DEFAULT_SPEC.target_range, seed=4)
    x = base.motion_vectors(z, t)
    target = generators.refine(x, t, 2)
    std = gen.model.std.numpy()
    before = np.mean(np.sum(((x - target) / std) ** 2, 1))
    after = np.mean(np.sum(((gen.motion_vectors(z, t) - target) / std) ** 2, 1))
    assert after < 0.9 * before  # with the term off, C stays zero and after == before


def test_corrector_temperature_goes_to_its_base(corr_run, gan_run, data, tmp_path):
    out, _, cfg = corr_run
    a = generators.load_generator(out, temperature=0.5)
    assert a.temperature == a.base.temperature == 0.5 and a.name.endswith("@T0.5")
    z = np.random.default_rng(0).uniform(-1, 1, (20, 33))
    b = generators.load_generator(out, temperature=0.9)
    assert not np.array_equal(a.generate(z, 1.0)[0], b.generate(z, 1.0)[0])
    # a cWGAN-GP base has no temperature
    with pytest.raises(UserError, match="temperature"):
        corrector.train(data, tmp_path / "g", dataclasses.replace(cfg, base=str(gan_run), base_temperature=0.7),
                        progress=False)
    assert not (tmp_path / "g").exists()


def test_corrector_resume_is_identical(data, corr_run, tmp_path):
    full, summary, cfg = corr_run
    part = tmp_path / "part"
    corrector.train(data, part, cfg, progress=False, max_steps=summary["steps"] // 2, evaluate_after=False)
    corrector.train(data, part, cfg, resume=True, progress=False, evaluate_after=False)
    a = torch.load(full / "generator.pt", weights_only=True)["state_dict"]
    b = torch.load(part / "generator.pt", weights_only=True)["state_dict"]
    for k in a:
        assert torch.allclose(a[k], b[k], atol=1e-5), k
    with pytest.raises(UserError, match="another config"):
        corrector.train(data, part, dataclasses.replace(cfg, data_weight=1.0), resume=True, progress=False)


def test_corrector_checkpoint_errors(corr_run, tmp_path):
    out, _, _ = corr_run
    m = tmp_path / "m.npz"
    obj = torch.load(out / "generator.pt", weights_only=True)
    torch.save({k: v for k, v in obj.items() if k != "base"}, tmp_path / "nobase.pt")
    assert "base generator is missing" in _bad(["generate", "--checkpoint", tmp_path / "nobase.pt", "--n", 5,
                                                "--target", 1.0, "--out", m], m)
    torch.save(dict(obj, base=dict(obj["base"], spec_fingerprint="0" * 16)), tmp_path / "basespec.pt")
    assert "another task spec" in _bad(["generate", "--checkpoint", tmp_path / "basespec.pt", "--n", 5,
                                        "--target", 1.0, "--out", m], m)
    torch.save(dict(obj, base=obj), tmp_path / "nested.pt")  # a corrector as the base of a corrector
    assert "base must be one of" in _bad(["generate", "--checkpoint", tmp_path / "nested.pt", "--n", 5,
                                          "--target", 1.0, "--out", m], m)
    torch.save(dict(obj, architecture=dict(obj["architecture"], hidden=7)), tmp_path / "arch.pt")
    assert "architecture" in _bad(["generate", "--checkpoint", tmp_path / "arch.pt", "--n", 5, "--target", 1.0,
                                   "--out", m], m)
