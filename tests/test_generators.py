"""Conformance of every shipped generator family to one interface (training.generators.GeneratorLike):
shapes, dtypes, determinism, the target range, limits, and a checkpoint round trip."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from throwing.spec import DEFAULT_SPEC
from training import generators

#: One shipped checkpoint per family.
BY_FAMILY = {"cwgan-gp": "cgan", "flow": "flow", "corrected": "flow-corrected", "surrogate": "flow-surrogate"}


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
    obj = generators.load_checkpoint_dict(gen.checkpoint)
    again = generators.family_loader(gen.family)(obj, gen.checkpoint, "cpu", DEFAULT_SPEC)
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


def test_options_are_constructor_arguments_and_immutable(gen):
    """name, refine_steps and temperature are fixed at construction; replace() makes another
    generator (sharing the networks) and leaves this one as it was."""
    for option in generators.Generator.OPTIONS:
        with pytest.raises(AttributeError):
            setattr(gen, option, getattr(gen, option))
    renamed = gen.replace(name="other", refine_steps=1)
    assert (renamed.name, renamed.refine_steps) == ("other", 1) and (gen.name, gen.refine_steps) == (gen.name, 0)
    with pytest.raises(generators.UserError, match="unknown options"):
        gen.replace(latent_dim=3)
    z = np.random.default_rng(4).uniform(-1, 1, (6, gen.latent_dim))
    before = gen.generate(z, 1.1)[1]
    if gen.temperature is None:  # no base distribution: a temperature is refused, here and by the loader
        with pytest.raises(Exception, match="base distribution"):
            gen.replace(temperature=0.9)
        with pytest.raises(Exception, match="base distribution"):
            generators.load_generator(gen.name, temperature=0.9)
    else:
        hot = gen.replace(temperature=2 * gen.temperature)
        assert hot.temperature == 2 * gen.temperature and hot.name == gen.name
        assert not np.allclose(hot.generate(z, 1.1)[1], before)
        loaded = generators.load_generator(gen.name, temperature=2 * gen.temperature)
        assert loaded.name == f"{gen.name}@T{2 * gen.temperature:g}"
        np.testing.assert_array_equal(loaded.generate(z, 1.1)[1], hot.generate(z, 1.1)[1])
    np.testing.assert_array_equal(gen.generate(z, 1.1)[1], before)  # the original is untouched


def test_the_registry_loads_families_lazily_and_refuses_unknown_ones(monkeypatch):
    from throwing.errors import UserError

    assert all(":" in entry for entry in generators.FAMILIES.values())
    monkeypatch.setattr(generators.registry, "FAMILIES", dict(generators.FAMILIES))
    with pytest.raises(UserError, match="unknown generator family 'nope'"):
        generators.family_loader("nope")
    with pytest.raises(ValueError, match="module:function"):
        generators.register_family("mine", "no_colon")
    generators.register_family("mine", "training.flow:from_checkpoint")
    assert generators.family_loader("mine") is generators.family_loader("flow")
    obj = generators.load_checkpoint_dict(generators.resolve_checkpoint("flow"))
    with pytest.raises(UserError, match="allowed here: cwgan-gp"):
        generators.from_dict(obj, "x", families=("cwgan-gp",))
