"""benchmarks/stt_step.py: its warm replay ("tight") does the same work as the
in-loop step it is compared with (no timing is asserted)."""
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
stt_step = pytest.importorskip("stt_step")


@pytest.mark.parametrize("dim", [2, 3])
def test_tight_replay_reproduces_the_loop_bitwise(dim):
    from stt_env import nav2d_v0, nav3d_v0

    mod = nav2d_v0 if dim == 2 else nav3d_v0
    loop = stt_step.InLoop(mod, 5)
    loop.run(4, record=False)
    outputs, calls = [], [0]

    def capture(step, batch, fws, iws, idx, flags, actions):
        needed = step(batch, fws, iws, idx, flags, actions)
        if calls[0] % 5 == 0:
            outputs.append((actions.copy(), fws.copy()))
        calls[0] += 1
        return needed

    with stt_step.kernel_hook(capture):
        loop.run(30, record=False)
    tight = stt_step.TightLoop(mod, 5, warmup=4, steps=30, stride=5)
    tight.run(2)
    assert len(tight.states) == len(outputs) == 6
    for (actions, fws), work in zip(outputs, tight.work):
        np.testing.assert_array_equal(work[5], actions)
        np.testing.assert_array_equal(work[1], fws)
    assert all(len(u) == 2 for u in tight.us) and tight.median() > 0


def test_whole_episode_times_every_step_but_the_first():
    from stt_env import nav2d_v0

    us = stt_step.whole_episode(nav2d_v0, 3, max_cycles=40)
    assert us.shape == (39,) and np.all(us > 0)


def test_scale_finds_the_mpe_peer_or_says_why(monkeypatch, tmp_path):
    """benchmarks/scale.py finds simple_spread in whichever version the installed
    mpe2 ships (v3 or v4), and every row it does not measure carries a reason."""
    import re
    import types

    scale = pytest.importorskip("scale")
    pytest.importorskip("mpe2", reason="needs the bench extra: pip install -e '.[bench]'")
    peer, name = scale.mpe_peer()
    assert peer is not None and re.fullmatch(r"simple_spread_v\d+", name), name
    env = peer.parallel_env(N=3)
    env.reset(seed=0)
    assert len(env.agents) == 3
    assert scale.peer_skip_reason(peer, name, 2, 20) is None
    assert scale.peer_skip_reason(peer, name, 3, 5) == "MPE is 2D only"
    assert "n = 20" in scale.peer_skip_reason(peer, name, 2, 100)
    empty = types.ModuleType("mpe2")
    empty.__path__ = [str(tmp_path)]  # an mpe2 without simple_spread
    monkeypatch.setitem(sys.modules, "mpe2", empty)
    peer, why = scale.mpe_peer()
    assert peer is None and "no simple_spread" in why
    assert scale.peer_skip_reason(peer, why, 2, 5) == why


def test_stt_tc_min_runs_stt_at_its_own_minimum_and_writes_its_table(tmp_path):
    import stt_tc_min

    code = stt_tc_min.main(["--seeds", "12000", "--dims", "2", "--ns", "3", "--conditions", "nominal",
                            "--out", str(tmp_path)])
    text = (tmp_path / "stt_tc_min.md").read_text()
    assert code == 0 and "| 2D | nominal | 3 | 2.5" in text and "Held: 1 of 1 episodes." in text


def test_scale_reports_the_per_agent_growth_of_stt_act():
    """The O(n) check of benchmarks/scale.py: per-agent act at n = 1000 over n = 20."""
    scale = pytest.importorskip("scale")
    rows = [dict(dim=3, n=20, act=200.0), dict(dim=3, n=1000, act=5000.0), dict(dim=2, n=20, act=100.0)]
    assert scale.per_agent_growth(rows, 3) == "3D 0.50x"
    assert scale.per_agent_growth(rows, 2) == "2D not measured"
