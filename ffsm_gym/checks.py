"""Validation of user-facing values: every bad value raises a ``ValueError`` that names the field.

Shared by every layer (parameters, env keywords, controller gains, command-line options), so that one
rule decides what a finite real, a positive number or a vector of coordinates is.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping, Sequence, Set
from typing import Any

import numpy as np


def check_positive(name: str, value: float) -> float:
    """Return ``value`` as float, or raise ``ValueError`` naming ``name`` unless finite and > 0."""
    value = check_finite(name, value)
    if value <= 0.0:
        raise ValueError(f"{name} must be positive, got {value!r}")
    return value


def check_nonnegative(name: str, value: float) -> float:
    """Return ``value`` as float, or raise ``ValueError`` naming ``name`` unless finite and >= 0."""
    value = check_finite(name, value)
    if value < 0.0:
        raise ValueError(f"{name} must be non-negative, got {value!r}")
    return value


def check_finite(name: str, value: float) -> float:
    """Return ``value`` as float, or raise ``ValueError`` naming ``name`` unless a finite real.

    Booleans and strings are not real numbers here (``float("1.5")`` and ``float(True)`` would hide a
    wrong argument); numpy scalars and 0-d arrays are.
    """
    if isinstance(value, bool | np.bool_ | str | bytes):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    try:
        out = float(value)
    except OverflowError:  # an int beyond the float range
        raise ValueError(f"{name} must be finite, got {value!r}") from None
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a real number, got {value!r}") from None
    if not math.isfinite(out):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return out


def check_at_most(name: str, value: float, bound: float) -> float:
    """Return ``value``, or raise ``ValueError`` naming ``name`` if it exceeds ``bound``."""
    if value > bound:
        raise ValueError(f"{name} must be at most {bound:g}, got {value!r}")
    return value


def as_vector(name: str, value: float | Sequence[float], n: int | None = None) -> tuple[float, ...]:
    """Return ``value`` as a tuple of finite floats; a scalar is broadcast to length ``n``.

    Raises:
        ValueError: naming ``name`` if an entry is not finite or the length is not ``n``.
    """
    if isinstance(value, numbers.Real):
        if n is None:
            raise ValueError(f"{name} must be a sequence, got the scalar {value!r}")
        value = (value,) * n
    # Iterable, but not a sequence of numbers: characters, bytes, dict keys, an unordered set.
    if isinstance(value, str | bytes | Mapping | Set):
        raise ValueError(f"{name} must be a number or a sequence of numbers, got {value!r}")
    try:
        items = tuple(value)
    except TypeError:
        raise ValueError(f"{name} must be a number or a sequence of numbers, got {value!r}") from None
    out = tuple(check_finite(f"{name}[{i}]", v) for i, v in enumerate(items))
    if n is not None and len(out) != n:
        raise ValueError(f"{name} must have {n} entries (one per coordinate), got {len(out)}: {value!r}")
    return out


def check_positive_int(name: str, value: Any) -> int:
    """Return ``value`` as an int, or raise ``ValueError`` naming ``name`` unless an integer >= 1.

    Booleans are not integers here; numpy integers are.
    """
    if isinstance(value, bool | np.bool_) or not isinstance(value, int | np.integer) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


def check_seed(name: str, seed: Any) -> int | None:
    """Return ``seed`` as an int (or ``None``), or raise ``ValueError`` naming ``name``.

    Gymnasium's seeding takes non-negative Python ints; numpy integers are converted.
    """
    if seed is None:
        return None
    if isinstance(seed, bool | np.bool_) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"{name} must be None or a non-negative integer, got {seed!r}")
    return int(seed)


def check_options(options: Any) -> dict[Any, Any]:
    """Return a copy of a reset ``options`` mapping, or raise ``ValueError`` if it is not one."""
    if not isinstance(options, Mapping):
        raise ValueError(f"options must be None or a dict, got {options!r}")
    return dict(options)
