import numpy as np
import pytest

from throwing import primitives
from throwing.spec import DEFAULT_SPEC

T, J = DEFAULT_SPEC.duration, DEFAULT_SPEC.n_primitives
TAU = primitives.peak_times(J, T)


def test_boundary_values_and_peak():
    phi, dphi, ddphi = primitives.evaluate(np.array([0.0, T]))
    np.testing.assert_allclose(phi[0], 0, atol=1e-15)
    np.testing.assert_allclose(dphi[0], 0, atol=1e-15)
    np.testing.assert_allclose(ddphi[0], 0, atol=1e-15)
    np.testing.assert_allclose(phi[1], 1, atol=1e-12)
    np.testing.assert_allclose(dphi[1], 0, atol=1e-12)
    np.testing.assert_allclose(ddphi[1], 0, atol=1e-12)
    for j, tau in enumerate(TAU):
        p, v, a = primitives.evaluate(np.array([tau]))
        assert p[0, j] == pytest.approx(tau / T)
        assert v[0, j] == pytest.approx(2 / T)
        assert a[0, j] == pytest.approx(0, abs=1e-9)


def test_peak_velocity_is_the_maximum_and_motion_is_monotone():
    t = np.linspace(0, T, 20001)
    phi, dphi, _ = primitives.evaluate(t)
    assert (dphi >= -1e-12).all()
    np.testing.assert_allclose(dphi.max(axis=0), 2 / T, rtol=1e-6)
    assert (np.diff(phi, axis=0) >= -1e-12).all()


def test_tau_definition():
    np.testing.assert_allclose(TAU, (np.arange(J) + 1) / (J + 2) * T)


def test_jerk_first_half_is_the_papers():
    k1 = 8 / (TAU**2 * T)
    jk = primitives.jerk(TAU / 4)
    np.testing.assert_allclose(np.diag(jk), k1)
    np.testing.assert_allclose(np.diag(primitives.jerk(3 * TAU / 4)), -k1)


def test_matches_numerical_integration_of_the_jerk():
    # Integrate the piecewise-constant jerk three times on a grid holding every breakpoint,
    # so each cell lies in one jerk segment (midpoint rule exact for acc, trapezoid for the rest).
    for j, tau in enumerate(TAU):
        knots = [0, tau / 2, tau, (tau + T) / 2, T]
        t = np.unique(np.concatenate([np.linspace(a, b, 5001) for a, b in zip(knots[:-1], knots[1:])]))
        dt = np.diff(t)
        jk = primitives.jerk((t[1:] + t[:-1]) / 2)[:, j]
        acc = np.r_[0, np.cumsum(jk * dt)]
        vel = np.r_[0, np.cumsum((acc[1:] + acc[:-1]) / 2 * dt)]
        pos = np.r_[0, np.cumsum((vel[1:] + vel[:-1]) / 2 * dt)]
        phi, dphi, ddphi = (x[:, j] for x in primitives.evaluate(t))
        np.testing.assert_allclose(ddphi, acc, atol=1e-9 * np.abs(acc).max())
        np.testing.assert_allclose(dphi, vel, atol=1e-9)
        np.testing.assert_allclose(phi, pos, atol=1e-7)


def test_derivatives_match_finite_differences():
    t = np.linspace(0.001, T - 0.001, 3001)
    h = 1e-6
    p0, v0, a0 = primitives.evaluate(t)
    pp, vp, _ = primitives.evaluate(t + h)
    pm, vm, _ = primitives.evaluate(t - h)
    np.testing.assert_allclose((pp - pm) / (2 * h), v0, atol=1e-6)
    np.testing.assert_allclose((vp - vm) / (2 * h), a0, atol=1e-4)


def test_clamped_outside_the_motion():
    phi, dphi, ddphi = primitives.evaluate(np.array([-0.5, T + 0.5]))
    np.testing.assert_allclose(phi, [[0] * J, [1] * J], atol=1e-12)
    np.testing.assert_allclose(dphi, 0, atol=1e-12)


def test_figure(tmp_path):
    out = tmp_path / "primitives.png"
    primitives.plot(out)
    assert out.stat().st_size > 10_000
