"""A fast sampling direction for the conditional neural spline flow (zuko's NSF).

Generation and the latent search only ever run the flow from its base to the motions, without
gradients. zuko's inverse of a masked autoregressive transform evaluates the whole hyper-network
and the rational-quadratic spline of every feature once per pass, with a masked weight rebuilt at
every call; for the project's coupling flows (two passes per transform) half of that work is
thrown away at each pass. :class:`FastInverse` computes the same numbers with

- the weight masks applied once, at construction;
- per pass, only the output rows of the features that pass fixes (the features of a coupling's
  first group depend on the condition alone, those of the second on the first group), and
- the spline inverse on those features only,

in the same float32 arithmetic as zuko (tests/test_flow.py checks it against zuko's inverse to
1e-5). It is exact, not an approximation: the autoregressive structure makes a pass's features
independent of the features fixed after it.

Only the structure :func:`training.flow.build_flow` builds is accepted (an NSF made of masked
autoregressive transforms with monotonic RQS univariates); :func:`fast_inverse_for` returns None
for anything else, and the caller keeps zuko's inverse.
"""

from __future__ import annotations

import math


class FastInverse:
    """e (N, D) base points, c (N, C) context -> x (N, D) = the flow's transform inverse at c (no grad)."""

    def __init__(self, flow):
        import torch

        self.layers = []  # per transform, in the sampling order (the last transform first)
        for t in reversed(list(flow.transform.transforms)):
            hyper = list(t.hyper)
            linears = [m for m in hyper if hasattr(m, "mask")]
            last = linears[-1]
            body = []
            for m in hyper[:-1]:
                if hasattr(m, "mask"):
                    body.append(("linear", (m.mask * m.weight).detach(), m.bias.detach()))
                else:
                    body.append(("act", m, None))
            w_last = (last.mask * last.weight).detach()
            b_last = last.bias.detach()
            order = t.order
            total = int(t.total)
            kw = t.univariate.keywords if hasattr(t.univariate, "keywords") else {}
            groups = []
            for g in torch.unique(order).tolist():
                dims = torch.nonzero(order == g).flatten()
                rows = (dims[:, None] * total + torch.arange(total, device=dims.device)).flatten()
                groups.append((dims, w_last[rows], b_last[rows]))
            bins = int(t.shapes[0][0])
            # knots = cumulative sums of the bin sizes, zero-padded in front: one matmul
            upper = torch.triu(torch.ones(bins, bins + 1, dtype=w_last.dtype, device=w_last.device), diagonal=1)
            self.layers.append({"body": body, "groups": groups, "total": total, "bins": bins, "upper": upper,
                                "slope": float(kw.get("slope", 1e-3)), "bound": float(kw.get("bound", 5.0))})

    def __call__(self, e, c):
        import torch
        import torch.nn.functional as F

        y = e
        with torch.no_grad():
            for layer in self.layers:
                x = torch.zeros_like(y)
                for dims, w, b in layer["groups"]:
                    h = torch.cat([x, c.expand(len(x), -1)], dim=1)
                    for kind, a, bias in layer["body"]:
                        h = F.linear(h, a, bias) if kind == "linear" else a(h)
                    phi = F.linear(h, w, b).unflatten(-1, (len(dims), layer["total"]))
                    x[:, dims] = _rqs_inverse(y[:, dims], phi, layer["bins"], layer["bound"], layer["slope"],
                                              layer["upper"])
                y = x
        return y


def _rqs_inverse(y, phi, bins, bound, slope, upper):
    """zuko's MonotonicRQSTransform(widths, heights, derivatives, bound, slope).inv(y), for phi
    (N, F, 3 bins - 1) = [widths | heights | derivatives], y (N, F); upper (bins, bins + 1) is
    1 above the diagonal."""
    import torch
    import torch.nn.functional as F

    log_slope = math.log(slope)
    # Widths and heights side by side, contiguous. The soft clamp bounds them by |log slope| / 2,
    # so exp needs no max shift; the normalised cumulative sums (zuko: cumsum of the zero-padded
    # softmax) come from one matmul with a triangular matrix (CPU softmax and cumsum over a last
    # axis of 8 are slow; same numbers to float rounding).
    wh = phi[..., :2 * bins].unflatten(-1, (2, bins)).contiguous()
    ex = torch.exp(wh / (1 + abs(2 * wh / log_slope)))
    cum = ex @ upper
    knots = bound * (2 * cum / cum[..., -1:] - 1)
    horizontal, vertical = knots[..., 0, :], knots[..., 1, :]
    derivatives = phi[..., 2 * bins:]
    derivatives = torch.exp(F.pad(derivatives / (1 + abs(derivatives / log_slope)), (1, 1), value=0))

    k = torch.sum(vertical < y[..., None], dim=-1) - 1
    mask = (0 <= k) & (k < bins)
    k = (k % bins)[..., None]
    k1 = k + 1
    x0, x1 = horizontal.gather(-1, k).squeeze(-1), horizontal.gather(-1, k1).squeeze(-1)
    y0, y1 = vertical.gather(-1, k).squeeze(-1), vertical.gather(-1, k1).squeeze(-1)
    d0, d1 = derivatives.gather(-1, k).squeeze(-1), derivatives.gather(-1, k1).squeeze(-1)
    s = (y1 - y0) / (x1 - x0)
    y_ = mask * (y - y0)
    a = (y1 - y0) * (s - d0) + y_ * (d0 + d1 - 2 * s)
    b = (y1 - y0) * d0 - y_ * (d0 + d1 - 2 * s)
    cc = -s * y_
    z = 2 * cc / (-b - (b ** 2 - 4 * a * cc).sqrt())
    x = x0 + z * (x1 - x0)
    return torch.where(mask, x, y)


def fast_inverse_for(flow):
    """A :class:`FastInverse` for a flow of the structure build_flow makes, else None."""
    try:
        from zuko.flows.autoregressive import MaskedAutoregressiveTransform
        from zuko.transforms import MonotonicRQSTransform

        transforms = list(flow.transform.transforms)
        for t in transforms:
            uni = getattr(t.univariate, "func", t.univariate)
            if not isinstance(t, MaskedAutoregressiveTransform) or uni is not MonotonicRQSTransform:
                return None
            bins = int(t.shapes[0][0])
            if [tuple(s) for s in t.shapes] != [(bins,), (bins,), (bins - 1,)] or t.order is None:
                return None
        return FastInverse(flow)
    except Exception:  # noqa: BLE001 - any other structure keeps zuko's inverse
        return None
