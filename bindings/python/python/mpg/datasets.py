"""Demonstration datasets as dicts of numpy arrays (D4RL keys).

``generate`` runs the scripted expert in the Rust core (in parallel, the GIL released);
``save`` writes ``STEM.npz`` + ``STEM.json`` (the same files the Rust CLI and the C ABI read);
``load`` reads them back, checking sizes and the checksum, and raises
:class:`mpg.DatasetFormatError` naming the file when one is truncated or corrupted.

Keys: ``observations`` (T, obs_dim) float32, ``next_observations``, ``actions`` (T, act_dim),
``rewards``, ``terminals``, ``timeouts``, ``successes``, ``task_ids`` (T,), ``episode_starts``,
``episode_lengths``, ``episode_seeds`` (E,), ``tasks`` (list of env ids) and ``metadata``.
"""

from __future__ import annotations

import importlib.util
import json
import os
from typing import Any, Dict, List, Optional, Tuple, Union

import numpy as np

from . import _mpg
from ._util import check_seed, options_json
from .errors import InvalidValueError, UnimplementedError

__all__ = ["generate", "save", "load", "preset", "preset_data", "default_data_dir", "episodes", "concat", "to_minari"]

PathLike = Union[str, "os.PathLike[str]"]

_DTYPES = {
    "observations": np.float32,
    "next_observations": np.float32,
    "actions": np.float32,
    "rewards": np.float32,
    "terminals": np.bool_,
    "timeouts": np.bool_,
    "successes": np.bool_,
    "task_ids": np.int32,
    "episode_starts": np.int64,
    "episode_lengths": np.int64,
    "episode_seeds": np.uint64,
}


def generate(
    env_id: str,
    episodes: int = 10,
    seed: int = 0,
    *,
    expert: bool = True,
    only_successful: bool = True,
    stop_on_success: bool = True,
    max_attempts_factor: int = 10,
    path: Optional[PathLike] = None,
    **options: Any,
) -> Dict[str, Any]:
    """Generate ``episodes`` episodes of ``env_id``; attempt ``j`` is seeded ``seed + j``.

    With ``only_successful`` (demos) failed attempts are skipped; ``episode_seeds`` lists the
    seeds kept. ``options`` are env options as for ``gymnasium.make``. With ``path`` the
    dataset is also saved there (``path.npz`` + ``path.json``).
    """
    env_id = _mpg.canonical_id(env_id)
    for name, v in (("episodes", episodes), ("max_attempts_factor", max_attempts_factor)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise InvalidValueError(f"{name} must be a positive int, got {v!r}")
    config = {
        "episodes": int(episodes),
        "seed": check_seed(seed),
        "expert": bool(expert),
        "only_successful": bool(only_successful),
        "stop_on_success": bool(stop_on_success),
        "max_attempts_factor": int(max_attempts_factor),
    }
    opts = options_json(options)
    data: Dict[str, Any] = _mpg.generate(env_id, opts, json.dumps(config))
    spec = json.loads(_mpg.spec_json(env_id, opts))
    data["metadata"] = {
        "tasks": list(data["tasks"]),
        "options": json.loads(opts),
        "policy": f"expert:{spec['expert']}" if expert else "random",
        "seed": config["seed"],
        "only_successful": bool(only_successful),
    }
    if path is not None:
        data["metadata"] = save(data, path)
    return data


def save(
    data: Dict[str, Any],
    path: PathLike,
    *,
    options: Optional[Dict[str, Any]] = None,
    policy: Optional[str] = None,
    seed: Optional[int] = None,
    only_successful: Optional[bool] = None,
) -> Dict[str, Any]:
    """Write ``data`` as ``path.npz`` + ``path.json`` (atomically); returns the metadata.

    ``options``, ``policy``, ``seed`` and ``only_successful`` default to ``data["metadata"]``.
    """
    meta = dict(data.get("metadata") or {})
    options = meta.get("options") if options is None else options
    policy = meta.get("policy", "unknown") if policy is None else policy
    seed = meta.get("seed", 0) if seed is None else seed
    only_successful = meta.get("only_successful", False) if only_successful is None else only_successful
    arrays: Dict[str, Any] = {"tasks": list(data.get("tasks", []))}
    for key, dtype in _DTYPES.items():
        if key not in data:
            raise InvalidValueError(f"the dataset has no `{key}` array")
        arrays[key] = np.ascontiguousarray(data[key], dtype=dtype)
    written = _mpg.save(
        arrays,
        os.fspath(path),
        options_json({k: v for k, v in (options or {}).items() if v is not None}),
        str(policy),
        check_seed(seed),
        bool(only_successful),
    )
    return json.loads(written)


def load(path: PathLike) -> Dict[str, Any]:
    """Load ``path.npz`` with ``path.json`` (``path`` may name either file or their stem)."""
    data, meta = _mpg.load(os.fspath(path))
    data["metadata"] = json.loads(meta)
    return data


def preset(name: str) -> Dict[str, Any]:
    """The paper's data for a family (``maze2d``, ``grid``, ``factorworld``): target and pool
    tasks with their demo counts."""
    return json.loads(_mpg.preset_json(name))


def default_data_dir() -> str:
    """Where :func:`preset_data` keeps the presets' demos by default: ``$MPG_DATA_DIR``, else
    ``$XDG_CACHE_HOME/mpg/data``, else ``~/.cache/mpg/data``."""
    env = os.environ.get("MPG_DATA_DIR")
    if env:
        return env
    cache = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(cache, "mpg", "data")


def preset_data(env_id: str, data_dir: Optional[PathLike] = None) -> Tuple[Dict[str, Any], Dict[str, Any]]:
    """The target demos and the multi-task pool of ``env_id`` exactly as ``mpg train`` uses
    them: the family preset's demo counts and seeds (:func:`preset`), loaded from ``data_dir``
    (default :func:`default_data_dir`) or generated there once with the scripted experts. The
    files are the ones ``mpg demos --preset FAMILY --out DIR`` writes. Returns ``(target, pool)``;
    the pool holds every pool task of the family but the target (empty for a family without one).
    """
    d = os.fspath(data_dir) if data_dir is not None else default_data_dir()
    target, pool = _mpg.preset_data(_mpg.canonical_id(env_id), d)
    return target, pool


def episodes(data: Dict[str, Any]) -> List[Dict[str, Any]]:
    """Split a dataset dict into one dict per episode (views, not copies)."""
    out = []
    for e, (s, n) in enumerate(zip(data["episode_starts"], data["episode_lengths"])):
        s, n = int(s), int(n)
        ep = {k: data[k][s : s + n] for k in _DTYPES if not k.startswith("episode_")}
        ep["seed"] = int(data["episode_seeds"][e])
        ep["task"] = data["tasks"][int(data["task_ids"][s])] if n else None
        out.append(ep)
    return out


def concat(parts: List[Dict[str, Any]]) -> Dict[str, Any]:
    """One dataset of several (e.g. a multi-task pool): tasks are merged and ``task_ids``
    remapped; episode starts are shifted."""
    if not parts:
        raise InvalidValueError("concat needs at least one dataset")
    tasks: List[str] = []
    for p in parts:
        for t in p["tasks"]:
            if t not in tasks:
                tasks.append(t)
    out: Dict[str, Any] = {"tasks": tasks}
    offset = 0
    chunks: Dict[str, List[np.ndarray]] = {k: [] for k in _DTYPES}
    for p in parts:
        remap = np.array([tasks.index(t) for t in p["tasks"]], dtype=np.int32)
        for k in _DTYPES:
            v = np.asarray(p[k], dtype=_DTYPES[k])
            if k == "task_ids":
                v = remap[v] if len(v) else v
            elif k == "episode_starts":
                v = v + offset
            chunks[k].append(v)
        offset += int(np.asarray(p["rewards"]).shape[0])
    for k, vs in chunks.items():
        out[k] = np.concatenate(vs, axis=0)
    return out


def to_minari(data: Dict[str, Any], dataset_id: str, **kwargs: Any) -> Any:
    """Export to a Minari dataset (needs ``pip install "minari[hdf5]"``), written under
    ``$MINARI_DATASETS_PATH`` (default ``~/.minari/datasets``) and returned as a
    ``minari.MinariDataset``. One episode per MPG episode: ``T + 1`` observations, ``T``
    actions, rewards, terminations and truncations, and ``infos["success"]``; the env is the
    dataset's id with its options (``recover_environment()`` rebuilds it). ``kwargs`` go to
    ``minari.create_dataset_from_buffers`` (``author``, ``description``, ...)."""
    if importlib.util.find_spec("minari") is None:
        raise UnimplementedError(
            "Minari export needs the `minari` package, which is not installed "
            "(pip install 'minari[hdf5]'); mpg.datasets.save writes .npz files without it"
        )
    import gymnasium as gym
    import minari  # type: ignore[import-not-found]

    tasks = list(data["tasks"])
    if len(set(tasks)) != 1:
        raise InvalidValueError("Minari datasets hold one env; export each task separately")
    from minari.data_collector import EpisodeBuffer  # type: ignore[import-not-found]

    env_id = tasks[0]
    discrete = json.loads(_mpg.spec_json(env_id, "{}"))["action_space"]["type"] == "discrete"
    buffers = []
    for e, ep in enumerate(episodes(data)):
        obs = np.concatenate([ep["observations"], ep["next_observations"][-1:]], axis=0)
        # Discrete actions are stored as a float column; Minari checks them against the space.
        actions = ep["actions"][:, 0].astype(np.int64) if discrete else ep["actions"]
        buffers.append(
            EpisodeBuffer(
                id=e,
                seed=ep["seed"],
                observations=obs,
                actions=actions,
                rewards=ep["rewards"].astype(np.float64),
                terminations=ep["terminals"],
                truncations=ep["timeouts"],
                # Infos are per observation (T + 1), the first one the reset's.
                infos={"success": np.concatenate([[False], ep["successes"]])},
            )
        )
    meta = data.get("metadata") or {}
    options = {k: v for k, v in (meta.get("options") or {}).items() if v is not None}
    kwargs.setdefault(
        "description",
        f"{env_id} episodes from mpg {_mpg.__version__} (policy {meta.get('policy', 'unknown')}, "
        f"episode seeds {[int(s) for s in data['episode_seeds']]}, options {options})",
    )
    kwargs.setdefault("algorithm_name", str(meta.get("policy", "unknown")))
    # The env the episodes came from, with the same options, so that
    # `dataset.recover_environment()` rebuilds it.
    env = gym.make(env_id, **options)
    kwargs.setdefault("eval_env", env.spec)
    try:
        return minari.create_dataset_from_buffers(dataset_id=dataset_id, buffer=buffers, env=env, **kwargs)
    finally:
        env.close()
