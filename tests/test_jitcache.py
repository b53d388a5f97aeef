"""The stale-cache guard (stt_env/jitcache.py): an edit to any jitted source takes
effect in the next process, even in a callee of another file, which numba's own
cache key (one file) misses."""
from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from stt_env.jitcache import guard

ROOT = Path(__file__).resolve().parents[1]


def test_guard_stamps_then_clears_only_the_group_when_a_source_changes(tmp_path):
    a, b, other = tmp_path / "a.py", tmp_path / "b.py", tmp_path / "c.py"
    for f in (a, b, other):
        f.write_text(f"# {f.stem}\n")
    cache = tmp_path / "__pycache__"
    cache.mkdir()
    cached = [cache / "a.f-3.py311.nbi", cache / "b.g-7.py311.1.nbc", cache / "c.h-1.py311.nbi"]
    for f in cached:
        f.write_bytes(b"machine code")
    assert guard([a, b])                     # no stamp yet: the group's code goes
    assert [f.exists() for f in cached] == [False, False, True]
    cached[0].write_bytes(b"fresh")
    assert not guard([a, b]) and cached[0].exists()   # sources unchanged: kept
    b.write_text("# b, edited\n")
    assert guard([a, b]) and not cached[0].exists() and cached[2].exists()


@pytest.mark.slow
def test_an_edited_callee_in_another_file_reaches_the_cached_caller(tmp_path):
    """A copy of stt_env: an env observation goes through sensing._sense (cached) and
    its callee spatial.neighbours_within.  After an edit of the callee (no neighbour
    within range any more) the next process sees it; with the guard switched off it
    would keep the cached caller and its old callee."""
    pkg = tmp_path / "stt_env"
    shutil.copytree(ROOT / "stt_env", pkg, ignore=shutil.ignore_patterns("__pycache__"))
    script = (
        "import numpy as np, stt_env\n"
        f"assert stt_env.__file__.startswith({str(tmp_path)!r}), stt_env.__file__\n"
        "from stt_env import nav2d_v0\n"
        "env = nav2d_v0.parallel_env(scenario='random_swap', n_agents=20)\n"
        "obs, _ = env.reset(seed=0)\n"
        "view = env.unwrapped.obs_layout.unpack(np.stack([obs[a] for a in env.agents]))\n"
        "print(int(view['nbr_mask'].sum()))\n")
    env = {**os.environ, "PYTHONPATH": str(tmp_path), "NUMBA_CACHE_DIR": ""}
    env.pop("NUMBA_CACHE_DIR")

    def sensed() -> int:
        out = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, env=env,
                             capture_output=True, text=True, timeout=600)
        assert out.returncode == 0, out.stderr
        return int(out.stdout.split()[-1])

    before = sensed()                                     # compiles and caches
    assert before > 0
    spatial = pkg / "spatial.py"
    source = spatial.read_text()
    assert source.count("if acc <= r2:") == 1
    spatial.write_text(source.replace("if acc <= r2:", "if acc <= 0.0 * r2:"))
    assert sensed() == 0                                  # the edit took effect
