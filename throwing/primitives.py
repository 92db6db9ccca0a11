"""S-curve motion primitives phi_j(t), evaluated in closed form.

phi_j is a rest-to-rest S-curve from 0 to 1 on [0, T] with piecewise-constant jerk:
+k1 on [0, tau/2), -k1 on [tau/2, tau), -k2 on [tau, (tau+T)/2), +k2 on [(tau+T)/2, T],
k1 = 8 / (tau^2 T), k2 = 8 / ((T - tau)^2 T), tau_j = (j + 1) / (J + 2) T.
The first half is exactly the paper's equation; the paper's printed second half (+k1 /
-k1 again) does not return to rest (see docs/task.md, "Motion primitives"). Properties:
phi(tau) = tau / T, phi'(tau) = 2 / T (the peak speed), phi(T) = 1, phi'(T) = phi''(T) = 0.
"""

from __future__ import annotations

import numpy as np

from .spec import DEFAULT_SPEC, TaskSpec


def peak_times(n_primitives: int, duration: float) -> np.ndarray:
    """tau_j = (j + 1) / (J + 2) T, shape (J,) [s]."""
    return (np.arange(n_primitives) + 1.0) / (n_primitives + 2.0) * duration


def _accel_half(s, dur, peak_vel):
    """Rising S-curve of length `dur` from rest to `peak_vel` (zero acceleration at both ends).

    Returns position, velocity, acceleration at local time s in [0, dur] (arrays).
    """
    k = 4.0 * peak_vel / dur**2  # jerk; velocity gain k dur^2 / 4 = peak_vel
    first = s < dur / 2
    r = dur - s
    pos = np.where(first, k * s**3 / 6, peak_vel * dur / 2 - (peak_vel * r - k * r**3 / 6))
    vel = np.where(first, k * s**2 / 2, peak_vel - k * r**2 / 2)
    acc = np.where(first, k * s, k * r)
    return pos, vel, acc


def evaluate(t, n_primitives: int = DEFAULT_SPEC.n_primitives, duration: float = DEFAULT_SPEC.duration):
    """phi_j(t) and its first two derivatives.

    Args:
        t: times [s], any shape S; clamped to [0, T] (phi = 0 before, 1 after, at rest).
    Returns:
        (phi, dphi, ddphi), each of shape S + (J,), in [1], [1/s], [1/s^2].
    """
    t = np.clip(np.asarray(t, dtype=np.float64), 0.0, duration)[..., None]
    tau = peak_times(n_primitives, duration)
    vpk = 2.0 / duration
    rise = t < tau
    # Rising part on [0, tau): accelerate to vpk.
    p1, v1, a1 = _accel_half(np.minimum(t, tau), tau, vpk)
    # Falling part on [tau, T]: mirror of a rising curve of length T - tau, run backwards from T.
    dur2 = duration - tau
    s2 = np.clip(duration - t, 0.0, dur2)
    q, qv, qa = _accel_half(s2, dur2, vpk)
    phi = np.where(rise, p1, 1.0 - q)
    dphi = np.where(rise, v1, qv)
    ddphi = np.where(rise, a1, -qa)
    return phi, dphi, ddphi


def jerk(t, n_primitives: int = DEFAULT_SPEC.n_primitives, duration: float = DEFAULT_SPEC.duration):
    """Third derivative of phi_j (piecewise constant), shape S + (J,) [1/s^3]."""
    t = np.asarray(t, dtype=np.float64)[..., None]
    tau = peak_times(n_primitives, duration)
    k1 = 8.0 / (tau**2 * duration)
    k2 = 8.0 / ((duration - tau) ** 2 * duration)
    out = np.select(
        [t < 0, t < tau / 2, t < tau, t < (tau + duration) / 2, t <= duration],
        [0.0, k1, -k1, -k2, k2],
        0.0,
    )
    return out


def basis(spec: TaskSpec = DEFAULT_SPEC):
    """(phi, dphi, ddphi) at the spec's sample times, each of shape (n_samples, J)."""
    return evaluate(spec.times, spec.n_primitives, spec.duration)


def plot(path, spec: TaskSpec = DEFAULT_SPEC):
    """Write the paper's Fig. "Motion primitives" (phi_j and phi_j' for all j) to `path`."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.linspace(0.0, spec.duration, 501)
    phi, dphi, _ = evaluate(t, spec.n_primitives, spec.duration)
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4), constrained_layout=True)
    cmap = plt.get_cmap("viridis")
    for j in range(spec.n_primitives):
        c = cmap(j / max(1, spec.n_primitives - 1))
        axes[0].plot(t, phi[:, j], color=c, label=f"j={j}")
        axes[1].plot(t, dphi[:, j], color=c)
    axes[0].set(xlabel="t [s]", ylabel=r"$\phi_j(t)$", title="Motion primitives")
    axes[1].set(xlabel="t [s]", ylabel=r"$\dot\phi_j(t)$ [1/s]", title="Velocity")
    axes[0].legend(fontsize=7, ncol=2)
    for ax in axes:
        ax.grid(alpha=0.3)
    from .fileio import atomic_write

    atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=120, format="png"), suffix=".png")
    plt.close(fig)
