"""The analytic backend's contact rule in torch: batched, differentiable at a fixed release index.

The numpy simulator (:mod:`throwing.analytic`) makes datasets and scores throws; this copy gives
gradients of the landing with respect to the motion, for the generators' consistency and
validity terms and for landing refinement (:mod:`training.generators`). Same equations:
``tests/test_torchsim.py`` checks both on the same motions (landing to 1e-9 m in float64).
"""

from __future__ import annotations

import math

import numpy as np
import torch

from . import primitives
from .spec import DEFAULT_SPEC, TaskSpec


class TorchSim:
    """The analytic backend's contact rule in torch, batched, differentiable at a fixed release index.

    Same equations as :mod:`throwing.analytic`: joint trajectories from the closed-form
    primitives at t_k = k dt, contact margin n_e . (a_e - g), release at the first sample
    with a negative margin, exact ballistic landing on z = 0. The release index is found
    without gradient; the landing x is differentiable through the release state.
    """

    def __init__(self, spec: TaskSpec = DEFAULT_SPEC, device="cpu", dtype=None):
        dtype = dtype or torch.float32
        self.spec = spec
        phi, dphi, ddphi = primitives.basis(spec)
        t = lambda a: torch.as_tensor(np.asarray(a), dtype=dtype, device=device)
        self.phi, self.dphi, self.ddphi = t(phi.T), t(dphi.T), t(ddphi.T)  # (J, K)
        self.qmin, self.qmax = t(spec.joint_min)[:, None], t(spec.joint_max)[:, None]
        self.vmin, self.vmax = t(spec.velocity_min)[:, None], t(spec.velocity_max)[:, None]

    def __call__(self, theta_init, weights):
        """theta_init (N, 3), weights (N, 3, J) -> dict of (N,) tensors.

        landing_x (at the last sample where never released), released (bool), margin0 (the
        contact margin at t = 0), min_margin, and the trajectories q, qd (N, 3, K).
        """
        spec = self.spec
        L0, L1, L2 = spec.link_lengths
        off, g = spec.bowl_normal_offset, spec.gravity
        q = theta_init[:, :, None] + weights @ self.phi
        qd, qdd = weights @ self.dphi, weights @ self.ddphi
        w, al = torch.cumsum(qd, 1), torch.cumsum(qdd, 1)
        b0 = off + q[:, 1] + q[:, 2]
        b1 = off + q[:, 2]
        psi = q[:, 0] + b0
        m = (L0 * (al[:, 0] * torch.sin(b0) - w[:, 0] ** 2 * torch.cos(b0))
             + L1 * (al[:, 1] * torch.sin(b1) - w[:, 1] ** 2 * torch.cos(b1))
             + L2 * (al[:, 2] * math.sin(off) - w[:, 2] ** 2 * math.cos(off))
             + g * torch.sin(psi))
        with torch.no_grad():
            neg = m < 0
            released = neg.any(1)
            k = torch.where(released, neg.to(torch.uint8).argmax(1), torch.full_like(released, m.shape[1] - 1,
                                                                                     dtype=torch.long))
        idx = k[:, None, None].expand(-1, 3, 1)
        qk, wk = torch.cumsum(q.gather(2, idx)[..., 0], 1), torch.cumsum(qd.gather(2, idx)[..., 0], 1)
        L = torch.as_tensor(spec.link_lengths, dtype=q.dtype, device=q.device)
        c, s = torch.cos(qk), torch.sin(qk)
        px, pz = (L * c).sum(1), (L * s).sum(1) + spec.shoulder_height
        vx, vz = (-L * wk * s).sum(1), (L * wk * c).sum(1)
        tf = (vz + torch.sqrt(torch.clamp(vz * vz + 2 * g * pz, min=1e-9))) / g
        return {"landing_x": px + vx * tf, "released": released, "margin0": m[:, 0], "psi0": psi[:, 0],
                "min_margin": m.min(1).values, "q": q, "qd": qd}

    def validity_penalty(self, out, slack: float):
        """Hinge penalties (N,): Table I limits (worst sample), contact at t = 0, release."""
        relu = torch.relu
        q, qd = out["q"], out["qd"]
        sq, sv = slack * (self.qmax - self.qmin), slack * (self.vmax - self.vmin)
        # Worst violation over time per joint [rad; rad/s divided by 3], summed over the joints.
        lim = (relu(q - (self.qmax - sq)) + relu((self.qmin + sq) - q)
               + relu(qd - (self.vmax - sv)) / 3 + relu((self.vmin + sv) - qd) / 3).amax(2).sum(1)
        g = self.spec.gravity
        # Contact at t = 0 (at rest the margin is g sin psi0): keep psi0 inside [0, pi] by a hinge on
        # the angle itself (a hinge on g sin psi0 has no gradient at psi0 = -pi/2).
        contact = relu(slack * math.pi - out["psi0"]) + relu(out["psi0"] - (1 - slack) * math.pi)
        release = torch.where(out["released"], torch.zeros_like(contact), relu(out["min_margin"] + slack * g) / g)
        return lim + contact + release
