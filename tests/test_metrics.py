"""stt_apps.metrics: each quantity against a hand-made episode."""
from __future__ import annotations

import math

import numpy as np
import pytest

from stt_apps.evaluation import EpisodeResult
from stt_apps.metrics import episode_metrics


def _result(reach, t_c, in_target_at_end, act_seconds, contact=False):
    n = len(reach)
    target = np.zeros((n, 2))
    final = np.where(np.asarray(in_target_at_end)[:, None], 0.1, 5.0) * np.ones((n, 2))
    res = EpisodeResult(scenario="x", policy="p", seed=0, dt=0.02, times=np.array([0.0, 0.02]),
                        positions=np.stack([np.ones((n, 2)), final]),
                        obstacle_positions=np.zeros((2, 0, 2)),
                        act_seconds=np.asarray(act_seconds, float),
                        summary={"success": False, "collision_free": not contact,
                                 "all_reached_by_tc": False,
                                 "reached_by_tc": [r <= t for r, t in zip(reach, t_c)],
                                 "reach_time": list(reach), "t_c": list(t_c),
                                 "min_clearance_agents": 0.25, "min_clearance_obstacles": math.inf},
                        snapshot0={})
    return res, target, np.full(n, 0.5)


def test_each_quantity_on_a_hand_made_episode():
    # agent 0 on time (4 s of t_c 8), agent 1 late (12 s of 10), agent 2 never arrives
    res, target, radius = _result([4.0, 12.0, math.inf], [8.0, 10.0, 10.0], [True, True, False],
                                  [2.0, 0.001, 0.003])
    m = episode_metrics(res, target, radius)
    assert m["arrived"] == pytest.approx(2 / 3)
    assert m["reached_by_tc"] == pytest.approx(1 / 3)
    assert m["arrival_over_tc"] == pytest.approx((0.5 + 1.2) / 2)
    assert m["reach_minus_tc"] == pytest.approx((-4.0 + 2.0) / 2)
    assert m["reach_time_mean"] == pytest.approx(8.0)
    assert m["deadlock"] is True                 # no contact, agent 2 not in its target at the end
    assert m["act_ms_mean"] == pytest.approx(2.0) and m["act_ms_std"] == pytest.approx(1.0)
    assert m["first_act_ms"] == pytest.approx(2000.0)   # the first call, apart
    assert m["min_clearance_agents"] == 0.25 and m["collision_free"] is True


def test_no_arrival_gives_none_and_a_contact_is_no_deadlock():
    res, target, radius = _result([math.inf, math.inf], [5.0, 5.0], [False, False], [0.01, 0.01],
                                  contact=True)
    m = episode_metrics(res, target, radius)
    assert m["arrived"] == 0.0 and m["arrival_over_tc"] is None and m["reach_minus_tc"] is None
    assert m["deadlock"] is False and m["collision_free"] is False


def test_lateral_deviation_is_the_farthest_point_from_the_straight_path():
    from stt_apps.metrics import lateral_deviation, yield_share

    start = np.array([[0.0, 0.0], [10.0, 0.0]])
    target = np.array([[10.0, 0.0], [0.0, 0.0]])
    t = np.linspace(0.0, 1.0, 101)
    bump = np.sin(np.pi * t)
    path0 = np.stack([10 * t, 0.3 * bump], axis=1)           # agent 0 swerves 0.3 m
    path1 = np.stack([10 - 10 * t, -0.1 * bump], axis=1)     # agent 1 swerves 0.1 m
    positions = np.stack([path0, path1], axis=1)             # (T, n, d)
    dev = lateral_deviation(positions, start, target)
    np.testing.assert_allclose(dev, [0.3, 0.1], atol=1e-12)
    assert yield_share(dev, 0, 1) == pytest.approx(0.75)
    assert yield_share(np.zeros(2), 0, 1) is None
    assert yield_share(dev, 0, 1, min_total=0.4) is None and yield_share(dev, 0, 1, 0.39) == pytest.approx(0.75)
    # a point beyond the segment's end counts from the end, not from the line
    beyond = np.array([[[12.0, 0.0]], [[10.0, 0.0]]])
    assert lateral_deviation(beyond, start[:1], target[:1])[0] == pytest.approx(2.0)


# --- who gives way: encounters -------------------------------------------------------
from stt_apps.metrics import encounters, split_errors  # noqa: E402


def _head_on(off0, off1, third=None, lag0=0.0):
    """Two bodies swap along x (0 -> 4 and 4 -> 0) over 4 s; at t = 2 s they pass
    with lateral offsets off0 (+y) and off1 (-y); agent 0 is ``lag0`` m behind."""
    t = np.linspace(0.0, 4.0, 81)
    bump = np.exp(-((t - 2.0) / 0.4) ** 2)
    x0 = np.clip(t - lag0 * bump, 0.0, 4.0)
    p0 = np.stack([x0, off0 * bump], 1)
    p1 = np.stack([4.0 - t, -off1 * bump], 1)
    pos = [p0, p1] + ([np.broadcast_to(third, p0.shape)] if third is not None else [])
    start = np.array([[0.0, 0.0], [4.0, 0.0]] + ([third] if third is not None else []))
    target = np.array([[4.0, 0.0], [0.0, 0.0]] + ([third] if third is not None else []))
    return t, np.stack(pos, 1), start, target


def test_an_encounter_is_read_at_the_closest_approach():
    t, pos, start, target = _head_on(0.3, 0.1)
    e = encounters(t, pos, start, target, [0.15, 0.15], [0.6, 0.2])
    assert e["pairs"].tolist() == [[0, 1]]
    assert e["t"][0] == pytest.approx(2.0)
    assert e["lateral"][0] == pytest.approx(0.75)          # 0.3 of 0.4
    assert e["phi"][0] == pytest.approx(0.75)
    assert np.isnan(e["delay"][0])                         # neither lagged measurably


def test_the_delay_share_sees_who_slowed_down():
    t, pos, start, target = _head_on(0.2, 0.2, lag0=0.6)
    e = encounters(t, pos, start, target, [0.15, 0.15], [0.5, 0.5], reach_time=[4.0, 4.0])
    assert e["lateral"][0] == pytest.approx(0.5)
    assert e["delay"][0] == pytest.approx(1.0, abs=0.02)    # only agent 0 fell behind its pace


def test_no_encounter_when_far_apart_or_when_a_third_body_is_in_it():
    t, pos, start, target = _head_on(2.0, 2.0)              # pass 4 m apart: > 4 x 0.3 m
    assert encounters(t, pos, start, target, [0.15, 0.15], [0.5, 0.5])["pairs"].size == 0
    t, pos, start, target = _head_on(0.3, 0.1, third=[2.0, 0.5])   # a parked body beside them
    e = encounters(t, pos, start, target, [0.15] * 3, [0.5, 0.5, 0.5])
    assert [0, 1] not in e["pairs"].tolist()


def test_split_errors_and_inversions():
    phi = np.array([0.1, 0.8, 0.5, 0.3])
    share = np.array([0.2, 0.3, 0.5, np.nan])               # the second is inverted
    out = split_errors(phi, share, rule=np.array([0.1, 0.8, 0.5, 0.3]))
    assert out["count"] == 3
    assert out["from_phi"] == pytest.approx((0.1 + 0.5 + 0.0) / 3)
    assert out["from_rule"] == out["from_phi"]
    assert out["inverted"] == pytest.approx(1 / 2)          # of the two unequal, defined ones
    assert split_errors(phi, np.full(4, np.nan))["from_phi"] is None


@pytest.mark.parametrize("name", ["stt", "orca", "ra_cbf", "wbvc", "sbc"])
def test_every_socially_aware_method_states_a_rule_that_is_fair_and_monotone(name):
    from policies import policy_class

    rule = policy_class(name).yield_share_rule
    s = np.linspace(0.1, 0.9, 9)
    assert np.allclose(rule(s, s), 0.5)                                 # equal indices: halves
    assert np.allclose(rule(s, s[::-1]) + rule(s[::-1], s), 1.0)        # the pair's shares add up
    assert np.all(np.diff(rule(s, np.full(9, 0.5))) >= 0.0)             # more altruistic, more yield


def test_the_stated_rules_are_the_cards():
    from policies import policy_class
    from policies.baselines.ra_cbf import responsibility_shares

    assert policy_class("stt").yield_share_rule(0.1, 0.9) == pytest.approx(0.1)
    assert policy_class("orca").yield_share_rule(0.3, 0.7) == pytest.approx(0.3)
    assert policy_class("ra_cbf").yield_share_rule(0.3, 0.7) == pytest.approx(1 - responsibility_shares(0.3, 0.7))
    assert policy_class("wbvc").yield_share_rule(0.1, 0.9) == pytest.approx(0.3)
    assert policy_class("nominal").yield_share_rule is None
