"""What a first run says before it goes quiet: the compiled kernels (numba,
cached on disk next to the sources) compile on their first call in a fresh
install, which takes about a minute with nothing printed.
:func:`compile_notice` tells the CLI whether to say so beforehand."""
from __future__ import annotations

from pathlib import Path

from stt_env.jitcache import cache_dirs

_ROOT = Path(__file__).resolve().parents[1]
# the kernels every episode compiles (the 3D world adds worlds.py, the 2D world does not)
ENV_KERNELS = ("stt_env/sensing.py", "stt_env/spatial.py", "stt_env/fused.py")
STT_KERNELS = tuple(f"policies/stt/kernels/{m}.py" for m in ("advance", "arrays", "control", "grid",
                                                              "scalar", "step"))
NOTICE = "compiling kernels once, about a minute (later runs load them from the cache) ..."


def cached(source: str | Path) -> bool:
    """Whether numba's on-disk cache holds an index for ``source`` at least as new
    as the file (numba recompiles a function whose source changed after it)."""
    path = _ROOT / source
    try:
        stamp = path.stat().st_mtime
    except OSError:
        return True  # not our layout (an unusual install): say nothing
    for cache in cache_dirs(path.parent):
        if any(idx.stat().st_mtime >= stamp for idx in cache.glob(f"{path.stem}.*.nbi")):
            return True
    return False


def compile_notice(policies=("stt",)) -> str | None:
    """:data:`NOTICE` when the env's kernels (or, for ``stt`` among ``policies``, the
    STT policy's) are not in the cache yet, else ``None``."""
    files = ENV_KERNELS + (STT_KERNELS if "stt" in policies else ())
    return None if all(cached(f) for f in files) else NOTICE
