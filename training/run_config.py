"""The base of every training family's config: the fields the training loop reads, declared once.

Each family's config (``TrainConfig``, ``FlowConfig``, ``CorrectorConfig``, ``SurrogateConfig``)
is a frozen dataclass derived from :class:`RunConfig`. A family redeclares a shared field where
its default (or what the field means for it) differs; the others it inherits.

A config is saved (RUN_DIR/config.json, generator.pt, state.pt) as :func:`saved_dict`: the
family's own declarations first, in the order of its class body, then the shared fields it does
not redeclare. That is the order of every config.json written so far, so a run's files stay the
same bytes (dataclass inheritance alone would put the shared fields first).
"""

from __future__ import annotations

import dataclasses
import inspect
from dataclasses import dataclass


def saved_order(cls) -> list[str]:
    """The field names of a config dataclass in their saved order: the fields each class of its
    MRO declares in its own body, the most derived class first."""
    names = {f.name for f in dataclasses.fields(cls)}
    order = []
    for klass in cls.__mro__:
        for name in inspect.get_annotations(klass):
            if name in names and name not in order:
                order.append(name)
    return order


def saved_dict(config) -> dict:
    """``dataclasses.asdict(config)`` in the saved order (:func:`saved_order`); for a dataclass
    without a base, the same dict as ``asdict``."""
    values = dataclasses.asdict(config)
    return {name: values[name] for name in saved_order(type(config))}


@dataclass(frozen=True)
class RunConfig:
    """The hyperparameters every training family has (stored in RUN_DIR/config.json)."""

    name: str = "run"
    """Name of the config (unique across the families: ``throwing train --config NAME``)."""
    hidden: int = 256
    """Width of the hidden layers."""
    depth: int = 2
    """Number of hidden layers."""
    epochs: float = 1.0
    """Passes over the training set (what ``throwing train --epochs`` sets)."""
    batch_size: int = 1024
    """Samples per optimiser step."""
    lr: float = 1e-3
    """Adam learning rate (at the start, where it follows a schedule)."""
    seed: int = 0
    """Seed of every random draw of the run: initialisation, batches, latents and samples."""
    checkpoint_every: float = 30.0
    """Seconds between checkpoints (and always at the end)."""
    explode_threshold: float = 1e6
    """A loss whose magnitude exceeds this (or is NaN/inf) stops the run."""

    def total_steps(self, n_data: int) -> int:
        """Optimiser steps of a run on `n_data` training throws: floor(epochs * N / batch_size), at least 1."""
        return max(1, int(self.epochs * n_data / self.batch_size))

    def to_dict(self) -> dict:
        """The config as it is saved (:func:`saved_dict`)."""
        return saved_dict(self)
