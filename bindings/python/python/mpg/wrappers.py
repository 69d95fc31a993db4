"""Adapters to other RL stacks.

:class:`SB3VecEnv` is a stable-baselines3 ``VecEnv`` stepped by the Rust core. It follows the
interface of ``stable_baselines3.common.vec_env.VecEnv`` without importing SB3 here (SB3 pulls
in PyTorch); when SB3 is installed, the class is registered as a virtual subclass of SB3's
``VecEnv`` so that ``PPO("MlpPolicy", SB3VecEnv(...))`` uses it as is rather than wrapping it
in a ``DummyVecEnv``.

Conventions of SB3's ``DummyVecEnv``: ``reset()`` returns only observations (seeds come from
``seed()``); ``step_wait`` returns ``(obs, rewards, dones, infos)`` with ``dones = terminated or
truncated``, a list of info dicts, ``info["terminal_observation"]`` on the rows whose episode
ended (the env is already reset), and ``info["TimeLimit.truncated"] = truncated and not
terminated``.
"""

from __future__ import annotations

import importlib.util
from typing import Any, Dict, Iterable, List, Optional, Sequence, Tuple, Type, Union

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode

from .envs import MPGVectorEnv
from .errors import UnimplementedError

__all__ = ["SB3VecEnv", "RewardWrapper", "RewardVecEnv"]

_registered: set = set()


def _register_with_sb3(cls: Type[Any]) -> None:
    if cls in _registered or importlib.util.find_spec("stable_baselines3") is None:
        return
    from stable_baselines3.common.vec_env.base_vec_env import VecEnv

    VecEnv.register(cls)
    _registered.add(cls)


def _row(infos: Dict[str, Any], i: int) -> Dict[str, Any]:
    """Row ``i`` of a batched gymnasium info dict, with Python scalars."""
    out: Dict[str, Any] = {}
    for k, v in infos.items():
        if k.startswith("_") or k in ("final_obs", "final_info"):
            continue
        mask = infos.get("_" + k)
        if mask is not None and not mask[i]:
            continue
        out[k] = v[i].item() if isinstance(v[i], np.generic) else v[i]
    return out


class SB3VecEnv:
    """``num_envs`` envs of ``env_id`` as a stable-baselines3 ``VecEnv``.

    ``options`` are env options as for ``gymnasium.make``.
    """

    def __init__(self, env_id: str, num_envs: int = 1, num_threads: int = 0, **options: Any) -> None:
        self.venv = MPGVectorEnv(
            env_id,
            num_envs=num_envs,
            autoreset_mode=AutoresetMode.SAME_STEP,
            num_threads=num_threads,
            **options,
        )
        self.num_envs: int = self.venv.num_envs
        self.observation_space = self.venv.single_observation_space
        self.action_space = self.venv.single_action_space
        self.render_mode: Optional[str] = None
        self.metadata: Dict[str, Any] = {"render_modes": []}
        self.reset_infos: List[Dict[str, Any]] = [{} for _ in range(self.num_envs)]
        self._seeds: List[Optional[int]] = [None] * self.num_envs
        self._options: List[Dict[str, Any]] = [{} for _ in range(self.num_envs)]
        self._actions: Optional[np.ndarray] = None
        self.closed = False
        _register_with_sb3(type(self))

    # -- the VecEnv interface -------------------------------------------------------------

    def reset(self) -> np.ndarray:
        if any(self._options):
            raise UnimplementedError("reset options are not supported by MPG envs")
        if all(s is None for s in self._seeds):
            obs, infos = self.venv.reset()
        else:
            obs, infos = self.venv.reset(seed=self._seeds)
        self.reset_infos = [_row(infos, i) for i in range(self.num_envs)]
        self._seeds = [None] * self.num_envs
        self._options = [{} for _ in range(self.num_envs)]
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> Tuple[np.ndarray, np.ndarray, np.ndarray, List[Dict[str, Any]]]:
        if self._actions is None:
            raise UnimplementedError("step_wait called without step_async")
        actions, self._actions = self._actions, None
        obs, rewards, terminated, truncated, infos = self.venv.step(actions)
        dones = terminated | truncated
        out = [_row(infos, i) for i in range(self.num_envs)]
        for i in np.flatnonzero(dones):
            # The step's own info is the ended episode's; the row's info is the reset's.
            self.reset_infos[i] = out[i]
            out[i] = _row(infos["final_info"], i)
            out[i]["terminal_observation"] = infos["final_obs"][i]
        for i in range(self.num_envs):
            out[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        return obs, rewards.astype(np.float32), dones, out

    def step(self, actions: np.ndarray) -> Tuple[np.ndarray, np.ndarray, np.ndarray, List[Dict[str, Any]]]:
        self.step_async(actions)
        return self.step_wait()

    def seed(self, seed: Optional[int] = None) -> Sequence[Optional[int]]:
        if seed is None:
            seed = int(np.random.randint(0, np.iinfo(np.uint32).max, dtype=np.uint32))
        self._seeds = [int(seed) + i for i in range(self.num_envs)]
        return self._seeds

    def set_options(self, options: Optional[Union[List[Dict[str, Any]], Dict[str, Any]]] = None) -> None:
        if options is None:
            options = {}
        self._options = list(options) if isinstance(options, list) else [dict(options)] * self.num_envs

    def close(self) -> None:
        if not self.closed:
            self.venv.close()
        self.closed = True

    def _indices(self, indices: Union[None, int, Iterable[int]]) -> List[int]:
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, int):
            return [indices]
        return list(indices)

    def get_attr(self, attr_name: str, indices: Union[None, int, Iterable[int]] = None) -> List[Any]:
        value = getattr(self.venv, attr_name)
        return [value for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: Union[None, int, Iterable[int]] = None) -> None:
        setattr(self.venv, attr_name, value)

    def env_method(
        self,
        method_name: str,
        *method_args: Any,
        indices: Union[None, int, Iterable[int]] = None,
        **method_kwargs: Any,
    ) -> List[Any]:
        method = getattr(self.venv, method_name)
        return [method(*method_args, **method_kwargs) for _ in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class: Type[Any], indices: Union[None, int, Iterable[int]] = None) -> List[bool]:
        # The envs live in Rust: no gymnasium wrapper is ever around them.
        return [False for _ in self._indices(indices)]

    def get_images(self) -> Sequence[Optional[np.ndarray]]:
        raise UnimplementedError("SB3VecEnv does not render; use gymnasium.make(id, render_mode='rgb_array')")

    def render(self, mode: Optional[str] = None) -> Optional[np.ndarray]:
        raise UnimplementedError("SB3VecEnv does not render; use gymnasium.make(id, render_mode='rgb_array')")

    @property
    def unwrapped(self) -> "SB3VecEnv":
        return self

    def getattr_depth_check(self, name: str, already_found: bool) -> Optional[str]:
        if hasattr(self, name) and already_found:
            return f"{type(self).__module__}.{type(self).__name__}"
        return None


class _Trainer:
    """Buffers policy transitions and trains the reward every ``update_every`` of them."""

    def __init__(self, model: Any, update_every: int, update_steps: int) -> None:
        if update_every < 1 or update_steps < 0:
            raise ValueError("update_every must be >= 1 and update_steps >= 0")
        self.model = model
        self.update_every = int(update_every)
        self.update_steps = int(update_steps)
        self._rows: List[Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
        self._count = 0
        self.last_stats: Optional[Dict[str, Any]] = None

    def add(self, s: np.ndarray, a: np.ndarray, s2: np.ndarray, d: np.ndarray) -> None:
        self._rows.append((s, a, s2, d))
        self._count += len(s)
        if self._count >= self.update_every:
            self.flush()

    def flush(self) -> None:
        if not self._rows:
            return
        s, a, s2, d = (np.concatenate(x) for x in zip(*self._rows))
        self._rows, self._count = [], 0
        self.model.observe(s, a, s2, d)
        if self.update_steps:
            self.last_stats = self.model.update(self.update_steps)


class RewardWrapper(gym.Wrapper):
    """Replace a gymnasium env's reward by ``model`` (an :class:`mpg.RewardModel`), training it
    online: every ``update_every`` steps the transitions go to ``model.observe`` and
    ``model.update(update_steps)`` runs (``update_steps=0`` scores without training). The
    env's own reward stays in ``info["original_env_rew"]``."""

    def __init__(self, env: gym.Env, model: Any, update_every: int = 2048, update_steps: int = 1) -> None:
        super().__init__(env)
        self.trainer = _Trainer(model, update_every, update_steps)
        self._obs: Optional[np.ndarray] = None

    def reset(self, **kwargs: Any) -> Tuple[Any, Dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self._obs = np.asarray(obs, dtype=np.float32)
        return obs, info

    def step(self, action: Any) -> Tuple[Any, float, bool, bool, Dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        s = self._obs[None]
        a = np.asarray(action, dtype=np.float32).reshape(1, -1)
        s2 = np.asarray(obs, dtype=np.float32)[None]
        d = np.array([terminated or truncated], dtype=np.float32)
        info["original_env_rew"] = reward
        learned = float(self.trainer.model(s, a, s2, d)[0])
        self.trainer.add(s, a, s2, d)
        self._obs = s2[0]
        return obs, learned, terminated, truncated, info


class RewardVecEnv:
    """An SB3-style VecEnv wrapper (around :class:`SB3VecEnv` or any SB3 ``VecEnv``) whose
    rewards come from ``model``, trained online as in :class:`RewardWrapper`. The env's reward
    stays in ``info["original_env_rew"]``; at an episode end the reward scores the
    transition into ``info["terminal_observation"]``, not into the reset observation."""

    def __init__(self, venv: Any, model: Any, update_every: int = 2048, update_steps: int = 1) -> None:
        self.venv = venv
        self.trainer = _Trainer(model, update_every, update_steps)
        self.num_envs: int = venv.num_envs
        self.observation_space = venv.observation_space
        self.action_space = venv.action_space
        self._obs: Optional[np.ndarray] = None
        self._actions: Optional[np.ndarray] = None
        _register_with_sb3(type(self))

    def reset(self) -> np.ndarray:
        obs = self.venv.reset()
        self._obs = np.asarray(obs, dtype=np.float32)
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)
        self.venv.step_async(actions)

    def step_wait(self) -> Tuple[np.ndarray, np.ndarray, np.ndarray, List[Dict[str, Any]]]:
        obs, rewards, dones, infos = self.venv.step_wait()
        if self._obs is None or self._actions is None:
            raise UnimplementedError("reset the env before stepping it")
        s2 = np.array(obs, dtype=np.float32, copy=True)
        for i in np.flatnonzero(dones):
            s2[i] = np.asarray(infos[i]["terminal_observation"], dtype=np.float32)
        a = self._actions.astype(np.float32).reshape(self.num_envs, -1)
        d = np.asarray(dones, dtype=np.float32)
        learned = self.trainer.model(self._obs, a, s2, d).astype(np.float32)
        for i, info in enumerate(infos):
            info["original_env_rew"] = float(rewards[i])
        self.trainer.add(self._obs, a, s2, d)
        self._obs = np.asarray(obs, dtype=np.float32)
        self._actions = None
        return obs, learned, dones, infos

    def step(self, actions: np.ndarray) -> Tuple[np.ndarray, np.ndarray, np.ndarray, List[Dict[str, Any]]]:
        self.step_async(actions)
        return self.step_wait()

    def close(self) -> None:
        self.trainer.flush()
        self.venv.close()

    @property
    def unwrapped(self) -> Any:
        return getattr(self.venv, "unwrapped", self.venv)

    def getattr_depth_check(self, name: str, already_found: bool) -> Optional[str]:
        own = name in self.__dict__ or hasattr(type(self), name)
        if own and already_found:
            return f"{type(self).__module__}.{type(self).__name__}"
        return self.venv.getattr_depth_check(name, already_found or own)

    def __getattr__(self, name: str) -> Any:
        # Everything else of the VecEnv interface (seed, get_attr, env_method, ...) is the
        # wrapped env's.
        if name in ("venv", "trainer"):
            raise AttributeError(name)
        return getattr(self.venv, name)
