"""Conformance of every shipped generator family to one interface (training.generators.GeneratorLike):
shapes, dtypes, determinism, the target range, limits, and a checkpoint round trip."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from throwing.spec import DEFAULT_SPEC
from training import generators

#: One shipped checkpoint per family.
BY_FAMILY = {"cwgan-gp": "default", "flow": "flow", "corrected": "flow-corrected", "surrogate": "flow-surrogate"}


def test_every_family_has_a_shipped_checkpoint_here():
    assert set(BY_FAMILY) == set(generators.FAMILIES)
    for name in BY_FAMILY.values():
        assert name in generators.shipped_names()


@pytest.fixture(scope="module", params=list(BY_FAMILY))
def gen(request):
    return generators.load_generator(BY_FAMILY[request.param])


def test_conforms_to_the_protocol(gen):
    assert isinstance(gen, generators.GeneratorLike)
    assert gen.family in generators.FAMILIES and gen.name in BY_FAMILY.values()
    assert isinstance(gen.latent_dim, int) and gen.latent_dim > 0 and gen.refine_steps == 0
    lo, hi = gen.target_range
    assert DEFAULT_SPEC.target_range[0] <= lo < hi <= DEFAULT_SPEC.target_range[1] + 1e-9


def test_shapes_dtypes_determinism(gen):
    z = np.random.default_rng(0).uniform(-1, 1, (17, gen.latent_dim))
    t = np.linspace(*gen.target_range, 17)
    th, w = gen.generate(z, t)
    assert th.shape == (17, 3) and w.shape == (17, 3, DEFAULT_SPEC.n_primitives)
    assert th.dtype == np.float64 and w.dtype == np.float64 and np.isfinite(th).all() and np.isfinite(w).all()
    th2, w2 = gen.generate(z, t)
    np.testing.assert_array_equal(th, th2)
    np.testing.assert_array_equal(w, w2)
    # batching changes a motion only by float32 rounding (the networks run in float32)
    th3, w3 = gen.generate(z, t, batch_size=5)
    np.testing.assert_allclose(th3, th, atol=2e-5)
    np.testing.assert_allclose(w3, w, atol=2e-5)
    # a scalar target is every row's
    a, _ = gen.generate(z[:3], 1.1)
    b, _ = gen.generate(z[:3], np.full(3, 1.1))
    np.testing.assert_array_equal(a, b)
    # empty input, empty output
    e, f = gen.generate(np.zeros((0, gen.latent_dim)), 1.0)
    assert e.shape == (0, 3) and f.shape == (0, 3, DEFAULT_SPEC.n_primitives)


def test_checkpoint_round_trip(gen, tmp_path):
    """The generator.pt dict read back by its family's from_checkpoint gives the same motions."""
    import importlib

    obj = generators.load_checkpoint_dict(gen.checkpoint)
    again = importlib.import_module(generators.FAMILIES[gen.family]).from_checkpoint(obj, gen.checkpoint, "cpu",
                                                                                      DEFAULT_SPEC)
    z = np.random.default_rng(2).uniform(-1, 1, (9, gen.latent_dim))
    np.testing.assert_array_equal(again.generate(z, 1.2)[1], gen.generate(z, 1.2)[1])


def test_bad_inputs_are_refused(gen):
    from throwing.errors import UserError

    with pytest.raises(UserError, match="shape"):
        gen.generate(np.zeros((2, gen.latent_dim + 1)), 1.0)
    with pytest.raises(UserError, match="finite"):
        gen.generate(np.full((2, gen.latent_dim), np.nan), 1.0)
    with pytest.raises(UserError, match="target"):
        gen.generate(np.zeros((2, gen.latent_dim)), 100.0)


def test_refinement_is_a_property_of_the_loaded_generator(gen):
    refined = generators.load_generator(gen.name, refine_steps=2)
    assert refined.refine_steps == 2 and isinstance(refined, generators.GeneratorLike)
    torch.manual_seed(0)
    z = np.random.default_rng(3).uniform(-1, 1, (4, gen.latent_dim))
    np.testing.assert_array_equal(refined.generate(z, 1.0)[1], refined.generate(z, 1.0)[1])
