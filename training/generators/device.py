"""The torch device a generator's networks run on (loading) and a family trains on."""

from __future__ import annotations

from throwing.errors import UserError
from throwing.contract import FieldError


def pick_device(name):
    """torch.device for --device (cpu or cuda; a torch.device is taken as it is); a one-line
    UserError if unavailable."""
    import torch

    if isinstance(name, torch.device):
        return name
    if name not in ("cpu", "cuda"):
        raise UserError(f"unknown device '{name}' (choose cpu or cuda)")
    if name == "cuda" and not torch.cuda.is_available():
        raise FieldError("device", "cuda: no CUDA GPU is available here (use `device` cpu)")
    return torch.device(name)
