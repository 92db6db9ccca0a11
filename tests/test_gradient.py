"""Gradient-guided latent search (search.gradient): budgets counted as documented, deterministic,
differentiable paths of the generator families, and the command line."""

import json

import numpy as np
import pytest

from search import engine
from throwing import cells as cell_defs, situation as situations
from search.gradient import gradient_search
from throwing import situation as S
from throwing.errors import UserError

FENCE = S.from_dict({"name": "fence", "box": [{"x": [0.85, 0.90], "z": [0.0, 0.75]}]})


@pytest.fixture(scope="module")
def gen():
    from training.generators import load_generator

    return load_generator(None)


def test_counts_and_determinism(gen):
    cell = cell_defs.cell_situation(FENCE)
    ev = engine.Evaluator(cell, 1.0)
    a = gradient_search(gen, ev, seed=3, max_evaluations=64 + 4 * 48, popsize=16)
    b = gradient_search(gen, ev, seed=3, max_evaluations=64 + 4 * 48, popsize=16)
    # the first population (64, 1 each), then steps of 16 candidates x 3 simulated motions
    assert a.evaluations <= 64 + 4 * 48 and (a.evaluations - 64) % 48 == 0
    assert a.updates == (a.evaluations - 64) // 48
    assert a.evaluations == b.evaluations and a.objective == b.objective
    np.testing.assert_array_equal(a.weights, b.weights)
    # the returned motion is what the backend judged
    f, terms, landing, valid, _ = ev(a.theta_init, a.weights)
    assert f[0] == pytest.approx(a.objective) and landing[0] == pytest.approx(a.landing_x)
    assert a.solved == bool(f[0] <= 0 and valid[0])


def test_a_deadline_stops_the_descent(gen):
    """The service's time limit: past the deadline no step starts (the gradient method ignored it, so a
    worker ran on until it was replaced as hung)."""
    import time

    ev = engine.Evaluator(cell_defs.cell_situation(FENCE), 1.0)
    r = gradient_search(gen, ev, seed=3, max_evaluations=64 + 40 * 48, popsize=16, deadline=time.perf_counter())
    assert r.solved or (r.stop_reason == "time limit" and r.updates == 0 and r.evaluations == 64)


def test_the_descent_lowers_the_objective(gen):
    cell = cell_defs.cell_situation(FENCE)
    ev = engine.Evaluator(cell, 1.0)
    r = gradient_search(gen, ev, seed=0, max_evaluations=64 + 30 * 48)
    h = r.history["best"]
    assert r.solved or h[-5:].min() < h[0]


def test_an_easy_cell_is_solved_in_the_first_population(gen):
    ev = engine.Evaluator(cell_defs.cell_situation(S.load("l1")), 1.0)
    r = gradient_search(gen, ev, seed=0, max_evaluations=6400)
    assert r.solved and r.evaluations == 64 and abs(r.landing_x - 1.0) <= cell_defs.WINDOW


def test_bad_arguments(gen):
    ev = engine.Evaluator(FENCE, 1.0)
    with pytest.raises(UserError, match="budget"):
        gradient_search(gen, ev, max_evaluations=70)
    with pytest.raises(UserError, match="rule"):
        gradient_search(gen, ev, rule="nope")


@pytest.mark.parametrize("name", ["cgan", "flow"])
def test_torch_motions_equal_generate(name):
    torch = pytest.importorskip("torch")
    from training.generators import load_generator

    g = load_generator(name)
    z = np.random.default_rng(0).uniform(-1, 1, (8, g.latent_dim))
    zt = torch.tensor(z, dtype=torch.float32, requires_grad=True)
    x = g.torch_motions(zt, torch.full((8,), 1.0))
    th, w = g.generate(z, 1.0)
    np.testing.assert_allclose(x.detach().numpy()[:, :3], th, atol=1e-4)
    x.sum().backward()
    assert torch.isfinite(zt.grad).all() and zt.grad.abs().sum() > 0


def test_cli_gradient_and_basket_default_target(cli):
    r = cli("search", "--situation", "clutter/basket_105_low", "--method", "gradient", "--quiet", "--json",
            "--no-verify", check=None)
    assert r.returncode in (0, 1), r.stderr
    out = json.loads(r.stdout)
    assert out["target"] == pytest.approx(1.10) and out["evaluations"] >= 64
    r = cli("search", "--situation", "l1", "--quiet")
    assert r.returncode == 2 and "--target is required" in r.stderr
