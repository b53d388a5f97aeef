"""Closed-form obstacle motion: static, linear with wall bounce, circular orbit."""

import numpy as np
import pytest

from stt_env.obstacles import ObstacleSet


def _set(dim=2):
    lo, hi = np.zeros(dim), np.full(dim, 4.0)
    e1 = np.eye(dim)[0]
    e2 = np.eye(dim)[1] if dim == 2 else np.array([0.0, 0.6, 0.8])
    return ObstacleSet.build(dim, [
        dict(kind="static", position=np.full(dim, 1.0), radius=0.3),
        dict(kind="linear", position=np.full(dim, 2.0), velocity=np.linspace(0.7, 1.3, dim),
             box=(lo, hi), radius=0.5),
        dict(kind="orbit", centre=np.full(dim, 2.0), orbit_radius=1.5, omega=0.8, phase=0.3,
             radius=0.2, e1=e1, e2=e2),
    ])


@pytest.mark.parametrize("dim", [2, 3])
def test_motion_models(dim):
    obs = _set(dim)
    ts = np.linspace(0.0, 30.0, 3001)
    states = [obs.state(t) for t in ts]
    pos = np.array([p for p, _ in states])
    vel = np.array([v for _, v in states])
    assert np.allclose(pos[:, 0], 1.0) and np.allclose(vel[:, 0], 0.0)
    # linear: stays inside its box shrunk by its radius, and reflects (velocity sign flips)
    assert np.all(pos[:, 1] >= 0.5 - 1e-12) and np.all(pos[:, 1] <= 3.5 + 1e-12)
    assert np.any(vel[:, 1, 0] < 0) and np.any(vel[:, 1, 0] > 0)
    assert np.allclose(np.abs(vel[:, 1]), np.linspace(0.7, 1.3, dim))
    # orbit: constant distance from its centre, speed R * omega
    assert np.allclose(np.linalg.norm(pos[:, 2] - 2.0, axis=1), 1.5)
    assert np.allclose(np.linalg.norm(vel[:, 2], axis=1), 1.2)
    # reported velocities are the time derivatives of the positions (away from bounces)
    fd = (pos[2:] - pos[:-2]) / (ts[2] - ts[0])
    smooth = np.all(np.sign(vel[2:, 1]) == np.sign(vel[:-2, 1]), axis=1)
    assert np.allclose(fd[smooth][:, 1], vel[1:-1][smooth][:, 1], atol=1e-6)
    assert np.allclose(fd[:, 2], vel[1:-1, 2], atol=1e-3)


def test_motion_does_not_depend_on_how_time_is_sampled():
    obs = _set()
    assert np.array_equal(obs.state(7.25)[0], obs.state(7.25)[0])
    coarse = [obs.state(t)[0] for t in np.arange(0, 5, 0.5)]
    fine = [obs.state(t)[0] for t in np.arange(0, 5, 0.05)][::10]
    assert np.allclose(coarse, fine)


def test_bad_specs_raise():
    with pytest.raises(ValueError, match="unknown obstacle kind"):
        ObstacleSet.build(2, [dict(kind="spiral", radius=1.0)])
    with pytest.raises(ValueError, match="radius must be > 0"):
        ObstacleSet.build(2, [dict(kind="static", position=(0, 0), radius=0.0)])
    with pytest.raises(ValueError, match="wider than its diameter"):
        ObstacleSet.build(2, [dict(kind="linear", position=(0, 0), velocity=(1, 0),
                                   box=((0, 0), (0.5, 0.5)), radius=0.3)])
    with pytest.raises(ValueError, match="unknown obstacle keys"):
        ObstacleSet.build(2, [dict(kind="static", position=(0, 0), radius=0.3, colour="red")])
