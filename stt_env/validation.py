"""Checks of user-given keywords, used where a keyword enters (env, scenarios, policies).

Every check takes the keyword's ``name`` and its ``value`` and returns the
value in canonical form (``int``, ``float``, ``bool``, a float array) or
raises

* :class:`KeywordTypeError` when the value has the wrong type (a string for a
  number, a float for an integer, a list where a scalar is expected): a
  ``TypeError`` that is also a ``ValueError`` (as numpy's ``AxisError`` is both
  a ``ValueError`` and an ``IndexError``), so code that caught the
  ``ValueError`` a bad keyword used to raise keeps working, and
* ``ValueError`` when it has the right type but lies outside what the keyword
  accepts (0 agents, a negative radius, NaN, inf, a wrong shape, a value
  beyond the cap),

with a message that names the keyword and what it accepts, e.g.
``n_agents must be an integer in [1, 10000], got 2.5 (float)``.

Integers are integers (docs/decisions.md, "Keyword validation"): Python
``int`` and numpy integers are accepted, ``bool`` and every float are not,
not even an integral one like ``2.0``: ``n_agents=2.5`` would otherwise have
to be rounded or truncated silently, and ``2.0`` usually comes from a
computation that could as well have given ``2.5``.

Real numbers must be finite, and physical sizes are capped (``LARGE``): a
length, time or speed beyond 10^6 (m, s, m/s) is refused, since float32
observations resolve positions there to centimetres and squared distances of
larger values overflow. Counts that size arrays are capped too
(``MAX_AGENTS``, ``MAX_OBSTACLES``, ``MAX_TOKENS``), so a huge value fails at
once instead of exhausting memory.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence

import numpy as np

LARGE = 1e6  # cap of physical sizes: lengths (m), times (s), speeds (m/s), gains
MIN_BODY_RADIUS = 1e-6  # m: smallest body (far below, the 2D moment of inertia mass r^2 / 2 underflowed to 0)
MAX_AGENTS = 10_000  # agents in one task (the scale benchmark runs 1000)
MAX_OBSTACLES = 10_000  # obstacles in one task
MAX_TOKENS = 1_024  # neighbour or obstacle token slots in one observation
MAX_SUBSTEPS = 1_000  # physics sub-steps per env step


class KeywordTypeError(TypeError, ValueError):
    """A keyword of the wrong type (both a ``TypeError`` and a ``ValueError``)."""


def _kind(value) -> str:
    return type(value).__name__


def _interval(low, high, low_open=False, high_open=False) -> str:
    lo = "-inf" if low is None else f"{low:g}" if isinstance(low, float) else str(low)
    hi = "inf" if high is None else f"{high:g}" if isinstance(high, float) else str(high)
    return f"{'(' if low_open or low is None else '['}{lo}, {hi}{')' if high_open or high is None else ']'}"


def integer(name: str, value, low: int | None = None, high: int | None = None) -> int:
    """``value`` as an ``int`` in ``[low, high]`` (``None``: unbounded)."""
    what = f"an integer in {_interval(low, high)}"
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (numbers.Integral, np.integer)):
        raise KeywordTypeError(f"{name} must be {what}, got {value!r} ({_kind(value)})")
    v = int(value)
    if (low is not None and v < low) or (high is not None and v > high):
        raise ValueError(f"{name} must be {what}, got {v}")
    return v


def real(name: str, value, low: float | None = None, high: float | None = None, *,
         low_open: bool = False, high_open: bool = False) -> float:
    """``value`` as a finite ``float`` in the interval given by ``low``, ``high``
    (closed unless ``low_open`` / ``high_open``; ``None``: unbounded)."""
    what = f"a finite number in {_interval(low, high, low_open, high_open)}"
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (numbers.Real, np.floating, np.integer)):
        raise KeywordTypeError(f"{name} must be {what}, got {value!r} ({_kind(value)})")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be {what}, got {v}")
    if low is not None and (v < low or (low_open and v == low)):
        raise ValueError(f"{name} must be {what}, got {v}")
    if high is not None and (v > high or (high_open and v == high)):
        raise ValueError(f"{name} must be {what}, got {v}")
    return v


def positive(name: str, value, high: float = LARGE) -> float:
    """A finite number in ``(0, high]`` (a length, time, speed or gain)."""
    return real(name, value, 0.0, high, low_open=True)


def nonnegative(name: str, value, high: float = LARGE) -> float:
    """A finite number in ``[0, high]``."""
    return real(name, value, 0.0, high)


def boolean(name: str, value) -> bool:
    """``True`` or ``False`` (also numpy booleans); not 0/1, not strings."""
    if not isinstance(value, (bool, np.bool_)):
        raise KeywordTypeError(f"{name} must be True or False, got {value!r} ({_kind(value)})")
    return bool(value)


def choice(name: str, value, options: Sequence):
    """One of ``options`` (compared with ``==``; unhashable values are refused)."""
    try:
        ok = any(type(value) is type(o) and value == o for o in options)
    except Exception:  # noqa: BLE001 - arrays and other odd values: not an option
        ok = False
    if not ok:
        raise ValueError(f"{name} must be one of {list(options)}, got {value!r}")
    return value


def array(name: str, value, shape: tuple, low: float | None = None, high: float | None = None, *,
          low_open: bool = False, high_open: bool = False) -> np.ndarray:
    """A finite float64 array of exactly ``shape`` with entries in the interval (a copy).

    A ``None`` in ``shape`` matches any length there."""
    what = f"an array of shape {tuple('any' if s is None else s for s in shape)} of finite numbers " \
           f"in {_interval(low, high, low_open, high_open)}"
    arr = _as_float_array(name, value, what)
    if arr.ndim != len(shape) or any(s is not None and a != s for a, s in zip(arr.shape, shape)):
        raise ValueError(f"{name} must be {what}, got shape {arr.shape}")
    _check_entries(name, arr, what, low, high, low_open, high_open)
    return arr


def per_agent(name: str, value, n: int, low: float | None = None, high: float | None = None, *,
              low_open: bool = False, high_open: bool = False) -> np.ndarray:
    """A scalar (broadcast) or an ``(n,)`` array of finite numbers in the interval."""
    what = f"a finite number in {_interval(low, high, low_open, high_open)} or {n} of them (one per agent)"
    arr = _as_float_array(name, value, what)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    elif arr.shape != (n,):
        raise ValueError(f"{name} must be {what}, got shape {arr.shape}")
    _check_entries(name, arr, what, low, high, low_open, high_open)
    return arr


def interval(name: str, value, low: float | None = None, high: float | None = None, *,
             low_open: bool = False, high_open: bool = False) -> tuple[float, float]:
    """A pair ``(lo, hi)`` with ``lo <= hi``, both finite and in the interval."""
    arr = array(name, value, (2,), low, high, low_open=low_open, high_open=high_open)
    lo, hi = float(arr[0]), float(arr[1])
    if lo > hi:
        raise ValueError(f"{name} must be a pair (lo, hi) with lo <= hi, got {value!r}")
    return lo, hi


def _as_float_array(name: str, value, what: str) -> np.ndarray:
    if isinstance(value, (str, bytes, dict, set)) or value is None:
        raise KeywordTypeError(f"{name} must be {what}, got {value!r} ({_kind(value)})")
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as err:  # ragged lists, strings inside, objects
        raise KeywordTypeError(f"{name} must be {what}, got {value!r} ({_kind(value)})") from err
    if arr.dtype == object or np.asarray(value).dtype.kind in "bUSO":
        raise KeywordTypeError(f"{name} must be {what}, got {value!r} ({_kind(value)})")
    return arr


def _check_entries(name, arr, what, low, high, low_open, high_open) -> None:
    bad = ~np.isfinite(arr)
    if low is not None:
        bad |= (arr < low) | ((arr == low) if low_open else False)
    if high is not None:
        bad |= (arr > high) | ((arr == high) if high_open else False)
    if bad.any():
        where = np.argwhere(bad)[0]
        at = f" at index {tuple(int(i) for i in where)}" if arr.ndim else ""
        raise ValueError(f"{name} must be {what}, got {arr[tuple(where)]}{at}")


def weights(name: str, given, defaults: dict, low: float, item: str) -> dict:
    """``defaults`` updated by ``given`` ({key: weight}, or None): a dict whose keys
    are among the defaults' and whose weights are finite numbers >= ``low``."""
    if given is not None and not isinstance(given, dict):
        raise KeywordTypeError(f"{name} must be a dict {{{item}: weight}}, got {given!r}")
    unknown = set(given or {}) - set(defaults)
    if unknown:
        raise ValueError(f"unknown {name} keys {sorted(unknown)}; valid: {sorted(defaults)}")
    return {**defaults, **{k: real(f"{name}[{k!r}]", v, low, LARGE) for k, v in (given or {}).items()}}
