"""Every README code block runs as written, in a fresh venv of the extra it names.

Each ```bash / ```python block carries a tag just above it:
``<!-- readme-test: extra=NAME[, after=HEADING][, long] -->`` (``base`` is
``pip install -e .``; ``after`` runs the block of that section first, in the
same script; ``long`` blocks run only with ``-m long``), or
``<!-- readme-test: skip (reason) -->``. Bash blocks run in a copy of the
working tree with ``bash -e`` (they make their own ``.venv`` there, as a reader
would); python blocks run in a venv made for their extra. A torch extra gets
``pip install torch==2.13.0`` first: the CPU wheel on these machines' disk, in
place of the README's line for PyTorch's CPU index, which CI cannot reach.
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
TAGGED = re.compile(r"(?:<!-- readme-test: (?P<tag>[^>]*?) -->\n)?```(?P<lang>bash|python)\n(?P<code>.*?)```",
                    re.S)
TORCH_EXTRAS = {"rl", "rllib", "torchrl"}
LONG_RUN_S = 240          # a training command of hours: it must start and train this long


@dataclass
class Block:
    heading: str
    lang: str
    code: str
    extra: str | None
    after: str | None
    long: bool
    skip: str | None


def readme_blocks() -> list[Block]:
    text = README.read_text()
    blocks = []
    for m in TAGGED.finditer(text):
        heading = ([h for h in re.findall(r"^#+ (.+)$", text[: m.start()], re.M)] or [""])[-1]
        tag = m.group("tag") or ""
        fields = dict(part.strip().split("=", 1) for part in tag.split(",") if "=" in part)
        blocks.append(Block(heading, m.group("lang"), m.group("code"), fields.get("extra"),
                            fields.get("after"), "long" in [p.strip() for p in tag.split(",")],
                            tag[5:].strip(" ()") if tag.startswith("skip") else None))
    return blocks


def test_every_code_block_is_tagged_with_a_real_extra():
    extras = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["optional-dependencies"])
    blocks = readme_blocks()
    assert len(blocks) >= 9
    headings = {b.heading for b in blocks}
    for b in blocks:
        assert b.skip or b.extra, f"README block under {b.heading!r} has no readme-test tag"
        assert b.skip or b.extra == "base" or b.extra in extras, f"{b.heading!r}: unknown extra {b.extra!r}"
        assert b.after is None or b.after in headings, f"{b.heading!r}: after={b.after!r} names no section"


def _copy_tree(dst: Path) -> Path:
    """The working tree without venvs, outputs and caches of tools (numba's on-disk
    cache comes along with its file times, as in a clone that ran before)."""
    ignore = shutil.ignore_patterns(".venv", "out", ".git", ".hypothesis", ".pytest_cache", "mutants",
                                    "*.egg-info", "build")
    shutil.copytree(ROOT, dst, ignore=ignore, symlinks=True)
    return dst


def _clean_env() -> dict:
    """The environment without the running venv: a reader's shell."""
    env = {k: v for k, v in os.environ.items() if k not in ("VIRTUAL_ENV", "PYTHONPATH", "PYTHONHOME")}
    venv_bin = str(Path(sys.prefix) / "bin")
    env["PATH"] = os.pathsep.join(p for p in env.get("PATH", "").split(os.pathsep) if p != venv_bin)
    return env


def _sh(script: str, cwd: Path, timeout: float) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", "-euo", "pipefail", "-c", script], cwd=cwd, env=_clean_env(),
                          capture_output=True, text=True, timeout=timeout)


def _base_python() -> str:
    return getattr(sys, "_base_executable", sys.executable)


def _venv(tree: Path, extra: str, timeout: float = 1800) -> Path:
    venv = tree / f".venv-{extra}"
    spec = "." if extra == "base" else f".[{extra}]"
    torch = f'"{venv}/bin/pip" install -q torch==2.13.0 && ' if extra in TORCH_EXTRAS else ""
    out = _sh(f'"{_base_python()}" -m venv "{venv}" && {torch}"{venv}/bin/pip" install -q -e "{spec}"',
              tree, timeout)
    assert out.returncode == 0, out.stderr[-3000:]
    return venv


def _python_script(block: Block, blocks: list[Block]) -> str:
    before = [b.code for b in blocks if b.after is None and b.heading == block.after and b.lang == "python"]
    return "\n".join([*before, block.code])


@pytest.mark.slow
def test_quickstart_demo_and_base_blocks_in_fresh_venvs(tmp_path):
    """Quickstart 1 as written (its own .venv with the video extra, no torch), then
    in a venv of the bare install: no torch, the base blocks without warnings."""
    tree = _copy_tree(tmp_path / "tree")
    blocks = readme_blocks()
    demo = next(b for b in blocks if b.extra == "video")
    first = demo.code.split("\n\n")[0]                      # 1. the demo; 2. is the test suite itself
    out = _sh(first, tree, 1800)
    assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-3000:]
    assert "tube certificate                  holds" in out.stdout
    assert "Warning" not in out.stderr, out.stderr[-2000:]
    assert (tree / "out" / "demo" / "snapshot.png").exists() and (tree / "out" / "demo" / "episode.mp4").exists()
    venv = _venv(tree, "base")
    python = str(venv / "bin" / "python")
    probe = subprocess.run([python, "-c", "import importlib.util as u; print(u.find_spec('torch'))"],
                           capture_output=True, text=True, env=_clean_env(), cwd=tmp_path)
    assert probe.stdout.strip() == "None", "the base install pulled torch"
    for block in (b for b in blocks if b.extra == "base" and b.lang == "python"):
        run = subprocess.run([python, "-W", "error::UserWarning", "-W", "error::RuntimeWarning", "-c",
                              _python_script(block, blocks)], capture_output=True, text=True,
                             env=_clean_env(), cwd=tmp_path, timeout=1800)
        assert run.returncode == 0, f"{block.heading}: {run.stderr[-3000:]}"
    stt_env = str(venv / "bin" / "stt-env")
    run = subprocess.run([stt_env, "compare", "--quick", "--methods", "stt", "nominal", "sbc", "--no-progress",
                          "--out", str(tmp_path / "quick")], capture_output=True, text=True,
                         env=_clean_env(), cwd=tmp_path, timeout=1800)
    assert run.returncode == 0 and "Warning" not in run.stderr, run.stderr[-3000:]


def _extra_blocks():
    return [pytest.param(b, id=f"{b.extra}:{b.lang}:{b.heading[:30]}", marks=pytest.mark.long)
            for b in readme_blocks() if b.extra not in (None, "base", "video")]


@pytest.mark.parametrize("block", _extra_blocks())
def test_extra_block_runs_as_written(block, tmp_path):
    tree = _copy_tree(tmp_path / "tree")
    blocks = readme_blocks()
    venv = _venv(tree, block.extra)
    if block.lang == "python":
        run = subprocess.run([str(venv / "bin" / "python"), "-c", _python_script(block, blocks)],
                             capture_output=True, text=True, env=_clean_env(), cwd=tree, timeout=3600)
        assert run.returncode == 0, run.stderr[-3000:]
        return
    script = f'. "{venv}/bin/activate"\n' + block.code
    proc = subprocess.Popen(["bash", "-euo", "pipefail", "-c", script], cwd=tree, env=_clean_env(),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        log, _ = proc.communicate(timeout=LONG_RUN_S if block.long else 3600)
        assert proc.returncode == 0, log[-3000:]
    except subprocess.TimeoutExpired:           # hours of training: it started and is training
        proc.kill()
        log, _ = proc.communicate()
        assert block.long and "Traceback" not in log, log[-3000:]
