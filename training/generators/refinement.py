"""Landing refinement (beyond the paper): Gauss-Newton steps that move each motion onto its target
landing through a differentiable landing function -- the analytic simulator's (:func:`refine`) or a
learned one (the surrogate family's layers, through :func:`landing_steps`)."""

from __future__ import annotations

import numpy as np

from throwing.spec import DEFAULT_SPEC, TaskSpec

#: Largest change of a motion (Euclidean, over its 33 numbers [rad]) in one refinement step.
REFINE_MAX_STEP = 0.1
#: Simulated motions one landing-refinement step costs per motion, as the suite counts evaluations:
#: one forward simulation for the landing plus one reverse-mode gradient pass for its Jacobian
#: (d landing / d x, 1 x 33), which costs about one more simulation (the cheap-gradient principle;
#: docs/search.md, "Suite"). A black-box simulator would need 33 more (finite differences).
REFINE_STEP_EVALUATIONS = 2


def refine(x, target, steps, spec: TaskSpec = DEFAULT_SPEC):
    """Beyond the paper: Gauss-Newton steps on the landing through the differentiable analytic
    simulator (:class:`throwing.torchsim.TorchSim`, float64). Each step moves every motion
    x (N, 33) by the least-norm change that makes its linearised landing equal the target (N,);
    the shape of the throw (what the latent search selects for) is kept, its landing error
    shrinks. Each step is capped at :data:`REFINE_MAX_STEP`."""
    import torch

    from throwing.torchsim import TorchSim

    sim = TorchSim(spec, dtype=torch.float64)
    nj = spec.n_joints
    landing = lambda xt: sim(xt[:, :nj], xt[:, nj:].reshape(len(xt), nj, -1))["landing_x"]
    xt = torch.as_tensor(np.asarray(x), dtype=torch.float64)
    c = torch.as_tensor(np.asarray(target), dtype=torch.float64)
    return landing_steps(xt, c, landing, steps).numpy()


def landing_steps(x, target, landing, steps: int):
    """Gauss-Newton steps on a differentiable landing function: x (N, 33) torch, target (N,) [m],
    landing(x) -> (N,) [m]. Each step moves every motion by the least-norm change that makes its
    linearised landing equal its target, capped at :data:`REFINE_MAX_STEP`; returns x (no gradient).
    The one rule behind refinement (the simulator's landing) and the surrogate family's layers
    (a learned landing)."""
    import torch

    for _ in range(steps):
        x = x.detach().requires_grad_(True)
        with torch.enable_grad():
            value = landing(x)
            grad, = torch.autograd.grad(value.sum(), x)
        with torch.no_grad():
            step = torch.nan_to_num(((value - target) / (grad * grad).sum(1).clamp(min=1e-12))[:, None] * grad)
            # A flat landing gradient would ask for a huge move: cap each step's size.
            norm = step.norm(dim=1, keepdim=True)
            step = step * torch.clamp(REFINE_MAX_STEP / norm.clamp(min=1e-12), max=1.0)
            x = x - step
    return x.detach()
