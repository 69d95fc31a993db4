"""Helpers shared by the env classes: options as JSON, spaces from specs, seeds."""

from __future__ import annotations

import functools
import json
from typing import Any, Dict, Mapping, Tuple

import numpy as np
from gymnasium import spaces

from . import _mpg

from .errors import InvalidOptionsError, InvalidValueError, UnknownOptionError

SEED_LIMIT = 2**64


def _jsonable(x: Any) -> Any:
    # numpy scalars and arrays show up in kwargs built from configs; JSON knows neither.
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(f"{type(x).__name__} is not JSON serialisable")


def options_json(options: Mapping[str, Any]) -> str:
    """Keyword options as the JSON object the core parses (and checks: unknown keys fail)."""
    try:
        return json.dumps(dict(options), default=_jsonable, allow_nan=False)
    except (TypeError, ValueError) as e:
        raise InvalidOptionsError(f"invalid options: {e}") from None


@functools.lru_cache(maxsize=None)
def option_names(env_id: str) -> Tuple[str, ...]:
    """The top-level option names of ``env_id`` (the core's ``EnvOptions`` fields)."""
    return tuple(json.loads(_mpg.spec_json(env_id, "{}"))["options"])


def check_option_names(owner: str, env_id: str, options: Mapping[str, Any]) -> None:
    """Raise :class:`UnknownOptionError` (a ``TypeError`` too, worded as Python's own) for a
    keyword that is no option of ``env_id``; the core checks values and nested fields."""
    known = option_names(env_id)
    for name in options:
        if name not in known:
            raise UnknownOptionError(
                f"{owner}.__init__() got an unexpected keyword argument {name!r}: "
                f"{env_id} takes {', '.join(known)}"
            )


def space_from_spec(s: Mapping[str, Any]) -> spaces.Space[Any]:
    """The gymnasium space of a core ``Space`` (JSON: ``{"type": "box", ...}``)."""
    if s["type"] == "box":
        low = np.asarray(s["low"], dtype=np.float32)
        high = np.asarray(s["high"], dtype=np.float32)
        return spaces.Box(low=low, high=high, dtype=np.float32)
    if s["type"] == "discrete":
        return spaces.Discrete(int(s["n"]))
    raise InvalidValueError(f"unknown space type {s['type']!r}")


def check_seed(seed: Any) -> int:
    """A reset seed as the core's ``u64``."""
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
        raise InvalidValueError(f"seed must be a non-negative int, got {seed!r}")
    seed = int(seed)
    if not 0 <= seed < SEED_LIMIT:
        raise InvalidValueError(f"seed must be in [0, 2**64), got {seed}")
    return seed


def derived_seed(rng: np.random.Generator) -> int:
    """A core seed drawn from the env's ``np_random``, for resets that name no seed."""
    return int(rng.integers(0, 2**63, dtype=np.int64))


def base_info(info_keys: Any, success: bool, values: Any) -> Dict[str, Any]:
    """The info dict of one step: Meta-World's float ``success``, SB3's bool ``is_success``,
    and the env's extra values as Python floats."""
    info: Dict[str, Any] = {"success": 1.0 if success else 0.0, "is_success": bool(success)}
    for k, v in zip(info_keys, values):
        info[k] = float(v)
    return info
