"""Behaviour fixed bit for bit: trajectories, actions, rewards and monitor summaries of
the golden runs (tools/golden.py) against tests/data/golden.json.  A refactor must
pass unchanged; an intended change of behaviour rewrites the record with
``python tools/golden.py --update`` and says so in its commit."""
from __future__ import annotations

import importlib.util
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("golden", ROOT / "tools" / "golden.py")
golden = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(golden)


def _expected():
    return json.loads(golden.RECORD.read_text())


def test_every_golden_run_is_bit_identical_to_its_record():
    diff = golden.differences(_expected(), golden.record_all())
    assert not diff, "behaviour changed:\n" + "\n".join(diff)


def test_the_golden_comparison_sees_a_one_step_change():
    """The comparison is not blind: a run one step shorter, or from another seed,
    differs from its record, and the first differing step is named."""
    run = golden.RUNS[0]
    name = golden.key(run)
    expected = {name: _expected()[name]}
    other_seed = {name: golden.record(run[0], run[1], run[2], run[3] + 100, run[4])}
    lines = golden.differences(expected, other_seed)
    assert len(lines) == 1 and "positions" in lines[0] and "from step 0" in lines[0]
    shorter = dict(expected[name], steps=expected[name]["steps"] - 1,
                   position_sums=expected[name]["position_sums"][:-1])
    assert golden.differences(expected, {name: shorter}) == [f"{name}: steps differ"]
