"""Gymnasium environments backed by the Rust core: :class:`MPGEnv` (one env) and
:class:`MPGVectorEnv` (N envs stepped by the core's thread pool, the GIL released).

Seeding: ``reset(seed=s)`` seeds the core with exactly ``s``, so a Python episode equals the
Rust, C and HTTP episode of the same seed; ``super().reset(seed=s)`` still runs, so
``np_random`` is seeded as gymnasium's checker expects. An unseeded ``reset()`` continues the
core's random stream; the very first one, if no seed was ever given, draws the core seed from
``np_random``.
"""

from __future__ import annotations

import json
from typing import Any, Dict, List, Optional, Sequence, SupportsFloat, Tuple, Union

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from . import _mpg
from ._util import base_info, check_option_names, check_seed, derived_seed, options_json, space_from_spec
from .errors import InvalidOptionsError, InvalidValueError, ShapeError

__all__ = ["MPGEnv", "MPGVectorEnv", "ExpertPolicy"]

DEFAULT_ID = "MPG-Maze2D-v0"


def _discrete_action(action: Any) -> np.ndarray:
    arr = np.asarray(action)
    if arr.shape not in ((), (1,)):
        raise ShapeError(f"action: a Discrete action is one integer, got shape {arr.shape}")
    if arr.dtype.kind not in "iuf":
        raise InvalidValueError(f"action: a Discrete action must be an integer, got {action!r}")
    return arr.astype(np.float32).reshape(1)


def _box_action(action: Any) -> np.ndarray:
    try:
        return np.ascontiguousarray(action, dtype=np.float32)
    except (TypeError, ValueError) as e:
        raise InvalidValueError(f"action is not an array of numbers: {e}") from None


class ExpertPolicy:
    """The task's scripted expert: ``policy.reset(seed)`` at the start of an episode, then
    ``policy(obs)`` gives the action (an ``int`` for a Discrete action space)."""

    def __init__(self, raw: Any, discrete: bool) -> None:
        self._raw = raw
        self._discrete = discrete

    def reset(self, seed: int) -> None:
        self._raw.reset(check_seed(seed))

    def __call__(self, obs: Any) -> Union[np.ndarray, int]:
        a = self._raw.act(np.ascontiguousarray(obs, dtype=np.float32))
        return int(a[0]) if self._discrete else a


class MPGEnv(gym.Env[np.ndarray, Union[np.ndarray, int]]):
    """One MPG environment. Build it with ``gymnasium.make("MPG-Maze2D-v0", **options)``.

    Options are those of the Rust ``EnvOptions`` (``horizon``, ``terminate_on_success``,
    ``observe_goal``, ``factors``, ``success_radius``); an unknown one raises
    :class:`mpg.InvalidOptionsError`.
    ``render_mode="rgb_array"`` works for envs that render; ``render_width`` and
    ``render_height`` set the frame size.

    ``info`` holds ``success`` (0.0/1.0, Meta-World style), ``is_success`` (bool, SB3 style)
    and the env's extra values (``spec_info_keys``).
    """

    metadata: Dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(
        self,
        env_id: str = DEFAULT_ID,
        render_mode: Optional[str] = None,
        render_width: int = 256,
        render_height: int = 256,
        **options: Any,
    ) -> None:
        self.env_id: str = _mpg.canonical_id(env_id)
        check_option_names("MPGEnv", self.env_id, options)
        self._raw = _mpg.Env(self.env_id, options_json(options))
        self.mpg_spec: Dict[str, Any] = json.loads(self._raw.spec_json)
        self.observation_space = space_from_spec(self.mpg_spec["observation_space"])
        self.action_space = space_from_spec(self.mpg_spec["action_space"])
        self._discrete = isinstance(self.action_space, gym.spaces.Discrete)
        self.spec_info_keys: List[str] = list(self.mpg_spec["info_keys"])
        renders = bool(self.mpg_spec["renders"])
        # Per instance: the class-level list lets gymnasium.make accept the mode; this one
        # tells the checker what this particular id can do.
        self.metadata = {**type(self).metadata, "render_modes": ["rgb_array"] if renders else []}
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise InvalidOptionsError(
                f"render_mode {render_mode!r} is not supported by {self.env_id} "
                f"(supported: {self.metadata['render_modes']})"
            )
        self.render_mode = render_mode
        self.render_width = int(render_width)
        self.render_height = int(render_height)
        self._seeded = False

    @property
    def horizon(self) -> int:
        """Steps before the core truncates an episode."""
        return int(self.mpg_spec["horizon"])

    def reset(
        self, *, seed: Optional[int] = None, options: Optional[Dict[str, Any]] = None
    ) -> Tuple[np.ndarray, Dict[str, Any]]:
        if options:
            raise InvalidOptionsError(
                f"reset options are not supported (got {sorted(options)}); "
                "pass env options to gymnasium.make"
            )
        if seed is not None:
            core_seed: Optional[int] = check_seed(seed)
        super().reset(seed=seed)
        if seed is None:
            core_seed = None if self._seeded else derived_seed(self.np_random)
        obs = self._raw.reset(core_seed)
        self._seeded = True
        return obs, base_info(self.spec_info_keys, False, self._raw.info())

    def step(
        self, action: Any
    ) -> Tuple[np.ndarray, SupportsFloat, bool, bool, Dict[str, Any]]:
        a = _discrete_action(action) if self._discrete else _box_action(action)
        obs, reward, terminated, truncated, success = self._raw.step(a)
        return obs, reward, terminated, truncated, base_info(
            self.spec_info_keys, success, self._raw.info()
        )

    def render(self) -> Optional[np.ndarray]:  # type: ignore[override]
        if self.render_mode is None:
            gym.logger.warn(
                "render() was called without a render_mode; make the env with "
                'render_mode="rgb_array"'
            )
            return None
        return self._raw.render(self.render_width, self.render_height)

    def expert(self) -> ExpertPolicy:
        """A fresh instance of this task's scripted expert."""
        return ExpertPolicy(self._raw.expert(), self._discrete)

    def close(self) -> None:
        # The core env holds no OS resources; dropping it happens with the object.
        super().close()


def _autoreset_mode(mode: Union[str, AutoresetMode]) -> AutoresetMode:
    if isinstance(mode, AutoresetMode):
        return mode
    names = {m.value.lower(): m for m in AutoresetMode}
    names.update({m.name.lower(): m for m in AutoresetMode})
    key = str(mode).lower()
    if key not in names:
        raise InvalidOptionsError(
            f"autoreset_mode {mode!r} is not one of next_step, same_step, disabled"
        )
    return names[key]


_CORE_MODE = {
    AutoresetMode.NEXT_STEP: "next_step",
    AutoresetMode.SAME_STEP: "same_step",
    AutoresetMode.DISABLED: "disabled",
}


class MPGVectorEnv(VectorEnv[np.ndarray, np.ndarray, np.ndarray]):
    """``num_envs`` MPG envs of one id, stepped in Rust. ``gymnasium.make_vec(id, num_envs=N)``
    returns this class.

    ``autoreset_mode`` is ``NEXT_STEP`` (default, as gymnasium and EnvPool), ``SAME_STEP``
    (``info["final_obs"]`` / ``info["final_info"]`` hold the ended episode's last step) or
    ``DISABLED`` (reset ended envs with ``reset(options={"reset_mask": mask})``).
    ``reset(seed=s)`` seeds env ``i`` with ``s + i``, as ``SyncVectorEnv`` does.
    """

    metadata: Dict[str, Any] = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(
        self,
        env_id: str = DEFAULT_ID,
        num_envs: int = 1,
        autoreset_mode: Union[str, AutoresetMode] = AutoresetMode.NEXT_STEP,
        num_threads: int = 0,
        render_mode: Optional[str] = None,
        **options: Any,
    ) -> None:
        if render_mode is not None:
            raise InvalidOptionsError("MPGVectorEnv does not render; use MPGEnv for frames")
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)):
            raise InvalidOptionsError(f"num_envs must be an int, got {num_envs!r}")
        if isinstance(num_threads, bool) or not isinstance(num_threads, (int, np.integer)):
            raise InvalidOptionsError(f"num_threads must be an int, got {num_threads!r}")
        if num_envs < 1 or num_threads < 0:
            raise InvalidOptionsError(
                f"num_envs must be >= 1 and num_threads >= 0, got {num_envs} and {num_threads}"
            )
        mode = _autoreset_mode(autoreset_mode)
        self.env_id: str = _mpg.canonical_id(env_id)
        check_option_names("MPGVectorEnv", self.env_id, options)
        config = json.dumps({"autoreset": _CORE_MODE[mode], "num_threads": int(num_threads)})
        self._raw = _mpg.VecEnv(self.env_id, options_json(options), int(num_envs), config)
        self.mpg_spec: Dict[str, Any] = json.loads(self._raw.spec_json)
        self.num_envs = int(num_envs)
        self.single_observation_space = space_from_spec(self.mpg_spec["observation_space"])
        self.single_action_space = space_from_spec(self.mpg_spec["action_space"])
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._discrete = isinstance(self.single_action_space, gym.spaces.Discrete)
        self._act_dim = 1 if self._discrete else int(self.single_action_space.shape[0])
        self.spec_info_keys: List[str] = list(self.mpg_spec["info_keys"])
        self.metadata = {**type(self).metadata, "autoreset_mode": mode}
        self.autoreset_mode = mode
        self.render_mode = None
        self._started = False

    @property
    def num_threads(self) -> int:
        """Worker threads of the core's pool."""
        return int(self._raw.num_threads)

    def _infos(self, success: np.ndarray, values: np.ndarray, mask: np.ndarray) -> Dict[str, Any]:
        # Gymnasium's batched-info layout: one array per key plus a "_key" bool mask. Rows
        # outside the mask hold zeros, as in SyncVectorEnv.
        if mask.all():
            ok = success.copy()
            vals = values.astype(np.float64)
        else:
            ok = success & mask
            vals = np.where(mask[:, None], values, 0.0).astype(np.float64)
        infos: Dict[str, Any] = {
            "success": ok.astype(np.float64),
            "_success": mask.copy(),
            "is_success": ok,
            "_is_success": mask.copy(),
        }
        for k, key in enumerate(self.spec_info_keys):
            infos[key] = vals[:, k].copy()
            infos["_" + key] = mask.copy()
        return infos

    def reset(
        self,
        *,
        seed: Optional[Union[int, Sequence[Optional[int]]]] = None,
        options: Optional[Dict[str, Any]] = None,
    ) -> Tuple[np.ndarray, Dict[str, Any]]:
        options = dict(options or {})
        mask_opt = options.pop("reset_mask", None)
        if options:
            raise InvalidOptionsError(f"unknown reset options {sorted(options)}")
        n = self.num_envs
        if mask_opt is not None:
            mask = np.asarray(mask_opt)
            if mask.dtype != np.bool_ or mask.shape != (n,):
                raise ShapeError(
                    f"reset_mask must be a bool array of shape ({n},), "
                    f"got {mask.dtype} {mask.shape}"
                )
        else:
            mask = np.ones(n, dtype=bool)

        if seed is None or isinstance(seed, (int, np.integer)):
            core_seed = None if seed is None else check_seed(seed)
            super().reset(seed=None if seed is None else int(seed))
            if core_seed is None and not self._started:
                core_seed = derived_seed(self.np_random)
            if mask.all():
                out = self._raw.reset(core_seed)
            else:
                if not self._started:
                    raise InvalidOptionsError("the first reset must reset every env (no reset_mask)")
                out = self._raw.reset_masked(mask.tolist(), core_seed)
        else:
            seeds = list(seed)
            if len(seeds) != n:
                raise ShapeError(f"seed list: expected {n} seeds, got {len(seeds)}")
            if not self._started:
                self._raw.reset(derived_seed(self.np_random))
                self._started = True
            out = None
            for i, s in enumerate(seeds):
                if not mask[i]:
                    continue
                one = [j == i for j in range(n)]
                # The core seeds env i with base + i; choose base so that env i gets s.
                base = None if s is None else (check_seed(s) - i) % 2**64
                out = self._raw.reset_masked(one, base)
            if out is None:
                raise InvalidOptionsError("reset_mask selects no env")
        self._started = True
        obs = out["obs"]
        return obs, self._infos(out["success"], out["info"], mask)

    def step(
        self, actions: Any
    ) -> Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, Dict[str, Any]]:
        n = self.num_envs
        a = _box_action(actions)
        if self._discrete:
            if a.shape != (n,) and a.shape != (n, 1):
                raise ShapeError(f"actions: expected shape ({n},), got {a.shape}")
            a = a.reshape(n, 1)
        out = self._raw.step(a)
        all_rows = np.ones(n, dtype=bool)
        if self.autoreset_mode is AutoresetMode.SAME_STEP:
            has_final = out["has_final"]
            # After a same-step reset the row's info is the new episode's reset info.
            success = np.where(has_final, False, out["success"])
            infos = self._infos(success, out["info"], all_rows)
            if has_final.any():
                final_obs = np.empty(n, dtype=object)
                for i in range(n):
                    final_obs[i] = out["final_obs"][i].copy() if has_final[i] else None
                infos["final_obs"] = final_obs
                infos["_final_obs"] = has_final.copy()
                infos["final_info"] = self._infos(out["success"], out["final_info"], has_final)
                infos["_final_info"] = has_final.copy()
        else:
            infos = self._infos(out["success"], out["info"], all_rows)
        return out["obs"], out["rewards"], out["terminated"], out["truncated"], infos

    def expert(self) -> ExpertPolicy:
        """A fresh scripted expert for one env of this batch (call it per row)."""
        return MPGEnv(self.env_id, **(self.mpg_spec.get("options") or {})).expert()

    def close_extras(self, **kwargs: Any) -> None:
        pass


