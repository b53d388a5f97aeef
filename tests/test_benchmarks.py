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
