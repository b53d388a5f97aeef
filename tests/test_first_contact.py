"""A first run says what it is doing and raises no false warnings: the compile
notice, the paper preset's h1 rule with a tube speed cap, clear errors for the
objects a reader passes first."""
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from stt_apps import firstrun

ROOT = Path(__file__).resolve().parents[1]


def test_compile_notice_only_when_the_cache_is_cold(tmp_path, monkeypatch):
    src = tmp_path / "stt_env" / "sensing.py"
    src.parent.mkdir()
    src.write_text("# kernels\n")
    monkeypatch.setattr(firstrun, "_ROOT", tmp_path)
    monkeypatch.setattr(firstrun, "ENV_KERNELS", ("stt_env/sensing.py",))
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    assert firstrun.compile_notice(("nominal",)) == firstrun.NOTICE          # nothing cached
    index = tmp_path / "stt_env" / "__pycache__" / "sensing._sense-1.py311.nbi"
    index.parent.mkdir()
    index.write_text("")
    assert firstrun.compile_notice(("nominal",)) is None                      # cached
    src.write_text("# edited\n")
    import os

    os.utime(src, (index.stat().st_mtime + 10, index.stat().st_mtime + 10))
    assert firstrun.compile_notice(("nominal",)) == firstrun.NOTICE          # source newer: stale


def test_cli_prints_the_notice_before_compiling(monkeypatch, tmp_path, capsys):
    from stt_apps import cli

    monkeypatch.setattr(cli, "compile_notice", lambda policies: "compiling kernels once, about a minute")
    assert cli.main(["run", "--scenario", "random_swap", "--policy", "nominal", "--max-steps", "3",
                     "--no-video", "--out", str(tmp_path)]) == 0
    assert "compiling kernels once, about a minute" in capsys.readouterr().err


def test_paper_preset_h1_warns_only_without_a_tube_speed_cap():
    from policies.stt import STTConfig, check_assumptions
    from stt_env import scenarios

    tasks = scenarios.specs("swap_circle", rng=0, t_c=5.0 + np.arange(8))   # the paper's t_c
    cfg = STTConfig.for_tasks(tasks)
    assert np.any(cfg.resolve(tasks).h1 * np.array([t["t_c"] for t in tasks]) <= 1.0)  # the paper's h1
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_assumptions(tasks, cfg.resolve(tasks))                 # capped tube: nothing to warn
    literal = STTConfig.for_tasks(tasks)
    literal.tube_speed = np.inf
    with pytest.warns(UserWarning, match=r"h1 > 1/t_c violated .* no tube speed cap"):
        check_assumptions(tasks, literal.resolve(tasks))


def test_feasibility_of_a_task_object_says_what_to_pass():
    from policies.stt import feasibility
    from stt_env import nav2d_v0

    env = nav2d_v0.parallel_env(scenario="swap_circle")
    env.reset(seed=0)
    with pytest.raises(TypeError, match=r"task specs .*not Task.*task_spec\(a\) for a in env.possible_agents"):
        feasibility(env.unwrapped.task)
    specs = [env.unwrapped.task_spec(a) for a in env.possible_agents]
    assert feasibility(specs).feasible


def test_pettingzoo_make_finds_the_envs_once_stt_env_is_imported():
    """PettingZoo 1.27 resolves ids in its in-process registry only (no plugin entry
    points): the README says to import stt_env first, and that is what works."""
    probe = ("import pettingzoo\n"
             "try:\n    pettingzoo.make('parallel', 'stt_env/nav2d_v0')\n"
             "except Exception as e:\n    print('before:', type(e).__name__)\n"
             "import stt_env\n"
             "print('after:', type(pettingzoo.make('parallel', 'stt_env/nav2d_v0')).__name__)\n")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, cwd=ROOT,
                         env={"PYTHONPATH": str(ROOT), "PATH": ""}, timeout=300)
    assert "before: NamespaceNotFound" in out.stdout and "after:" in out.stdout, out.stderr


@pytest.mark.slow
def test_flagship_demo_runs_without_warnings(tmp_path, capsys):
    from stt_apps.cli import main

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert main(["run", "--scenario", "swap_circle", "--policy", "stt", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "tube certificate                  holds" in out
    assert (tmp_path / "snapshot.png").stat().st_size > 10_000
    assert any(p.name.startswith("episode.") and p.stat().st_size > 10_000 for p in tmp_path.iterdir())
