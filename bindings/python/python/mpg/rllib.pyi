from typing import Any, Callable, Dict, List, Optional, Sequence, Tuple, Type

import gymnasium
import numpy as np
import numpy.typing as npt

from .errors import MpgError

class RewardServerError(MpgError, ConnectionError): ...

class RewardClient:
    url: str
    model: str
    def __init__(self, url: str, model: str, *, token: Optional[str] = None, timeout: float = 60.0) -> None: ...
    def request(
        self, method: str, path: str, body: Optional[bytes] = None, headers: Optional[Dict[str, str]] = None
    ) -> Tuple[int, Dict[str, str], bytes]: ...
    def close(self) -> None: ...
    def describe(self) -> Dict[str, Any]: ...
    def observe(self, obs: npt.ArrayLike, action: npt.ArrayLike, next_obs: npt.ArrayLike, done: npt.ArrayLike) -> Dict[str, Any]: ...
    def infer(
        self, obs: npt.ArrayLike, action: npt.ArrayLike, next_obs: npt.ArrayLike, done: npt.ArrayLike
    ) -> npt.NDArray[np.float32]: ...
    def update(
        self, steps: int, *, prox_steps: Optional[int] = None, poll_seconds: float = 0.05, timeout: float = 3600.0
    ) -> Dict[str, Any]: ...
    def pretrain(self, steps: int, *, poll_seconds: float = 0.05, timeout: float = 3600.0) -> Dict[str, Any]: ...

class EnvCreator:
    env_id: str
    def __init__(self, env_id: str) -> None: ...
    def __call__(self, env_config: Optional[Dict[str, Any]] = None) -> gymnasium.Env[Any, Any]: ...

def register_envs(ids: Optional[Sequence[str]] = None) -> List[str]: ...
def episode_transitions(
    episodes: Sequence[Any], to_env_action: Callable[[npt.NDArray[np.float32]], npt.NDArray[np.float32]]
) -> Tuple[npt.NDArray[np.float32], npt.NDArray[np.float32], npt.NDArray[np.float32], npt.NDArray[np.float32], List[int]]: ...

class MPGRewardCallback:
    url: str
    model: str
    token: Optional[str]
    update_steps: int
    timeout: float
    client: RewardClient
    last_batch: Optional[Dict[str, Any]]
    def __init__(self) -> None: ...
    def on_sample_end(self, *, env_runner: Any = None, metrics_logger: Any = None, samples: Any = None, **kwargs: Any) -> None: ...
    def on_algorithm_init(self, *, algorithm: Any = None, metrics_logger: Any = None, **kwargs: Any) -> None: ...
    def on_train_result(
        self, *, algorithm: Any = None, metrics_logger: Any = None, result: Optional[Dict[str, Any]] = None, **kwargs: Any
    ) -> None: ...

def reward_callback(
    url: str,
    model: str,
    *,
    update_steps: int = 1,
    token: Optional[str] = None,
    timeout: float = 60.0,
    base: Type[MPGRewardCallback] = ...,
) -> Type[MPGRewardCallback]: ...
