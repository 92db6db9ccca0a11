"""The torch copy of the analytic simulator (throwing/torchsim.py) against the numpy one."""

from __future__ import annotations

import numpy as np
import torch

from throwing import analytic
from throwing.spec import DEFAULT_SPEC
from throwing.torchsim import TorchSim


def test_torch_simulator_matches_analytic():
    rng = np.random.default_rng(5)
    th = rng.uniform(DEFAULT_SPEC.joint_min, DEFAULT_SPEC.joint_max, (3000, 3))
    w = rng.uniform(-0.6, 0.6, (3000, 3, DEFAULT_SPEC.n_primitives))
    ref = analytic.simulate(th, w)
    out = TorchSim(dtype=torch.float64)(torch.as_tensor(th), torch.as_tensor(w))
    rel = ref["released"]
    assert (out["released"].numpy() == rel).all()
    np.testing.assert_allclose(out["landing_x"].numpy()[rel], ref["landing_x"][rel], atol=1e-9)
    assert ((out["margin0"].numpy() >= 0) == ref["contact_at_start"]).all()
