"""The dataset as a training run sees it: its motions loaded and checked, and the shuffled batches.

Shapes: N motions, x (N, 33) = theta_init (N, 3) + weights (N, 3 J) flattened, landings (N,).
"""

from __future__ import annotations

import numpy as np

from throwing import fileio
from throwing.errors import UserError


def load_training_data(data_path, spec, batch_size: int | None = None):
    """(x (N, 33), landing (N,), the dataset's meta) of a dataset file from ``throwing data``;
    one-line UserError when it holds fewer than `batch_size` motions (None: no minimum)."""
    from training.dataset import load_dataset

    th, w, landing, dmeta = load_dataset(data_path, spec)
    x = fileio.flatten(th, w)
    if batch_size is not None and len(x) < batch_size:
        raise UserError(f"dataset {data_path} has {len(x)} motions, fewer than the batch size {batch_size}")
    return x, landing, dmeta


class EpochBatches:
    """The real batches of a run, as index tensors: epoch e is the permutation
    ``np.random.default_rng([seed, e])`` of the N throws cut into N // batch_size full batches (the
    remainder dropped); ``batches(i)`` is batch i % per_epoch of epoch i // per_epoch, so a resumed
    run draws the same batches."""

    def __init__(self, n: int, batch_size: int, seed: int, device):
        self.n, self.batch_size, self.seed, self.device = n, batch_size, seed, device
        self.per_epoch = n // batch_size
        self._epoch, self._perm = None, None

    def __call__(self, i: int):
        import torch

        e, b = divmod(i, self.per_epoch)
        if e != self._epoch:
            self._epoch = e
            self._perm = torch.as_tensor(np.random.default_rng([self.seed, e]).permutation(self.n), device=self.device)
        return self._perm[b * self.batch_size:(b + 1) * self.batch_size]
