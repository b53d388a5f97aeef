"""Where the benchmark scripts write: one ``--out DIR`` convention for all of them.

Each script prints its table and writes it (and any figure) into a directory:
``out/benchmarks/`` under the current directory by default (git-ignored), the
shipped tables in ``docs/benchmarks/`` only when asked (``--out docs/benchmarks``).
"""
from __future__ import annotations

import argparse
from pathlib import Path

DEFAULT_DIR = Path("out") / "benchmarks"


def add_out_argument(parser: argparse.ArgumentParser, files: str) -> None:
    """``--out DIR`` (a directory; ``files`` names what the script writes there)."""
    parser.add_argument("--out", type=Path, default=DEFAULT_DIR, metavar="DIR",
                        help=f"directory for {files} (default {DEFAULT_DIR}/; "
                             "--out docs/benchmarks rewrites the shipped tables)")


def write(out_dir: str | Path, name: str, text: str) -> Path:
    """Write ``text`` to ``out_dir/name`` (the directory is created) and say so."""
    path = Path(out_dir) / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    print(f"wrote {path}")
    return path
