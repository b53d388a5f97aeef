"""train/eval_ppo.py: the give-way statistics used in docs/ppo."""
from __future__ import annotations

import math

import numpy as np
import pytest

from train.eval_ppo import _time_corr, evaluate_policy, giveway_stats


def test_time_corr_uses_arrived_agents_only():
    per_seed = [{"social": [0.1, 0.5], "reach_time": [1.0, 2.0]},
                {"social": [0.9, 0.3], "reach_time": [3.0, math.inf]}]
    assert _time_corr(per_seed) == pytest.approx(1.0)
    per_seed[1]["reach_time"] = [0.5, math.inf]
    assert _time_corr(per_seed) < 0.0


def test_giveway_stats_split_by_social_index():
    out = giveway_stats(np.array([0.1, 0.2, 0.8, 0.9]), np.array([0.0, 0.1, 0.5, 0.6]))
    assert out["giveway_corr"] > 0.9
    assert out["path_excess_s_lt_0.5"] == pytest.approx(0.05)
    assert out["path_excess_s_ge_0.5"] == pytest.approx(0.55)


def test_evaluate_policy_reports_per_agent_records():
    from stt_env import nav2d_v0

    row = evaluate_policy("stt", lambda: nav2d_v0.parallel_env(scenario="random_swap", n_agents=3),
                          [7])
    seed = row["per_seed"][0]
    assert len(seed["social"]) == len(seed["reach_time"]) == len(seed["path_excess"]) == 3
    assert row["success_rate"] == 1.0 and row["agents_arrived"] == 1.0
    assert -1.0 <= row["giveway_time_corr"] <= 1.0


def test_arrival_order_counts_egoist_first_pairs():
    from train.eval_ppo import arrival_order

    # s: 0.1 arrives first, 0.5 second, 0.9 never: one pair, concordant
    assert arrival_order([0.1, 0.5, 0.9], [3.0, 4.0, math.inf]) == (1.0, 1)
    # altruist first in both pairs with the egoist; the 0.5 / 0.9 pair concordant
    assert arrival_order([0.1, 0.5, 0.9], [5.0, 4.0, 4.5]) == (1.0, 3)
    # equal social indices make no pair; a tie in time counts one half
    assert arrival_order([0.3, 0.3], [1.0, 2.0]) == (0.0, 0)
    assert arrival_order([0.2, 0.8], [2.0, 2.0]) == (0.5, 1)
    # unarrived last: the egoist alone got through (concordant), the altruist
    # alone got through (discordant), nobody did (no pair)
    assert arrival_order([0.1, 0.9], [3.0, math.inf], unarrived_last=True) == (1.0, 1)
    assert arrival_order([0.1, 0.9], [math.inf, 3.0], unarrived_last=True) == (0.0, 1)
    assert arrival_order([0.1, 0.9], [math.inf, math.inf], unarrived_last=True) == (0.0, 0)
    assert arrival_order([0.1, 0.9], [3.0, math.inf]) == (0.0, 0)
    # with three agents, 0.5 and 0.9 never arrive: only the pairs with 0.1 count
    assert arrival_order([0.5, 0.1, 0.9], [math.inf, 2.0, math.inf], unarrived_last=True) == (2.0, 2)


def test_halfway_times_first_time_nearer_the_target_than_the_start():
    from train.eval_ppo import halfway_times

    times = np.arange(5) * 0.5
    start, target = np.array([[-4.0, 0.0], [4.0, 0.0]]), np.array([[4.0, 0.0], [-4.0, 0.0]])
    x0 = np.array([-4.0, -1.0, 0.5, -0.2, 3.0])  # crosses at t = 1.0, back, forward again
    x1 = np.array([4.0, 3.0, 2.0, 1.0, 0.5])  # never past x = 0
    positions = np.stack([np.stack([x0, np.zeros(5)], -1), np.stack([x1, np.zeros(5)], -1)], axis=1)
    out = halfway_times(times, positions, start, target)
    assert out[0] == 1.0 and out[1] == math.inf


def test_sign_test_p_values():
    from train.eval_ppo import sign_test_p

    assert sign_test_p(10, 10) == pytest.approx(2 / 1024)
    assert sign_test_p(0, 10) == pytest.approx(2 / 1024)
    assert sign_test_p(5, 10) == 1.0
    assert sign_test_p(8, 10) == pytest.approx(2 * (45 + 10 + 1) / 1024)
    assert math.isnan(sign_test_p(0, 0))


def test_main_runs_a_fixed_pair_scenario_and_counts_the_order():
    from train.eval_ppo import main

    # a wide gap and off-axis starts: nominal robots slide past each other (on the
    # axis they would meet head-on and block each other) and both arrive
    rows = main(["--scenario", "narrow_passage", "--policies", "nominal", "--seeds", "3",
                 "--env-kw", "social_range=[0.1,0.9]", "--env-kw", "gap=2.5", "--env-kw", "lateral_jitter=1.0"])
    (row,) = rows
    assert row["per_seed"][0]["social"] != [0.1, 0.9]  # drawn, not the paper's pair
    assert row["agents_arrived"] == 1.0 and row["egoist_first_pairs"] == 1
    seed = row["per_seed"][0]
    halfway, reach, social = seed["halfway_time"], seed["reach_time"], seed["social"]
    ego, alt = int(np.argmin(social)), int(np.argmax(social))

    def first(times):  # the order recomputed from the per-agent record: 1 egoist first, 0 altruist, 0.5 tie
        return 0.5 if times[ego] == times[alt] else float(times[ego] < times[alt])

    assert reach[ego] != reach[alt]  # the pair is ordered: the column is 0 or 1, and which one is checked
    assert row["egoist_first"] == first(reach) and row["egoist_first_p"] == 1.0
    assert all(0.0 < h < r for h, r in zip(halfway, reach))  # past halfway before arriving
    assert row["egoist_first_halfway_pairs"] == 1 and row["egoist_first_halfway"] == first(halfway)


def test_ppo_results_table_puts_targets_beside_each_condition():
    from train.ppo_results import aggregate, table

    recs = [{"dim": 2, "n": 5, "obstacles": 0, "condition": c, "seed": s, "success": ok, "collision_free": cf,
             "all_reached_by_tc": True}
            for c, runs in (("nominal", ((1, 1), (1, 1), (0, 1))), ("disturbance", ((0, 0), (1, 1))))
            for s, (ok, cf) in enumerate(runs)]
    recs += [{"dim": 2, "n": 5, "obstacles": 4, "condition": "nominal", "seed": 0, "success": 1,
              "collision_free": 1, "all_reached_by_tc": True},
             {"dim": 3, "n": 20, "obstacles": 8, "condition": "nominal", "seed": 0, "refused": "cannot see"}]
    rows = aggregate(recs)
    lines = table(rows, ("nominal", "disturbance")).splitlines()
    assert lines[0].split(" | ")[4:] == ["nominal: success / collision-free", "disturbance: success / collision-free |"]
    assert lines[2] == "| 2D | 5 | 0 | ≥ 90 % / ≥ 95 % | 67 % / 100 % | 50 % / 50 % |"
    assert lines[3] == "| 2D | 5 | 4 | – | 100 % / 100 % |  |"  # targets are for the obstacle-free task
    assert lines[4] == "| 3D | 20 | 8 | – | refused |  |"


def test_ppo_results_cache_drops_records_of_other_code(tmp_path):
    """A cached episode is reused only when today's code (and shipped checkpoint) ran
    it: a record of another code version is dropped from the file and run again."""
    import json

    from stt_apps.compare import code_version
    from train.ppo_results import _key, load_cache

    job = {"dim": 2, "n": 5, "obstacles": 0, "condition": "nominal", "seed": 1,
           "checkpoint": "shipped", "allow_unseen_obstacles": False, "success": True}
    today = {**job, "code_version": code_version()}
    old = {**job, "seed": 2, "code_version": "0" * 12}
    legacy = {**job, "seed": 3}                      # written before records had a version
    cache = tmp_path / "episodes.jsonl"
    cache.write_text("".join(json.dumps(r) + "\n" for r in (today, old, legacy)))
    done, stale = load_cache(cache)
    assert stale == 2 and list(done) == [_key(today)]
    assert [json.loads(line)["seed"] for line in cache.read_text().splitlines()] == [1]
    assert load_cache(tmp_path / "missing.jsonl") == ({}, 0)
