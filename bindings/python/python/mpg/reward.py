"""The learned MPG reward (and the paper's baselines) from Python.

``RewardModel`` is callable as imitation's ``RewardFn``:
``model(state, action, next_state, done) -> np.ndarray`` of shape ``(B,)``, so it drops into
``imitation.rewards.reward_wrapper.RewardVecEnvWrapper(venv, reward_fn=model)`` unchanged.
"""

from __future__ import annotations

import json
import os
from typing import Any, Dict, List, Optional, Sequence, Union

import numpy as np

from . import _mpg, datasets
from ._util import check_seed, options_json
from .errors import InvalidValueError

__all__ = ["RewardModel", "METHODS"]

# The reward methods, as the core defines them (Rust's `Method::ALL`).
METHODS = tuple(_mpg.methods())

DatasetLike = Union[Dict[str, Any], Sequence[Dict[str, Any]]]


def _dataset(d: Union[int, DatasetLike], env_id: str, seed: int, options: Dict[str, Any]) -> Dict[str, Any]:
    if isinstance(d, (int, np.integer)) and not isinstance(d, bool):
        return datasets.generate(env_id, episodes=int(d), seed=seed, **options)
    if isinstance(d, dict):
        return d
    return datasets.concat(list(d))


class RewardModel:
    """A learned reward for target task ``env_id``.

    ``target``: the target-task demos (a dataset dict from :mod:`mpg.datasets`, or a number of
    expert demos to generate). ``pool``: the multi-task pool (a dict, a list of dicts, or
    ``[]`` for none); it must not contain the target task. Left out, each is the family's paper
    preset, exactly as ``mpg train`` runs it (:func:`mpg.datasets.preset_data`: the preset's
    target demo count and multi-task pool, generated once into ``data_dir``, default
    :func:`mpg.datasets.default_data_dir`, and loaded from there afterwards). ``config``:
    ``RewardConfig`` fields (``lambda`` is a Python keyword: pass it as ``**{"lambda": 50}``);
    unknown ones raise :class:`mpg.InvalidOptionsError`. Same arguments and ``seed`` give the
    same model.
    """

    def __init__(
        self,
        method: str = "mpg",
        env_id: str = "MPG-Maze2D-Red-v0",
        *,
        target: Optional[Union[int, DatasetLike]] = None,
        pool: Optional[DatasetLike] = None,
        seed: int = 0,
        env_options: Optional[Dict[str, Any]] = None,
        data_dir: Optional[Union[str, "os.PathLike[str]"]] = None,
        **config: Any,
    ) -> None:
        env_id = _mpg.canonical_id(env_id)
        opts = dict(env_options or {})
        seed = check_seed(seed)
        # What `mpg train` uses, for whichever of the two is left out (loaded once).
        preset = datasets.preset_data(env_id, data_dir) if target is None or pool is None else None
        target_d = preset[0] if preset is not None and target is None else _dataset(target, env_id, seed, opts)  # type: ignore[arg-type]
        pool_d: Optional[Dict[str, Any]]
        if pool is None:
            assert preset is not None
            pool_d = preset[1] if len(preset[1]["episode_lengths"]) else None
        elif not isinstance(pool, dict) and len(pool) == 0:
            pool_d = None
        else:
            pool_d = _dataset(pool, env_id, seed, opts)
        cfg = dict(config)
        cfg["method"] = method
        self._raw = _mpg.RewardModel(
            env_id,
            options_json(opts),
            options_json(cfg),
            _arrays(target_d),
            None if pool_d is None else _arrays(pool_d),
            seed,
        )
        self._init_common()

    def _init_common(self) -> None:
        self.spec: Dict[str, Any] = json.loads(self._raw.spec_json)
        self.env_id: str = self.spec["id"]
        self._obs_dim = len(self.spec["observation_space"].get("low", [])) or 1
        act = self.spec["action_space"]
        self._act_dim = 1 if act["type"] == "discrete" else len(act["low"])

    @classmethod
    def load(cls, path: Union[str, "os.PathLike[str]"]) -> "RewardModel":
        """Load a checkpoint directory (written by :meth:`save`, the CLI or the server)."""
        self = cls.__new__(cls)
        self._raw = _mpg.RewardModel.load(os.fspath(path))
        self._init_common()
        return self

    def save(self, path: Union[str, "os.PathLike[str]"]) -> None:
        """Write a checkpoint directory (weights + JSON config), atomically."""
        self._raw.save(os.fspath(path))

    @property
    def config(self) -> Dict[str, Any]:
        return json.loads(self._raw.config_json)

    @property
    def method(self) -> str:
        return str(self.config["method"])

    @property
    def tasks(self) -> List[str]:
        return list(self._raw.tasks)

    @property
    def num_params(self) -> int:
        return int(self._raw.num_params)

    def pretrain(self, steps: int) -> Dict[str, Any]:
        """Train on the demos alone; returns the stats (losses, accuracies, seconds)."""
        return json.loads(self._raw.pretrain(_steps(steps)))

    def update(self, steps: int = 1, prox_steps: Optional[int] = None) -> Dict[str, Any]:
        """Online training on the transitions observed so far; returns the stats.

        With ``prox_steps``, ``steps`` counts the discriminator's steps and ``prox_steps``
        the proximity's (each 0 to 100000, not both 0): the proximity may train on more of a
        rollout than the discriminator does.
        """
        p = None if prox_steps is None else _steps(prox_steps, "prox_steps")
        return json.loads(self._raw.update(_steps(steps), p))

    def _batch(self, state: Any, action: Any, next_state: Any, done: Any) -> List[np.ndarray]:
        s = np.ascontiguousarray(state, dtype=np.float32)
        if s.ndim == 1:
            # One transition: score it as a batch of one.
            s, action, next_state, done = s[None], np.asarray(action)[None], np.asarray(next_state)[None], np.asarray(done)[None]
        b = s.shape[0]
        a = np.ascontiguousarray(action, dtype=np.float32)
        if self._act_dim == 1 and a.shape == (b,):
            a = a.reshape(b, 1)
        s2 = np.ascontiguousarray(next_state, dtype=np.float32)
        d = np.ascontiguousarray(done, dtype=np.float32).reshape(-1) if np.ndim(done) else np.full(b, float(done), np.float32)
        return [s, a, s2, d]

    def observe(self, state: Any, action: Any, next_state: Any, done: Any) -> None:
        """Add policy transitions (``next_state`` is the true next obs, not the reset one)."""
        self._raw.observe(*self._batch(state, action, next_state, done))

    def score(self, state: Any, action: Any, next_state: Any, done: Any) -> Dict[str, np.ndarray]:
        """Every component: ``reward``, ``discriminator``, ``proximity``, ``proximity_next``."""
        return self._raw.score(*self._batch(state, action, next_state, done))

    def __call__(self, state: Any, action: Any, next_state: Any, done: Any) -> np.ndarray:
        """imitation's ``RewardFn``: the reward of each transition, shape ``(B,)``."""
        return self.score(state, action, next_state, done)["reward"]

    def __repr__(self) -> str:
        return f"RewardModel(method={self.method!r}, env_id={self.env_id!r}, params={self.num_params})"


def _steps(steps: Any, name: str = "steps") -> int:
    # The range (1..=100000; 0..=100000 for each of a separate pair) is the core's rule, the
    # same in every front door.
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 0:
        raise InvalidValueError(f"{name} must be a non-negative int, got {steps!r}")
    return int(steps)


def _arrays(d: Dict[str, Any]) -> Dict[str, Any]:
    out: Dict[str, Any] = {"tasks": list(d.get("tasks", []))}
    for key, dtype in datasets._DTYPES.items():
        if key not in d:
            raise InvalidValueError(f"the dataset has no `{key}` array")
        out[key] = np.ascontiguousarray(d[key], dtype=dtype)
    return out
