"""Comparison harness: executors agree, reports are written."""

import json

import numpy as np
import pytest

from stt_apps import compare
from stt_apps.compare import Plan, aggregate, from_json_record, run_plan, write_report

TIMING = ("act_ms_mean", "act_ms_std")


def _refuse(token):
    raise AssertionError(f"non-strict JSON token {token}")


def _tiny():
    return Plan(methods=("stt", "nominal"), dims=(2,), ns=(3,), conditions=("nominal", "disturbance"),
                seeds=(1000, 1001))


def _strip(records):
    return [{k: v for k, v in r.items() if k not in TIMING} for r in records]


def test_serial_and_process_pool_give_the_same_numbers():
    plan = _tiny()
    serial = run_plan(plan, "serial", progress=False)
    pooled = run_plan(plan, "process", workers=2, progress=False)
    assert len(serial) == len(plan.jobs()) == 8
    assert _strip(serial) == _strip(pooled)
    rows = {(r["method"], r["condition"]): r for r in aggregate(serial)}
    assert rows[("stt", "nominal")]["success_rate"] == 1.0
    assert rows[("nominal", "nominal")]["collision_free_rate"] == 0.0  # antipodal swap collides


@pytest.mark.slow
def test_ray_gives_the_same_numbers_as_serial():
    pytest.importorskip("ray")
    plan = Plan(methods=("stt", "nominal"), dims=(2,), ns=(3,), conditions=("nominal",), seeds=(1000,))
    serial = run_plan(plan, "serial", progress=False)
    remote = run_plan(plan, "ray", workers=2, progress=False)
    assert _strip(serial) == _strip(remote)


def test_report_files(tmp_path):
    plan = Plan(methods=("nominal",), dims=(2,), ns=(3,), conditions=("nominal",), seeds=(1000,))
    records = run_plan(plan, progress=False)
    path = write_report(records, plan, tmp_path, wall_seconds=1.0)
    text = path.read_text()
    assert "Strict TRAS success rate" in text and "| nominal | 2 | 3 | 0 | 0 % |" in text
    raw = (tmp_path / "comparison.json").read_text()
    data = json.loads(raw, parse_constant=_refuse)         # strict JSON: no bare Infinity / NaN
    assert [from_json_record(r) for r in data["records"]] == records
    assert data["records"][0]["min_clearance_obstacles"] == "inf"     # no obstacles in range
    assert (tmp_path / "success_rates.png").stat().st_size > 0
    assert (tmp_path / "time_per_step.png").stat().st_size > 0


def test_unknown_executor_is_rejected():
    with pytest.raises(ValueError, match="executor"):
        run_plan(_tiny(), "threads", progress=False)


def test_interrupted_sweep_resumes_from_its_cache(tmp_path):
    plan = Plan(methods=("nominal",), dims=(2,), ns=(3,), conditions=("nominal",), seeds=(1000, 1001, 1002))
    cache = tmp_path / "new_dir" / "episodes.jsonl"      # the output folder need not exist
    full = run_plan(plan, progress=False, cache=cache)
    lines = cache.read_text().splitlines()
    assert len(lines) == 3
    cache.write_text("\n".join(lines[:2]) + "\n")  # as if killed after two episodes
    resumed = run_plan(plan, progress=False, cache=cache)
    assert _strip(resumed) == _strip(full)
    assert len(cache.read_text().splitlines()) == 3  # only the missing episode ran again


def test_quick_plan_has_every_baseline_with_and_without_its_deadlock_resolution():
    from stt_apps.compare import BASELINES, policy_spec

    methods = Plan.quick().methods
    for b in BASELINES:
        assert b in methods and b + "_literal" in methods
        assert policy_spec(b) == (b, {})
        assert policy_spec(b + "_literal") == (b, {"deadlock_resolution": False})
    with pytest.raises(ValueError, match="literal"):
        policy_spec("stt_literal")


def test_quick_compare_cli_writes_both_variants(tmp_path, capsys):
    from stt_apps.cli import main

    out = tmp_path / "quick"
    assert main(["compare", "--quick", "--methods", "sbc", "sbc_literal", "--no-progress",
                 "--out", str(out)]) == 0
    data = json.loads((out / "comparison.json").read_text())
    assert data["plan"]["seeds"] == [1000, 1001] and data["plan"]["conditions"] == ["nominal", "disturbance"]
    rows = {(r["method"], r["condition"]): r for r in data["rows"]}
    assert set(rows) == {(m, c) for m in ("sbc", "sbc_literal") for c in ("nominal", "disturbance")}
    # the literal method stalls in the symmetric swap; with its deadlock resolution it arrives
    assert rows[("sbc_literal", "nominal")]["success_rate"] == 0.0
    assert rows[("sbc_literal", "nominal")]["deadlock_rate"] == 1.0
    assert rows[("sbc", "nominal")]["success_rate"] == 1.0
    text = (out / "comparison.md").read_text()
    assert "| sbc_literal | 2 | 5 | 0 |" in text and "| sbc | 2 | 5 | 0 |" in text


def test_custom_plan_from_the_command_line():
    import argparse

    from stt_apps.compare import plan_from_args

    args = argparse.Namespace(quick=False, methods=["orca", "orca_literal"], dims=[2], ns=[5, 10],
                              conditions=["nominal"], seeds=3, seed_base=5000)
    plan = plan_from_args(args)
    assert plan.seeds == (5000, 5001, 5002) and plan.ns == (5, 10) and plan.dims == (2,)
    assert plan.obstacles == (0, 4, 8)          # the full study's default obstacle axis
    assert len(plan.jobs()) == 2 * 2 * 3 * 3
    with pytest.raises(ValueError, match="condition"):
        plan_from_args(argparse.Namespace(**{**vars(args), "conditions": ["windy"]}))
    with pytest.raises(ValueError, match="literal"):
        plan_from_args(argparse.Namespace(**{**vars(args), "methods": ["ppo_literal"]}))

# --- nothing lost in long sweeps: kills, half-written and corrupt records -------------
import os  # noqa: E402
import signal  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import textwrap  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SEEDS = tuple(range(1000, 1006))


def _sweep_plan():
    return Plan(methods=("nominal",), dims=(2,), ns=(3,), conditions=("nominal",), seeds=SEEDS)


@pytest.fixture(scope="module")
def uninterrupted():
    return _strip(run_plan(_sweep_plan(), progress=False))


def _sweep_in_subprocess(cache, kill_mid_record_at=None, hold_after=None):
    """Start the sweep of _sweep_plan() in a fresh interpreter writing ``cache``;
    it SIGKILLs itself halfway through writing record ``kill_mid_record_at``; after
    writing record ``hold_after`` it says so on its stdout and blocks reading its
    stdin (so a kill from outside lands mid-sweep, with no clock involved)."""
    script = textwrap.dedent(f"""
        import json, os, signal, sys
        from stt_apps import compare
        real_append, written = compare._append, [0]
        def append(sink, rec):
            written[0] += 1
            if written[0] == {kill_mid_record_at!r}:
                line = json.dumps(rec) + "\\n"
                sink.write(line[: len(line) // 2]); sink.flush()
                os.kill(os.getpid(), signal.SIGKILL)
            real_append(sink, rec)
            if written[0] == {hold_after!r}:
                print("written", written[0], flush=True)
                sys.stdin.read()   # until the parent kills this process
        compare._append = append
        plan = compare.Plan(methods=("nominal",), dims=(2,), ns=(3,), conditions=("nominal",),
                            seeds={SEEDS!r})
        compare.run_plan(plan, progress=False, cache={str(cache)!r})
    """)
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    return subprocess.Popen([sys.executable, "-c", script], env=env, cwd=ROOT,
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)


def test_sweep_killed_while_writing_a_record_resumes_with_the_same_rows(tmp_path, uninterrupted):
    cache = tmp_path / "episodes.jsonl"
    proc = _sweep_in_subprocess(cache, kill_mid_record_at=3)
    proc.communicate(timeout=600)   # bounds only a hung subprocess
    assert proc.returncode == -signal.SIGKILL
    text = cache.read_text()
    assert text.count("\n") == 2 and not text.endswith("\n")  # two records and half of the third
    with pytest.warns(RuntimeWarning, match="line 3: a half-written last record"):
        resumed = run_plan(_sweep_plan(), progress=False, cache=cache)
    assert _strip(resumed) == uninterrupted
    lines = cache.read_text().splitlines()
    assert len(lines) == len(SEEDS) and all(json.loads(line) for line in lines)
    assert run_plan(_sweep_plan(), progress=False, cache=cache) == resumed  # nothing left to run


def test_sweep_killed_from_outside_resumes_with_the_same_rows(tmp_path, uninterrupted):
    cache = tmp_path / "episodes.jsonl"
    proc = _sweep_in_subprocess(cache, hold_after=2)
    said = proc.stdout.readline()   # blocks until two records are on disk (or the child died)
    assert said == "written 2\n", f"the sweep did not reach its second record: {said!r}"
    proc.send_signal(signal.SIGKILL)
    assert proc.wait(timeout=60) == -signal.SIGKILL
    proc.stdin.close()
    proc.stdout.close()
    assert cache.read_text().count("\n") == 2
    resumed = run_plan(_sweep_plan(), progress=False, cache=cache)
    assert _strip(resumed) == uninterrupted


def test_half_written_last_line_is_dropped_and_its_episode_rerun(tmp_path, uninterrupted):
    cache = tmp_path / "episodes.jsonl"
    run_plan(_sweep_plan(), progress=False, cache=cache)
    lines = cache.read_text().splitlines()
    cache.write_text("\n".join(lines[:3]) + "\n" + lines[3][: len(lines[3]) // 2])  # killed mid-record
    with pytest.warns(RuntimeWarning, match="half-written"):
        resumed = run_plan(_sweep_plan(), progress=False, cache=cache)
    assert _strip(resumed) == uninterrupted
    # the half record was cut from the file; its episode and the missing ones ran again
    assert [json.loads(x)["seed"] for x in cache.read_text().splitlines()] == list(SEEDS)


def test_complete_last_record_without_its_newline_is_kept(tmp_path, uninterrupted):
    cache = tmp_path / "episodes.jsonl"
    run_plan(_sweep_plan(), progress=False, cache=cache)
    lines = cache.read_text().splitlines()
    cache.write_text("\n".join(lines[:4]))  # killed between the record and its newline
    resumed = run_plan(_sweep_plan(), progress=False, cache=cache)
    assert _strip(resumed) == uninterrupted
    assert len(cache.read_text().splitlines()) == len(SEEDS)


@pytest.mark.parametrize("bad", ['{"method": "nominal", "dim": 2', "not json", "[1, 2]", '{"seed": 1000}'])
def test_corrupt_line_elsewhere_raises_naming_file_and_line(tmp_path, bad):
    cache = tmp_path / "episodes.jsonl"
    plan = Plan(methods=("nominal",), dims=(2,), ns=(3,), conditions=("nominal",), seeds=(1000, 1001))
    run_plan(plan, progress=False, cache=cache)
    good = cache.read_text().splitlines()
    cache.write_text("\n".join([good[0], bad, good[1]]) + "\n")
    with pytest.raises(ValueError, match=rf"{cache.name}, line 2: (corrupt|not an episode)"):
        run_plan(plan, progress=False, cache=cache)


# --- the cache is validated on read and keyed by code version; nothing is deleted --------
def _two_seed_cache(tmp_path):
    plan = Plan(methods=("nominal",), dims=(2,), ns=(3,), conditions=("nominal",), seeds=(1000, 1001))
    cache = tmp_path / "episodes.jsonl"
    first = run_plan(plan, progress=False, cache=cache)
    return plan, cache, first, cache.read_text().splitlines()


@pytest.mark.parametrize("spoil", [
    lambda rec: {k: rec[k] for k in ("method", "dim", "n", "condition", "seed", "code_version")},  # no metrics
    lambda rec: {**rec, "success": "yes"},                     # a wrong-typed metric
    lambda rec: {**rec, "min_clearance_agents": None},         # a missing number
    lambda rec: {**rec, "seed": [1001]},                       # an unhashable key
    lambda rec: {**rec, "steps": True},                        # a bool is not a count
])
def test_invalid_record_is_named_set_aside_and_rerun(tmp_path, spoil):
    plan, cache, first, lines = _two_seed_cache(tmp_path)
    bad = json.dumps(spoil(json.loads(lines[1])))
    original = lines[0] + "\n" + bad + "\n"
    cache.write_text(original)
    with pytest.warns(RuntimeWarning, match=r"line 2: .*moved to episodes\.jsonl\.aside-1"):
        resumed = run_plan(plan, progress=False, cache=cache)
    assert _strip(resumed) == _strip(first)
    assert (tmp_path / "episodes.jsonl.aside-1").read_text() == original      # nothing lost
    assert [json.loads(x)["seed"] for x in cache.read_text().splitlines()] == [1000, 1001]
    assert run_plan(plan, progress=False, cache=cache) == resumed             # clean now


def test_records_of_other_code_are_rerun_and_said(tmp_path):
    plan, cache, first, lines = _two_seed_cache(tmp_path)
    old = [json.loads(x) for x in lines]
    old[0]["code_version"] = "000000000000"
    del old[1]["code_version"]                                   # a record from before versions
    cache.write_text("".join(json.dumps(r) + "\n" for r in old))
    with pytest.warns(RuntimeWarning, match=r"2 record\(s\) from other code .*line 1 \(000000000000\)"):
        resumed = run_plan(plan, progress=False, cache=cache)
    assert _strip(resumed) == _strip(first)
    assert all(r["code_version"] == compare.code_version() for r in resumed)
    assert len((tmp_path / "episodes.jsonl.aside-1").read_text().splitlines()) == 2


def test_one_json_array_without_newline_is_refused_not_truncated(tmp_path):
    plan, cache, first, lines = _two_seed_cache(tmp_path)
    array = ("[" + ", ".join(lines) + "]").encode()
    cache.write_bytes(array)
    with pytest.raises(ValueError, match=rf"{cache.name}, line 1: not an episode record"):
        run_plan(plan, progress=False, cache=cache)
    assert cache.read_bytes() == array


def test_half_written_tail_is_kept_aside(tmp_path):
    plan, cache, first, lines = _two_seed_cache(tmp_path)
    half = lines[1][: len(lines[1]) // 2]
    cache.write_text(lines[0] + "\n" + half)
    with pytest.warns(RuntimeWarning, match="half-written"):
        run_plan(plan, progress=False, cache=cache)
    assert (tmp_path / "episodes.jsonl.partial").read_text() == half + "\n"


def test_code_version_follows_the_sources(tmp_path, monkeypatch):
    version = compare.code_version()
    assert len(version) == 12 and version == compare.code_version()
    compare.code_version.cache_clear()
    monkeypatch.setattr(compare, "RECORD_FORMAT", compare.RECORD_FORMAT + 1)
    try:
        assert compare.code_version() != version
    finally:
        compare.code_version.cache_clear()


def test_replot_redraws_from_json_without_running(tmp_path, monkeypatch):
    plan = Plan(methods=("stt", "nominal", "sbc_literal"), dims=(2,), ns=(3,), conditions=("nominal",),
                seeds=(1000,))
    records = run_plan(plan, progress=False)
    write_report(records, plan, tmp_path, wall_seconds=1.0)
    monkeypatch.setattr(compare, "run_job", lambda job: pytest.fail("replot ran an episode"))
    paths = compare.replot(tmp_path / "comparison.json", tmp_path / "again")
    assert [p.name for p in paths] == ["success_rates.png", "time_per_step.png", "social_share.png"]
    assert all(p.stat().st_size > 1000 for p in paths)


def test_obstacles_are_an_axis_of_every_cell(tmp_path):
    plan = Plan(methods=("nominal",), dims=(2,), ns=(3,), conditions=("nominal",), seeds=(1000,),
                obstacles=(0, 2))
    records = run_plan(plan, progress=False)
    assert [r["obstacles"] for r in records] == [0, 2]
    assert records[0]["min_clearance_obstacles"] == float("inf")
    assert records[1]["min_clearance_obstacles"] < float("inf")     # the orbiting balls are there
    text = write_report(records, plan, tmp_path, wall_seconds=1.0).read_text()
    assert "| nominal | 2 | 3 | 0 |" in text and "| nominal | 2 | 3 | 2 |" in text
    assert "issue" not in text.lower()                              # no history in reports


def test_method_colours_are_fixed_and_distinct():
    from matplotlib.colors import to_rgb

    from stt_apps.plotting import method_style

    styles = {m: method_style(m) for m in compare.METHODS}
    assert len({tuple(np.round(to_rgb(s["color"]), 3)) for s in styles.values()}) == len(compare.METHODS)
    assert styles["stt"] == method_style("stt")
    assert styles["sbc_literal"]["edgecolor"] == styles["sbc"]["color"] and styles["sbc_literal"]["hatch"]


# --- the tightness study -------------------------------------------------------------
def test_tightness_is_an_axis_and_every_record_names_its_t_c_rule(tmp_path):
    from stt_apps.compare import write_tightness_report

    plan = Plan(methods=("stt", "nominal"), dims=(2,), ns=(3,), conditions=("nominal",),
                seeds=(1000,), tightness=(0.5, 4.0))
    records = run_plan(plan, progress=False)
    assert len(records) == 4
    for r in records:
        assert r["t_c_rule"] == "tightness"
        assert r["tightness_posed"] == pytest.approx(r["tightness"])
        assert r["stt_tightness_min"] == pytest.approx(2.5, abs=0.05)   # order 1: STT's rule 2
    stt = {r["tightness"]: r for r in records if r["method"] == "stt"}
    assert stt[4.0]["success"] and not stt[0.5]["all_reached_by_tc"]     # below t_opt: nobody on time
    rows = aggregate(records)
    assert sorted(r["tightness"] for r in rows) == [0.5, 0.5, 4.0, 4.0]
    path = write_tightness_report(records, plan, tmp_path, wall_seconds=1.0)
    text = path.read_text()
    assert "STT feasible from k = 2.50" in text
    assert "| stt | strict success | 0 % | 100 % |" in text
    assert (tmp_path / "tightness.png").stat().st_size > 0
    data = json.loads((tmp_path / "tightness.json").read_text(), parse_constant=_refuse)
    assert compare.plan_from_json(data["plan"]).tightness == (0.5, 4.0)


def test_default_records_say_the_env_set_t_c():
    plan = Plan(methods=("nominal",), dims=(2,), ns=(3,), conditions=("nominal",), seeds=(1000,))
    (rec,) = run_plan(plan, progress=False)
    assert rec["t_c_rule"] == "default" and rec["tightness"] is None
    assert rec["tightness_posed"] >= 4.0 - 1e-9             # the env's default k for order 1
    given = Plan(**{**plan.__dict__, "settings": json.dumps({"t_c": 9.0})})
    assert run_plan(given, progress=False)[0]["t_c_rule"] == "given"


def test_tightness_plan_from_the_command_line():
    import argparse

    from stt_apps.compare import TIGHTNESS, TIGHTNESS_METHODS, plan_from_args

    base = dict(quick=False, methods=None, dims=None, ns=None, conditions=None, seeds=None,
                seed_base=None, tightness=[])
    plan = plan_from_args(argparse.Namespace(**base))
    assert plan.tightness == TIGHTNESS and plan.methods == TIGHTNESS_METHODS
    assert plan.ns == (10,) and plan.dims == (2, 3) and plan.conditions == ("nominal", "both")
    assert len(plan.seeds) == 25
    plan = plan_from_args(argparse.Namespace(**{**base, "tightness": [3, 1.5, 3], "ns": [5]}))
    assert plan.tightness == (1.5, 3.0) and plan.ns == (5,)
    with pytest.raises(ValueError, match="--tightness"):
        plan_from_args(argparse.Namespace(**{**base, "tightness": [0.0]}))
    with pytest.raises(ValueError, match="--tightness"):
        plan_from_args(argparse.Namespace(**{**base, "settings": {"t_c": 9.0}}))


def test_every_record_carries_its_encounters_and_the_report_reads_them(tmp_path):
    plan = Plan(methods=("stt", "sbc"), dims=(2,), ns=(5,), conditions=("nominal",), seeds=(1000,))
    records = run_plan(plan, progress=False)
    for r in records:
        assert r["encounters"], r["method"]                 # a 5-agent swap has encounters
        for s_k, s_l, lateral, delay, rule in r["encounters"]:
            assert 0.0 < s_k < 1.0 and 0.0 < s_l < 1.0
            assert lateral is None or 0.0 <= lateral <= 1.0
        expected = {"stt": lambda a, b: a / (a + b), "sbc": lambda a, b: 0.5}[r["method"]]
        assert all(e[4] == pytest.approx(expected(e[0], e[1]), abs=1e-4) for e in r["encounters"])
    rows = {r["method"]: r for r in aggregate(records)}
    assert rows["stt"]["yield_count"] > 0 and rows["stt"]["yield_from_phi"] is not None
    assert rows["stt"]["yield_from_rule"] == pytest.approx(rows["stt"]["yield_from_phi"], abs=1e-3)  # rule kept to 4 decimals
    text = write_report(records, plan, tmp_path, wall_seconds=1.0).read_text()
    assert "## Who gives way: the social metric" in text
    assert f"| stt | 2 | 5 | 0 | nominal | {rows['stt']['yield_count']} |" in text
    assert (tmp_path / "social_share.png").stat().st_size > 0
