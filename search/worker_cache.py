"""What a worker process loads once and keeps for its later tasks (the suite's runs, the rooms' certification)."""

from __future__ import annotations


def once(cache: dict, key, make):
    """``cache[key]``, made by ``make()`` the first time it is asked for."""
    if key not in cache:
        cache[key] = make()
    return cache[key]


def load_throws(path):
    """(theta_init, weights, landing_x) of the dataset file `path` (:func:`training.dataset.load_dataset`)."""
    from training.dataset import load_dataset

    return load_dataset(path)[:3]
