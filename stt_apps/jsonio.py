"""Strict JSON for every file stt-env writes.

One convention: a non-finite float is written as the string ``"inf"``,
``"-inf"`` or ``"nan"`` (``float()`` reads each back), never as the bare
``Infinity`` / ``NaN`` tokens that Python's ``json`` emits by default and strict
parsers (JavaScript's ``JSON.parse``, ``jq``, Rust's serde_json) reject.
:func:`dumps` enforces it (``allow_nan=False``: a stray non-finite float raises
instead of being written); :func:`restore_floats` turns the strings back into
floats for the keys that hold numbers.
"""
from __future__ import annotations

import json
import math

import numpy as np

NON_FINITE = ("inf", "-inf", "nan")


def jsonable(x):
    """``x`` with numpy scalars and arrays as plain Python values, tuples as lists,
    keys as strings and non-finite floats as ``"inf"`` / ``"-inf"`` / ``"nan"``."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if math.isfinite(v) else str(v)
    if isinstance(x, (np.integer, np.bool_)):
        return x.item()
    return x


def dumps(obj, **kw) -> str:
    """Strict JSON text of ``obj`` (through :func:`jsonable`)."""
    return json.dumps(jsonable(obj), allow_nan=False, **kw)


def restore_floats(value):
    """``"inf"`` / ``"-inf"`` / ``"nan"`` as floats; any other value unchanged."""
    if isinstance(value, str) and value in NON_FINITE:
        return float(value)
    return value
