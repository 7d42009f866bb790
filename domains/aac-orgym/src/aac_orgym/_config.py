"""Env-kwarg checking shared by both envs.

Upstream or-gym copies any keyword (and any ``env_config`` entry) onto the env with
``setattr``, so a typo is silently ignored. Here every kwarg is checked up front: an unknown
name raises ``TypeError`` naming it and listing the valid ones, a bad value raises
``ValueError``/``TypeError`` naming the kwarg and the value.
"""
from __future__ import annotations

import difflib
import math
from collections.abc import Mapping, Sequence
from numbers import Integral, Real
from typing import Any

import numpy as np


def merge_kwargs(owner: str, params: dict[str, Any], unknown: Mapping[str, Any],
                 env_config: Any) -> dict[str, Any]:
    """Reject unknown kwargs; apply or-gym style ``env_config`` on top of ``params``."""
    valid = sorted(params)
    for key in unknown:
        _unknown(owner, key, valid)
    if env_config is None:
        return params
    if not isinstance(env_config, Mapping):
        raise TypeError(f"{owner}: env_config must be a dict of env kwargs, "
                        f"got {type(env_config).__name__} {env_config!r}")
    out = dict(params)
    for key, value in env_config.items():
        if key not in params:
            _unknown(owner, key, valid, where="env_config key")
        out[key] = value  # or-gym: env_config overrides keyword arguments
    return out


def _unknown(owner: str, key: Any, valid: list[str], where: str = "env kwarg") -> None:
    close = difflib.get_close_matches(str(key), valid, n=1)
    hint = f" (did you mean {close[0]!r}?)" if close else ""
    raise TypeError(f"{owner}: unknown {where} {key!r}{hint}; valid kwargs: {', '.join(valid)}")


def _is_real(value: Any) -> bool:
    return isinstance(value, (Real, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


def as_real(owner: str, name: str, value: Any, *, low: float | None = None,
            high: float | None = None, low_open: bool = False) -> float:
    """A finite real number in [low, high] (or (low, high] with ``low_open``)."""
    if not _is_real(value):
        raise TypeError(f"{owner}: {name} must be a number, got {type(value).__name__} {value!r}")
    x = float(value)
    if not math.isfinite(x):
        raise ValueError(f"{owner}: {name} must be finite, got {value!r}")
    if low is not None and (x <= low if low_open else x < low):
        raise ValueError(f"{owner}: {name} must be {'>' if low_open else '>='} {low:g}, got {value!r}")
    if high is not None and x > high:
        raise ValueError(f"{owner}: {name} must be <= {high:g}, got {value!r}")
    return x


def as_int(owner: str, name: str, value: Any, *, low: int | None = None) -> int:
    """An integer (an integer-valued float is accepted, as or-gym's env_config casts)."""
    if isinstance(value, (Integral, np.integer)) and not isinstance(value, (bool, np.bool_)):
        x = int(value)
    elif _is_real(value) and float(value).is_integer():
        x = int(value)
    elif _is_real(value):
        raise ValueError(f"{owner}: {name} must be an integer, got {value!r}")
    else:
        raise TypeError(f"{owner}: {name} must be an integer, got {type(value).__name__} {value!r}")
    if low is not None and x < low:
        raise ValueError(f"{owner}: {name} must be >= {low}, got {value!r}")
    return x


def as_vector(owner: str, name: str, value: Any, *, length: int | None = None,
              integer: bool = False, low: float | None = None,
              low_open: bool = False) -> np.ndarray:
    """A 1-D float64 vector; a scalar counts as a vector of length 1 (as upstream)."""
    if isinstance(value, (str, bytes)) or isinstance(value, Mapping):
        raise TypeError(f"{owner}: {name} must be a list of numbers, got {value!r}")
    if isinstance(value, np.ndarray):
        items = list(value.reshape(-1)) if value.ndim <= 1 else None
        if items is None:
            raise ValueError(f"{owner}: {name} must be 1-D, got shape {value.shape}")
    elif isinstance(value, Sequence):
        items = list(value)
    else:
        items = [value]
    if length is not None and len(items) != length:
        raise ValueError(f"{owner}: {name} must have {length} entries, got {len(items)}: {value!r}")
    out = []
    for i, item in enumerate(items):
        label = f"{name}[{i}]"
        if integer:
            out.append(float(as_int(owner, label, item)))
            x = out[-1]
            if low is not None and (x <= low if low_open else x < low):
                raise ValueError(f"{owner}: {label} must be {'>' if low_open else '>='} {low:g}, "
                                 f"got {item!r}")
        else:
            out.append(as_real(owner, label, item, low=low, low_open=low_open))
    return np.asarray(out, dtype=np.float64)


def check_action(owner: str, action: Any, shape: tuple[int, ...]) -> np.ndarray:
    """The action as a float64 array of ``shape``; NaN/inf and wrong shapes are errors."""
    try:
        a = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{owner}: action must be numeric with shape {shape}, got {action!r}") from exc
    if a.size != int(np.prod(shape)):
        raise ValueError(f"{owner}: action must have shape {shape}, got shape {a.shape}")
    a = a.reshape(shape)
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{owner}: action must be finite, got {a}")
    return a


def make_rng(seed: int) -> np.random.RandomState:
    """A legacy RandomState: ``RandomState(s)`` draws exactly what ``np.random.seed(s)`` would
    (upstream uses the global RNG). Seeds >= 2**32 go through a SeedSequence instead."""
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (Integral, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer or None, got {seed!r}")
    if seed < 2**32:
        return np.random.RandomState(int(seed))
    return np.random.RandomState(np.random.MT19937(np.random.SeedSequence(int(seed))))


def entropy_rng() -> np.random.RandomState:
    return np.random.RandomState(np.random.MT19937(np.random.SeedSequence()))


def episode_end(end: bool, observed: bool) -> tuple[bool, bool]:
    """``(terminated, truncated)`` for a step that ends the episode (``end``) or not. Without the
    calendar the last period is a time limit (truncated: upstream's observation does not show it,
    and a learner bootstraps past it, as the paper's do); with it (``observed``) the end is in the
    state and nothing follows it, so it is a terminal state."""
    return (end, False) if observed else (False, end)
