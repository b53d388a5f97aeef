"""Closed-form STT controller (eq. Control_ras) and its discrete-time guards."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from policies.stt import control as C

DT = 0.02


def _control(y, c, r, rho=0.1, order=1, x2=None, bound=5.0, kappa1=3.0, kappa2=1.0, t=0.0):
    y, c = np.atleast_2d(y).astype(float), np.atleast_2d(c).astype(float)
    n, d = y.shape
    x2 = np.zeros((n, d)) if x2 is None else np.atleast_2d(x2)
    return C.stt_control(np.full(n, order), y, x2, c, np.broadcast_to(r, (n,)).astype(float),
                         np.full(n, rho), t, DT, -np.full((n, d), bound), np.full((n, d), bound),
                         np.full(n, kappa1), np.full(n, kappa2), np.full(n, 3.0), np.full(n, 1.0),
                         np.full(n, 0.5))


def test_stage1_matches_paper_inside_tube():
    y, c, r, rho = np.array([0.3, -0.2]), np.array([0.0, 0.0]), 0.9, 0.1
    res = _control(y, c, r, rho=rho, kappa1=2.0, bound=100.0)
    e = np.linalg.norm(y - c) / (r - rho)                      # docs/decisions.md #5: funnel on r - rho
    expected = -2.0 * np.log((1 + e) / (1 - e)) * (y - c)
    assert np.allclose(res.action[0], expected)
    assert not res.left_tube[0] and not res.saturated[0]
    assert np.isclose(res.error_ratio[0], np.linalg.norm(y - c) / r)


def test_stage2_matches_paper_inside_funnel():
    x2, r2, gamma = np.array([[0.2, -0.1]]), np.array([[0.0, 0.1]]), np.array([[1.5, 1.5]])
    u, e_raw, _ = C.stage2_control(x2, r2, gamma, np.array([0.7]), dt=1e-6)
    e = (x2 - r2) / gamma
    expected = -0.7 * 4 / (gamma * (1 - e**2)) * np.log((1 + e) / (1 - e))
    assert np.allclose(u, expected) and np.allclose(e_raw, e)
    assert np.allclose(C.velocity_funnel(0.0, 3.0, 1.0, 0.5), 3.0)
    assert np.allclose(C.velocity_funnel(100.0, 3.0, 1.0, 0.5), 1.0)


@settings(max_examples=200, deadline=None)
@given(st.floats(0.0, 3.0), st.floats(0.0, 2 * np.pi), st.floats(0.05, 1.0),
       st.floats(0.0, 0.5), st.sampled_from([1, 2]), st.floats(-20, 20), st.floats(0.1, 50.0))
def test_never_nan_and_reports_near_and_outside_boundary(ratio, angle, r, rho, order, v, kappa):
    """e at, beyond and around 1, r below the body radius, y on the centre."""
    c = np.array([1.0, -2.0])
    room = r - rho
    y = c + ratio * max(room, 1e-3) * np.array([np.cos(angle), np.sin(angle)])
    res = _control(y, c, r, rho=rho, order=order, x2=np.array([v, -v]), kappa1=kappa,
                   kappa2=kappa)
    assert np.all(np.isfinite(res.action)) and np.all(np.isfinite(res.r2))
    assert np.all(np.abs(res.action) <= 5.0 + 1e-12)
    distance = np.linalg.norm(y - c)
    # |r2| dt <= ||y - c||: one step never passes the centre (docs/decisions.md #6)
    assert np.linalg.norm(res.r2[0]) * DT <= distance + 1e-12
    e = distance / room if room > 0 else np.inf
    if abs(e - 1.0) > 1e-12:  # on the boundary itself the flag depends on rounding
        assert bool(res.left_tube[0]) == (e >= 1.0)
    if order == 1 and distance > 0:
        # stage 1 keeps its direction (towards the centre) after box scaling
        cos = np.dot(res.action[0], c - y) / (np.linalg.norm(res.action[0]) * distance + 1e-300)
        assert np.linalg.norm(res.action[0]) == 0 or cos > 1 - 1e-9


def test_box_scaling_preserves_direction_and_flags():
    u = np.array([[10.0, 5.0], [0.5, -0.2]])
    scaled, sat = C.scale_into_box(u, -np.ones((2, 2)), np.ones((2, 2)))
    assert np.allclose(scaled[0], [1.0, 0.5]) and np.allclose(scaled[1], u[1])
    assert sat.tolist() == [True, False]


def test_order2_reports_leaving_velocity_funnel():
    res = _control([0.1, 0.0], [0.0, 0.0], 0.9, order=2, x2=np.array([10.0, 0.0]))
    assert res.left_funnel[0] and np.all(np.isfinite(res.action))
    assert res.action[0, 0] < 0                 # decelerates


@settings(max_examples=10, deadline=None)
@given(st.floats(0.5, 2.0), st.floats(-0.3, 0.3), st.integers(0, 1000))
def test_single_integrator_with_unknown_gain_stays_in_moving_tube(gain, disturbance, seed):
    """x' = g u + w, g and w unknown to the controller (Assumption 2): the output
    stays inside a tube whose centre moves at 1 m/s and whose radius breathes."""
    rng = np.random.default_rng(seed)
    direction = rng.normal(size=2)
    direction /= np.linalg.norm(direction)
    y = np.zeros((1, 2))
    worst = 0.0
    for i in range(300):
        t = i * DT
        c = direction * t
        r = 0.7 + 0.1 * np.sin(t)
        res = _control(y, c, r, rho=0.1, kappa1=4.0, bound=5.0)
        assert not res.left_tube[0]
        worst = max(worst, res.body_error[0])
        y = y + DT * (gain * res.action + disturbance)
    assert worst < 1.0


@pytest.mark.parametrize("g_min, f_max, w_max", [(1.0, 0.0, 0.0), (0.5, 0.52, 0.3)])
def test_order2_gains_follow_the_documented_rules(g_min, f_max, w_max):
    """docs/decisions.md #10, derived here from the task: G2 dt = 0.2, q = 2 A / G2 with
    A = g_min u_max - f_max - w_max, p = 1.2 q, the outer loop G1 = g_min G2 / 5
    (kappa1 = G1 / ln 3), kappa2 = G2 q^2 ln3-normalised (G2 = 11.7 kappa2 / q^2)."""
    import math as _m

    from policies.stt import STTConfig
    u_max, dt = 3.0, 0.02
    tasks = [dict(start=np.zeros(3), target=np.array([8.0, 0, 0]), start_radius=1.0,
                  target_radius=1.0, t_c=20.0, social=0.5, body_radius=0.15, order=2,
                  action_low=-np.full(3, u_max), action_high=np.full(3, u_max), dt=dt,
                  g_min=g_min, f_max=f_max, w_max=w_max)]
    cfg = STTConfig.auto(tasks).resolve(tasks)
    A = g_min * u_max - f_max - w_max
    G2 = 0.2 / dt
    q = 2.0 * A / G2
    assert cfg.q[0] == pytest.approx(q) and cfg.p[0] == pytest.approx(1.2 * q)
    assert cfg.kappa1[0] == pytest.approx(g_min * G2 / 5.0 / _m.log(3.0))
    assert 11.72 * cfg.kappa2[0] / cfg.q[0] ** 2 == pytest.approx(G2, rel=1e-3)
