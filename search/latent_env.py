"""``throwing/ThrowLatent-v0``: Throw-v0 with the action in a generator's latent space.

The action is the latent z in ``Box(-1, 1, (d,), float32)`` of a trained generator G (default:
the default shipped one); the thrown motion is G(z, target), the paper's search space (there
z = tanh(y) of the CMA-ES variable y), opened to any agent. Observation, reward, info and the
vector version: as :mod:`throwing.envs.throw`; a reset draws the target from the generator's
target range.

This module is glue, like the command line: it loads generators from :mod:`training` (lazily,
on construction) and runs them as :mod:`search.engine` does; the core of ``throwing`` never
imports either.
"""

from __future__ import annotations

import functools

import numpy as np
from gymnasium import spaces

from throwing.errors import UserError
from throwing.spec import DEFAULT_SPEC, TaskSpec
from throwing.envs.throw import ThrowEnv, ThrowVectorEnv


@functools.lru_cache(maxsize=8)
def _load(name, refine_steps):
    from training.generators import load_generator

    return load_generator(name, device="cpu", refine_steps=refine_steps)


def resolve_generator(generator=None, refine_steps: int = 0):
    """A generator object: None (the default shipped one), a shipped name, a RUN_DIR or a
    generator.pt path (loaded once per process), or an object with ``latent_dim``,
    ``target_range`` and ``generate(z, target)`` (used as it is)."""
    if generator is None or isinstance(generator, str) or hasattr(generator, "__fspath__"):
        return _load(None if generator is None else str(generator), int(refine_steps))
    for attr in ("latent_dim", "target_range", "generate"):
        if not hasattr(generator, attr):
            raise UserError(f"generator must be a name, a path or an object with {attr}")
    return generator


class LatentDecoder:
    """Action z (N, d) in [-1, 1] and targets (N,) -> G(z, target): theta_init, weights."""

    def __init__(self, generator, spec: TaskSpec = DEFAULT_SPEC):
        self.generator, self.spec = generator, spec
        d = int(generator.latent_dim)
        self.action_space = spaces.Box(-1.0, 1.0, (d,), dtype=np.float32)
        lo, hi = (float(v) for v in generator.target_range)
        slo, shi = spec.target_range
        self.target_range = (max(lo, slo), min(hi, shi))

    def __call__(self, actions, targets):
        from search.engine import torch_threads

        from throwing import fileio

        d = self.action_space.shape[0]
        z = np.clip(np.asarray(actions, dtype=np.float64).reshape(-1, d), -1.0, 1.0)
        with torch_threads(1):  # as the search runs the generator: torch's threads only add overhead here
            th, w = self.generator.generate(z, np.asarray(targets, dtype=np.float64))
        return fileio.check_motions(th, w, self.spec, where="generator output")


class ThrowLatentEnv(ThrowEnv):
    """``throwing/ThrowLatent-v0``.

    Args: generator: see :func:`resolve_generator` (default: the default shipped generator);
    refine_steps: landing-refinement steps of a loaded generator (beyond the paper; default 0);
    other keywords: as :class:`throwing.envs.throw.ThrowEnv`.
    """

    def __init__(self, generator=None, refine_steps: int = 0, **kwargs):
        self._generator = resolve_generator(generator, refine_steps)
        super().__init__(**kwargs)

    def _make_decoder(self, spec):
        return LatentDecoder(self._generator, spec)


class ThrowLatentVectorEnv(ThrowVectorEnv):
    """N ``ThrowLatent-v0`` environments: one batched generator call and one batched backend
    call per step. They equal N single environments up to the float rounding of the generator's
    batched forward pass (N rows at once instead of one)."""

    single_env_class = ThrowLatentEnv
