"""The cWGAN-GP ablation (issue 20): every architecture option trains, round-trips through a
checkpoint and keeps the paper's losses; TensorBoard files are written and readable; the
ablation runner resumes, measures and ranks. Tiny budgets only."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

from throwing.errors import UserError
from training import ablation, cgan, generators, runs
from training.dataset import DataConfig, generate as make_dataset

TINY = dataclasses.replace(cgan.CONFIGS["quick-paper"], name="tiny", hidden=16, depth=2, batch_size=64,
                           epochs=1.0, checkpoint_every=1e9)

OPTIONS = {
    "bn-g": {"g_norm": "batch"},
    "every": {"cond_every_layer": True},
    "projection": {"critic": "projection"},
    "spectral": {"critic_norm": "spectral"},
    "layer": {"critic_norm": "layer"},
    "raw": {"cond_encoding": "raw"},
    "standardised": {"cond_encoding": "standardised"},
    "fourier": {"cond_encoding": "fourier", "cond_every_layer": True},
    "linear": {"output": "linear"},
    "ttur": {"lr_critic": 4e-4},
}


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    path = tmp_path_factory.mktemp("data") / "data.npz"
    make_dataset(DataConfig(size=400, seed=5), path, workers=1, progress=False)
    return path


@pytest.mark.parametrize("name", list(OPTIONS))
def test_each_option_trains_and_round_trips(name, data, tmp_path):
    cfg = dataclasses.replace(TINY, **OPTIONS[name])
    out = tmp_path / name
    summary = cgan.train(data, out, cfg, progress=False, evaluate_after=False)
    assert summary["done"] and summary["steps"] == cfg.total_steps(400)
    gen = generators.load_generator(out)
    obj = torch.load(out / "generator.pt", weights_only=True)
    for key, value in OPTIONS[name].items():
        if key in cgan.ARCH_DEFAULTS or key == "output":
            assert obj["architecture"][key] == value
    z = np.random.default_rng(0).uniform(-1, 1, (6, gen.latent_dim))
    th, w = gen.generate(z, np.linspace(0.8, 1.4, 6))
    assert th.shape == (6, 3) and np.isfinite(w).all()
    # the condition changes the motion (it reaches G through the chosen encoding)
    th2, _ = gen.generate(z, np.full(6, 1.4))
    assert not np.allclose(th, th2)
    # a second load gives the same motions (eval mode: batch norm uses its running statistics)
    again = generators.load_generator(out / "generator.pt")
    np.testing.assert_array_equal(again.generate(z, 1.1)[0], gen.generate(z, 1.1)[0])
    if cfg.output == "tanh":
        lo, hi = np.asarray(gen.meta["lo"]), np.asarray(gen.meta["hi"])
        assert (th >= lo[:3] - 1e-5).all() and (th <= hi[:3] + 1e-5).all()
    else:  # the box stays the data's; G's own normalisation travels beside it
        assert "norm_lo" in obj and obj["lo"] != obj["norm_lo"]


def test_paper_era_checkpoints_keep_their_keys():
    """Without ablation options the networks are the ones every shipped checkpoint was saved from."""
    arch = cgan.CONFIGS["paper"].architecture()
    assert not set(cgan.ARCH_DEFAULTS) & set(arch)
    G, D = cgan.build_networks(arch, np.zeros(33), np.ones(33), (0.8, 1.4))
    assert {"net.0.weight", "lo", "hi", "target_range"} <= set(G.state_dict())
    shipped = generators.load_generator("paper")  # loads strictly: same keys and shapes
    assert shipped.latent_dim == 8


def test_projection_critic_uses_the_condition_by_inner_product():
    arch = dict(cgan.CONFIGS["quick-paper"].architecture(), critic="projection", hidden=8, depth=1)
    _, D = cgan.build_networks(arch, np.zeros(33), np.ones(33), (0.8, 1.4))
    u, c = torch.randn(5, 33), torch.randn(5, 1)
    phi = D.net(u, u[:, :0])
    want = D.head(phi).squeeze(1) + (D.embed(c) * phi).sum(1)
    assert torch.allclose(D(u, c), want)
    with torch.no_grad():
        D.embed.weight.zero_()
    assert torch.allclose(D(u, c), D(u, -c))  # without the embedding the condition is ignored


def test_spectral_norm_bounds_every_layer():
    arch = dict(cgan.CONFIGS["quick-paper"].architecture(), critic_norm="spectral", hidden=16, depth=2)
    _, D = cgan.build_networks(arch, np.zeros(33), np.ones(33), (0.8, 1.4))
    for _ in range(20):  # power iterations settle in training mode
        D(torch.randn(8, 33), torch.randn(8, 1))
    D.eval()
    for m in D.modules():
        if isinstance(m, torch.nn.Linear):
            assert torch.linalg.matrix_norm(m.weight, ord=2) < 1.05


def test_fourier_features_are_bounded_and_distinct():
    arch = dict(cgan.CONFIGS["quick-paper"].architecture(), cond_encoding="fourier", fourier_features=3)
    G, _ = cgan.build_networks(arch, np.zeros(33), np.ones(33), (0.8, 1.4))
    e = G.condition(torch.linspace(0.8, 1.4, 7))
    assert e.shape == (7, 7) and e.abs().max() <= 1 + 1e-6
    assert torch.allclose(e[:, 0], torch.linspace(-1, 1, 7), atol=1e-6)


def test_unknown_option_is_one_line_error(data, tmp_path):
    with pytest.raises(UserError, match="critic_norm must be one of"):
        cgan.train(data, tmp_path / "x", dataclasses.replace(TINY, critic_norm="batch"), progress=False)
    with pytest.raises(UserError, match="projection critic"):
        cgan.train(data, tmp_path / "y", dataclasses.replace(TINY, critic="projection", pack=4), progress=False)
    assert not (tmp_path / "x").exists() or not any((tmp_path / "x").iterdir())


@pytest.mark.skipif(not runs.tensorboard_available(), reason="the optional package tensorboard is not installed")
def test_tensorboard_files_are_written_readable_and_resume_cleanly(data, tmp_path):
    cfg = dataclasses.replace(TINY, epochs=2.4, batch_size=16)  # 12 steps
    out = tmp_path / "tb-run"
    cgan.train(data, out, cfg, progress=False, max_steps=5, evaluate_after=False)
    cgan.train(data, out, cfg, resume=True, progress=False, evaluate_after=False)
    scalars = runs.read_scalars(out / "tb")
    for tag in ("loss/loss_d", "loss/loss_g", "loss/wasserstein", "heldout/mean_error_pct", "heldout/valid_pct",
                "heldout/critic_gap_condition", "heldout/critic_gap_generated"):
        assert tag in scalars, tag
    steps, values = scalars["loss/wasserstein"]
    assert list(steps) == [10] and np.isfinite(values).all()
    held_steps, held = scalars["heldout/mean_error_pct"]
    assert 12 in held_steps and 5 in held_steps and ((held >= 0) & np.isfinite(held)).all()
    # the values are the CSV's
    csv_rows = (out / "losses.csv").read_text().splitlines()
    w10 = float(csv_rows[10].split(",")[cgan.CSV_FIELDS.index("wasserstein")])
    assert values[0] == pytest.approx(w10, rel=1e-5, abs=1e-6)


def test_ablation_runner_measures_ranks_and_skips_finished(data, tmp_path, monkeypatch):
    monkeypatch.setitem(cgan.CONFIGS, "abl-base", dataclasses.replace(TINY, name="abl-base"))
    monkeypatch.setitem(cgan.CONFIGS, "abl-projection", dataclasses.replace(TINY, name="abl-projection",
                                                                            critic="projection"))
    out = tmp_path / "abl"
    results = ablation.run(["abl-base", "abl-projection"], data, data, out, n_eval=50, n_coverage=40,
                           progress=False)
    assert set(results) == {"abl-base", "abl-projection"}
    saved = json.loads((out / ablation.RESULTS).read_text())
    assert saved["abl-projection"]["changes"] == {"critic": "projection"}
    for r in saved.values():
        assert 0 <= r["valid_pct"] <= 100 and r["mean_error_pct"] >= 0
        assert r["condition_corr"] is None or -1 <= r["condition_corr"] <= 1
        for k in ("critic_gap_generated", "critic_gap_condition", "critic_gap_noise3"):
            assert isinstance(r[k], float)
    md = (out / ablation.TABLE).read_text().splitlines()
    ranked = [line.split("|")[2].strip() for line in md[2:]]
    errors = [saved[n]["mean_error_pct"] for n in ranked]
    assert errors == sorted(errors)
    mtime = (out / "abl-base" / "generator.pt").stat().st_mtime_ns
    ablation.run(["abl-base"], data, data, out, n_eval=50, n_coverage=40, progress=False)
    assert (out / "abl-base" / "generator.pt").stat().st_mtime_ns == mtime  # finished: not retrained


def test_ablation_cli_refuses_bad_input(cli, tmp_path):
    r = cli("ablation", "--data", tmp_path / "missing.npz", "--heldout", tmp_path / "m.npz",
            "--out-dir", tmp_path / "o")
    assert r.returncode == 2 and "does not exist" in r.stderr and len(r.stderr.strip().splitlines()) == 1
    r = cli("ablation", "--data", "x", "--heldout", "y", "--out-dir", tmp_path / "o", "--variants", "abl-nope")
    assert r.returncode == 2 and "unknown variant abl-nope" in r.stderr
    assert not (tmp_path / "o").exists()
