from typing import Any, Dict, List, Optional, Sequence, SupportsFloat, Tuple, Union

import gymnasium as gym
import numpy as np
import numpy.typing as npt
from gymnasium.vector import AutoresetMode, VectorEnv

DEFAULT_ID: str

class ExpertPolicy:
    def reset(self, seed: int) -> None: ...
    def __call__(self, obs: npt.ArrayLike) -> Union[npt.NDArray[np.float32], int]: ...

class MPGEnv(gym.Env[npt.NDArray[np.float32], Union[npt.NDArray[np.float32], int]]):
    env_id: str
    mpg_spec: Dict[str, Any]
    spec_info_keys: List[str]
    render_width: int
    render_height: int
    def __init__(
        self,
        env_id: str = ...,
        render_mode: Optional[str] = None,
        render_width: int = 256,
        render_height: int = 256,
        **options: Any,
    ) -> None: ...
    @property
    def horizon(self) -> int: ...
    def reset(
        self, *, seed: Optional[int] = None, options: Optional[Dict[str, Any]] = None
    ) -> Tuple[npt.NDArray[np.float32], Dict[str, Any]]: ...
    def step(
        self, action: Any
    ) -> Tuple[npt.NDArray[np.float32], SupportsFloat, bool, bool, Dict[str, Any]]: ...
    def render(self) -> Optional[npt.NDArray[np.uint8]]: ...  # type: ignore[override]
    def expert(self) -> ExpertPolicy: ...
    def close(self) -> None: ...

class MPGVectorEnv(VectorEnv[npt.NDArray[np.float32], npt.NDArray[Any], npt.NDArray[Any]]):
    env_id: str
    mpg_spec: Dict[str, Any]
    spec_info_keys: List[str]
    autoreset_mode: AutoresetMode
    def __init__(
        self,
        env_id: str = ...,
        num_envs: int = 1,
        autoreset_mode: Union[str, AutoresetMode] = ...,
        num_threads: int = 0,
        render_mode: Optional[str] = None,
        **options: Any,
    ) -> None: ...
    @property
    def num_threads(self) -> int: ...
    def reset(
        self,
        *,
        seed: Optional[Union[int, Sequence[Optional[int]]]] = None,
        options: Optional[Dict[str, Any]] = None,
    ) -> Tuple[npt.NDArray[np.float32], Dict[str, Any]]: ...
    def step(
        self, actions: Any
    ) -> Tuple[
        npt.NDArray[np.float32],
        npt.NDArray[np.float64],
        npt.NDArray[np.bool_],
        npt.NDArray[np.bool_],
        Dict[str, Any],
    ]: ...
    def expert(self) -> ExpertPolicy: ...
    def close_extras(self, **kwargs: Any) -> None: ...
