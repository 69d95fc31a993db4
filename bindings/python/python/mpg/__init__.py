"""MPG: few-shot inverse RL with multi-task demonstrations.

``import mpg`` registers every environment of the Rust core with gymnasium::

    import gymnasium, mpg
    env = gymnasium.make("MPG-Maze2D-v0", horizon=500)
    envs = gymnasium.make_vec("MPG-Maze2D-v0", num_envs=64)   # stepped in Rust

Errors are :class:`mpg.MpgError` subclasses (see :mod:`mpg.errors`).
"""

from __future__ import annotations

from typing import List

import gymnasium

from . import _mpg
from .errors import (
    DatasetFormatError,
    CheckpointError,
    ExpertError,
    InternalError,
    InvalidOptionsError,
    UnknownOptionError,
    InvalidValueError,
    MpgError,
    MpgIOError,
    RewardError,
    ShapeError,
    StateError,
    UnimplementedError,
    UnknownEnvError,
)
from .envs import ExpertPolicy, MPGEnv, MPGVectorEnv
from . import datasets, wrappers
from .reward import RewardModel

__version__: str = _mpg.__version__

__all__ = [
    "__version__",
    "ids",
    "register_envs",
    "MPGEnv",
    "MPGVectorEnv",
    "ExpertPolicy",
    "datasets",
    "wrappers",
    "MpgError",
    "UnknownEnvError",
    "InvalidOptionsError",
    "UnknownOptionError",
    "ShapeError",
    "InvalidValueError",
    "StateError",
    "UnimplementedError",
    "DatasetFormatError",
    "MpgIOError",
    "ExpertError",
    "CheckpointError",
    "RewardError",
    "InternalError",
    "RewardModel",
]


def ids() -> List[str]:
    """Every env id the core registers (FactorWorld ids included as they are added)."""
    return list(_mpg.ids())


def register_envs() -> List[str]:
    """Register every id with gymnasium (done at import; idempotent). Returns the ids."""
    out = ids()
    for env_id in out:
        if env_id in gymnasium.registry:
            continue
        gymnasium.register(
            id=env_id,
            entry_point="mpg.envs:MPGEnv",
            vector_entry_point="mpg.envs:MPGVectorEnv",
            kwargs={"env_id": env_id},
        )
    return out


register_envs()
