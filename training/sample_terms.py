"""The accuracy terms a family adds to its loss on generated throws, through the differentiable
analytic simulator (:class:`throwing.torchsim.TorchSim`): the landing error (consistency) and the
validity hinges (Table I, contact at t = 0, release), and the ramp that brings them in."""

from __future__ import annotations


def ramp(k, start, warmup, total) -> float:
    """The weight of the sample terms at step `k` of `total`: 0 for the first `start` fraction of
    the steps, then linear up to 1 over the next `warmup` fraction."""
    return min(1.0, max(0.0, k - start * total) / max(1.0, warmup * total))


def landing_terms(sim, out, target, slack, validity_slack, normalise_wrt=None, min_norm=None):
    """(consistency, validity) of throws simulated by `sim` (`out` its result) for `target` (N,).

    consistency: the mean of max(|x_land - p_g| - slack p_g, 0) over the throws that hold the ball
    at t = 0 and release it (elsewhere the landing's gradient leads to the degenerate "drop it at
    t = 0" solution); with `normalise_wrt` (the motion the landing was computed from) each error is
    divided by the norm of the landing's gradient with respect to it (clamped at `min_norm`, not
    differentiated). validity: the mean of the validity hinges with margin `validity_slack`."""
    import torch

    ok = ((out["margin0"] >= 0) & out["released"]).to(target.dtype)
    err = torch.relu((out["landing_x"] - target).abs() - slack * target)
    if normalise_wrt is not None:
        (gl,) = torch.autograd.grad(out["landing_x"].sum(), normalise_wrt, retain_graph=True)
        err = err / gl.norm(dim=1).detach().clamp(min=min_norm)
    cons = (err * ok).sum() / ok.sum().clamp(min=1.0)
    val = sim.validity_penalty(out, validity_slack).mean()
    return cons, val
