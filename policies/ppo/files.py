"""The files of a PPO checkpoint: its JSON training config and an SB3 ``.zip``
(loaded with torch and stable-baselines3, imported only here and only when
called)."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path


def load_config(path: str | Path) -> dict:
    """The training config saved next to checkpoint ``path`` (``{}`` when absent);
    a config that is not a JSON object raises ``ValueError`` naming the file."""
    cfg = Path(path).with_suffix(".json")
    if not cfg.exists():
        return {}
    try:
        config = json.loads(cfg.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ValueError(f"PPO training config {cfg} is corrupt: {err}") from None
    if not isinstance(config, dict):
        raise ValueError(f"PPO training config {cfg} must hold a JSON object, got {type(config).__name__}")
    return config


def load_checkpoint(path: Path, device: str = "cpu"):
    """``PPO.load(path)`` (needs torch and stable-baselines3), or ``ValueError``
    naming the file when it is not a whole SB3 checkpoint (a truncated or
    damaged zip, a file of another kind): the archive's CRCs are checked first,
    then SB3's own errors are reported as one."""
    try:
        with zipfile.ZipFile(path) as archive:
            broken = archive.testzip()
    except (zipfile.BadZipFile, OSError, EOFError) as err:
        raise ValueError(f"PPO checkpoint {path} is not a readable zip archive (truncated or "
                         f"damaged?): {err}") from None
    if broken is not None:
        raise ValueError(f"PPO checkpoint {path} is damaged: member {broken!r} fails its CRC check")
    try:
        from stable_baselines3 import PPO
    except ImportError as err:
        raise ValueError(f"PPO checkpoint {path} is an SB3 .zip, which needs torch and stable-baselines3 "
                         f"(pip install -e \".[rl]\"; {err}); or export it once where they are installed "
                         f"(python -m policies.ppo.export {path}) and pass the .npz") from None
    try:
        return PPO.load(path, device=device)
    except Exception as err:  # noqa: BLE001 - SB3 / torch raise many kinds; name the file
        raise ValueError(f"PPO checkpoint {path} could not be loaded as an SB3 PPO model "
                         f"({type(err).__name__}: {err})") from None
