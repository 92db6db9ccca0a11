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
        contact margin at t = 0), min_margin, the trajectories q, qd (N, 3, K), release_index (N,)
        (-1 where never released, as the numpy backend) and release_pos / release_vel (N, 2) (the
        tip at the last sample where never released).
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
                "min_margin": m.min(1).values, "q": q, "qd": qd,
                "release_index": torch.where(released, k, torch.full_like(k, -1)),
                "release_pos": torch.stack([px, pz], 1), "release_vel": torch.stack([vx, vz], 1)}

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


class LimitProjection:
    """Moves motions onto Table I and contact at t = 0 by exact least-norm steps; no simulation.

    Both are linear in the motion x = (theta_init (3), weights (3 x J)): q(t_k) = theta_init +
    W phi(t_k) and qd(t_k) = W phi'(t_k) are bounded by Table I at every sample, and since every
    primitive starts at rest (phi'(0) = phi''(0) = 0) the contact margin at t = 0 is g sin psi0,
    psi0 = sum(theta_init) + the bowl offset, so contact holds for psi0 in [0, pi] modulo 2 pi. Each iteration
    moves every joint's worst violated sample of each kind to its bound (minus ``slack`` times the
    limit's range; ``slack`` pi for psi0) by the least-norm change of that joint's numbers, all at
    once; motions already inside move by exactly 0.
    """

    def __init__(self, spec: TaskSpec = DEFAULT_SPEC, device="cpu", dtype=None):
        dtype = dtype or torch.float32
        phi, dphi, ddphi = primitives.basis(spec)
        if np.abs(dphi[0]).max() > 1e-12 or np.abs(ddphi[0]).max() > 1e-12:
            raise ValueError("LimitProjection needs primitives that start at rest")
        t = lambda a: torch.as_tensor(np.asarray(a), dtype=dtype, device=device)
        self.spec = spec
        self.phi, self.dphi = t(phi), t(dphi)  # (K, J)
        self.qmin, self.qmax = t(spec.joint_min), t(spec.joint_max)
        self.vmin, self.vmax = t(spec.velocity_min), t(spec.velocity_max)

    def __call__(self, x, slack: float = 0.005, iters: int = 10):
        """x (N, 3 + 3 J) torch -> the projected motions (a new tensor; no gradient)."""
        nj = self.spec.n_joints
        x = x.detach().clone()
        n = len(x)
        sq, sv = slack * (self.qmax - self.qmin), slack * (self.vmax - self.vmin)
        for _ in range(iters):
            th, w = x[:, :nj], x[:, nj:].reshape(n, nj, -1)
            d_th, d_w = torch.zeros_like(th), torch.zeros_like(w)
            for values, lo, hi, basis, moves_th in ((th[:, :, None] + w @ self.phi.T, self.qmin + sq,
                                                     self.qmax - sq, self.phi, True),
                                                    (w @ self.dphi.T, self.vmin + sv, self.vmax - sv, self.dphi,
                                                     False)):
                for excess, sign in ((values - hi[None, :, None], -1.0), (lo[None, :, None] - values, 1.0)):
                    worst, k = excess.max(2)  # (N, nj): each joint's worst sample
                    a = basis[k]  # (N, nj, J): d value / d weights there
                    norm2 = (a * a).sum(2) + (1.0 if moves_th else 0.0)
                    c = sign * worst.clamp(min=0) / norm2.clamp(min=1e-12)
                    d_w = d_w + c[:, :, None] * a
                    if moves_th:
                        d_th = d_th + c
            # psi0 modulo 2 pi, moved to the nearer end of [slack pi, (1 - slack) pi] (+ 2 pi k)
            psi = torch.remainder(th.sum(1) + self.spec.bowl_normal_offset, 2 * math.pi)
            lo_end, hi_end = slack * math.pi, (1 - slack) * math.pi
            down, up = hi_end - psi, 2 * math.pi + lo_end - psi
            d_psi = torch.where(psi < lo_end, lo_end - psi,
                                torch.where(psi > hi_end, torch.where(-down < up, down, up), torch.zeros_like(psi)))
            d_th = d_th + (d_psi / nj)[:, None]
            if not (d_th.any() or d_w.any()):
                break
            x = torch.cat([th + d_th, (w + d_w).reshape(n, -1)], 1)
        return x
