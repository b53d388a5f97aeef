"""Unknown strict-feedback agent dynamics and bounded disturbances (eq. sysdyn_ind).

Order N = 1:  x1' = f1(x1) + g1(x1) u + w1                (u: velocity command)
Order N = 2:  x1' = x2 + w1,  x2' = f2(x1, x2) + g2(x1, x2) u + w2   (u: acceleration)

For N = 2 the upper stage is the physical kinematics (f1 = 0, g1 = I): a body's
position changes with its velocity. The unknown part sits in the input stage,
which is where Assumptions 1-2 matter for the controller.

``dynamics="nominal"`` is f = 0, g = I. ``"randomized"`` draws, per episode
from the env's RNG,

    f(x) = f_max * tanh(A x / L + a0)                         (bounded, Lipschitz)
    g(x) = g_min I + sigma(x) P + S,   sigma(x) = (1 + tanh(b.x / L + b0)) / 2 in (0, 1)

with P = Q diag(p) Q^T positive semidefinite (p in [0, g_span]) and S = K - K^T
skew-symmetric (K entries normal with std g_skew: the input direction is turned
by up to a few tens of degrees), so the symmetric part of g is g_min I + sigma(x) P and its smallest eigenvalue is
>= g_min for every state (Assumption 2, assum:pd). L is a length scale of the arena
(``length_scale``; the env passes the largest extent of the layout's starts and
targets along one axis, so f and g vary as much over any arena's size).

The disturbance is a smooth function of continuous time (sums of sinusoids with
random frequencies and phases), radially clipped so that ||w_z(t)|| <= w_max at
every instant and every stage; it does not depend on the step size.
"""

from __future__ import annotations

import math

import numpy as np

from . import validation as check

DYNAMICS_KINDS = ("nominal", "randomized")


def check_dynamics(kind: str, g_min: float, g_span: float = 1.0, g_skew: float = 0.15,
                   f_max: float = 0.3) -> dict:
    """The dynamics keywords, checked: ``kind`` one of :data:`DYNAMICS_KINDS`,
    ``g_min`` > 0 (Assumption 2), ``g_span``, ``g_skew``, ``f_max`` >= 0 (all
    finite, at most ``validation.LARGE``). Returns the numbers as floats."""
    check.choice("dynamics", kind, DYNAMICS_KINDS)
    return dict(g_min=check.positive("g_min", g_min), g_span=check.nonnegative("g_span", g_span),
                g_skew=check.nonnegative("g_skew", g_skew), f_max=check.nonnegative("f_max", f_max))


class Dynamics:
    """Input-stage f and g of all agents, arrays ``(n, ...)``."""

    def __init__(self, n: int, dim: int, order: int, kind: str = "nominal", *,
                 rng: np.random.Generator | None = None, g_min: float = 0.5,
                 g_span: float = 1.0, g_skew: float = 0.15, f_max: float = 0.3,
                 length_scale: float = 1.0):
        check_dynamics(kind, g_min, g_span, g_skew, f_max)
        self.n, self.dim, self.order, self.kind = n, dim, order, kind
        self.g_min = float(g_min)
        self.nominal = kind == "nominal"
        if self.nominal:
            return
        assert rng is not None, "randomized dynamics need the env's RNG"
        sdim = dim * order  # the input stage sees the whole state x_bar_N
        self.scale = 1.0 / float(length_scale)
        self.f_max = float(f_max)
        self.A = rng.normal(size=(n, dim, sdim)) / np.sqrt(sdim)
        self.a0 = rng.uniform(-1.0, 1.0, size=(n, dim))
        q, _ = np.linalg.qr(rng.normal(size=(n, dim, dim)))
        p = rng.uniform(0.0, g_span, size=(n, dim))
        self.P = np.einsum("nij,nj,nkj->nik", q, p, q)
        skew = rng.normal(scale=g_skew, size=(n, dim, dim))
        self.S = skew - np.swapaxes(skew, 1, 2)
        self.b = rng.normal(size=(n, sdim)) / np.sqrt(sdim)
        self.b0 = rng.uniform(-1.0, 1.0, size=n)

    def f_g(self, xbar: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Drift ``(n, dim)`` and input matrix ``(n, dim, dim)`` at states ``xbar (n, dim*order)``."""
        z = xbar * self.scale
        f = self.f_max * np.tanh(np.einsum("nij,nj->ni", self.A, z) + self.a0)
        sigma = 0.5 * (1.0 + np.tanh(np.einsum("ni,ni->n", self.b, z) + self.b0))
        g = self.g_min * np.eye(self.dim) + sigma[:, None, None] * self.P + self.S
        return f, g

    def input_rate(self, xbar: np.ndarray, u: np.ndarray) -> np.ndarray:
        """f(x) + g(x) u of the input stage, ``(n, dim)``."""
        if self.nominal:
            return u
        f, g = self.f_g(xbar)
        return f + np.einsum("nij,nj->ni", g, u)


def check_disturbance(w_max: float) -> float:
    """The disturbance bound ``w_max`` (the env's ``disturbance`` keyword): finite, >= 0."""
    return check.nonnegative("disturbance", w_max)


def disturbance_rate_bound(w_max: float, dim: int) -> float:
    """A bound on ||dw_z/dt|| of :class:`Disturbance`: each component's waves have
    amplitudes summing to 1 and frequencies <= OMEGA_MAX, so |d raw_i/dt| <= OMEGA_MAX,
    and the radial clip to w_max is 1-Lipschitz: OMEGA_MAX sqrt(dim) w_max."""
    return Disturbance.OMEGA_MAX * math.sqrt(dim) * float(w_max)


class Disturbance:
    """Bounded, step-size-independent disturbance w_z(t), one per agent and stage."""

    N_WAVES = 3
    OMEGA_MAX = 3.0      # rad/s: the fastest wave (disturbance_rate_bound)

    def __init__(self, n: int, dim: int, order: int, w_max: float,
                 rng: np.random.Generator | None = None):
        check_disturbance(w_max)
        self.w_max = float(w_max)
        self.shape = (n, order, dim)
        if self.w_max == 0.0:
            return
        assert rng is not None, "a disturbance needs the env's RNG"
        amp = rng.uniform(0.2, 1.0, size=self.shape + (self.N_WAVES,))
        self.amp = amp / amp.sum(axis=-1, keepdims=True)
        self.omega = rng.uniform(0.3, self.OMEGA_MAX, size=self.shape + (self.N_WAVES,))
        self.phase = rng.uniform(0.0, 2 * np.pi, size=self.shape + (self.N_WAVES,))

    def __call__(self, t: float) -> np.ndarray:
        """w(t) of shape ``(n, order, dim)`` with ``||w[k, z]|| <= w_max``."""
        if self.w_max == 0.0:
            return np.zeros(self.shape)
        raw = np.sum(self.amp * np.sin(self.omega * t + self.phase), axis=-1)
        norm = np.linalg.norm(raw, axis=-1, keepdims=True)
        return self.w_max * raw / np.maximum(1.0, norm)
