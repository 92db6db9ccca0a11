"""The generator interface: what search, evaluation, coverage and refinement see of a generator.

Every family (the paper's cWGAN-GP in :mod:`training.cgan`, the conditional normalizing flow in
:mod:`training.flow`, the dataset stand-in in :mod:`search.standin`) offers the same three things:

- ``latent_dim`` -- d, the dimension of the latent z, always sampled as z ~ U[-1, 1]^d;
- ``target_range`` -- (lo, hi) [m], the flying distances it was trained on;
- ``generate(z (N, d), target (N,) or scalar [m]) -> theta_init (N, 3), weights (N, 3, J)``,
  float64 numpy, deterministic.

A family maps z ~ U[-1, 1]^d onto its own latent distribution (the flow: a standard normal by
the inverse normal CDF), so the paper's tanh-bounded CMA-ES search and the coverage battery
treat every family alike. :class:`Generator` adds what is common to the trained families:
checkpoint metadata, the optional landing refinement (beyond the paper), and batching.

Checkpoints are ``generator.pt`` files (a RUN_DIR holding one works too) of kind
``throwing-generator`` with a ``family`` field, loaded with ``weights_only=True``; the shipped
ones live in ``training/checkpoints/NAME`` and every ``--checkpoint`` takes their names.

One job per module, every name importable from here:

- :mod:`.registry` -- the families (``FAMILIES``, ``register_family``, ``family_loader``);
- :mod:`.base` -- the Protocol ``GeneratorLike``, the base classes ``Generator`` and ``OnBase``,
  the checks of their options;
- :mod:`.checkpoints` -- shipped names, resolving a checkpoint to its file, what a checkpoint
  must hold;
- :mod:`.loading` -- ``load_generator``, ``from_dict``, ``lazy_generator``, ``load_base``;
- :mod:`.refinement` -- landing refinement (``refine``, ``landing_steps``);
- :mod:`.device` -- ``pick_device``;
- :mod:`.inputs` -- ``sample_inputs``, ``check_targets``.

Nothing here imports torch until a generator is loaded, refined or checked.
"""

from __future__ import annotations

from throwing.errors import UserError

from .base import Generator, GeneratorLike, OnBase, check_name, check_refine_steps, check_spec, check_temperature
from .checkpoints import (CHECKPOINT_DIR, DEFAULT_NAME, GENERATOR_FILE, MAX_ARCH_LAYERS, MAX_ARCH_SIZE, RENAMED,
                          SHIPPED, STATE_FILE, canonical_name, check_architecture_size, check_checkpoint_fields, checkpoint_files,
                          load_checkpoint_dict, resolve_checkpoint, shipped_names)
from .device import pick_device
from .inputs import check_targets, sample_inputs
from .loading import LazyGenerator, from_dict, lazy_generator, load_base, load_generator
from .refinement import REFINE_MAX_STEP, REFINE_STEP_EVALUATIONS, landing_steps, refine
from .registry import FAMILIES, FLOW_FAMILIES, check_families, family_loader, family_module, register_family

__all__ = ["CHECKPOINT_DIR", "DEFAULT_NAME", "FAMILIES", "FLOW_FAMILIES", "GENERATOR_FILE", "MAX_ARCH_LAYERS",
           "MAX_ARCH_SIZE", "REFINE_MAX_STEP", "REFINE_STEP_EVALUATIONS", "RENAMED", "SHIPPED", "STATE_FILE",
           "canonical_name", "Generator", "GeneratorLike", "LazyGenerator", "OnBase", "UserError",
           "check_architecture_size", "check_checkpoint_fields", "check_families", "check_name",
           "check_refine_steps", "check_spec", "check_targets", "check_temperature", "checkpoint_files",
           "family_loader", "family_module", "from_dict", "landing_steps", "lazy_generator", "load_base",
           "load_checkpoint_dict", "load_generator", "pick_device", "refine", "register_family",
           "resolve_checkpoint", "sample_inputs", "shipped_names"]
