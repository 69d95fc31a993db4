import os
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

METHODS: Tuple[str, ...]
DatasetLike = Union[Dict[str, Any], Sequence[Dict[str, Any]]]

class RewardModel:
    spec: Dict[str, Any]
    env_id: str
    def __init__(
        self,
        method: str = "mpg",
        env_id: str = ...,
        *,
        target: Optional[Union[int, DatasetLike]] = None,
        pool: Optional[DatasetLike] = None,
        seed: int = 0,
        env_options: Optional[Dict[str, Any]] = None,
        data_dir: Optional[Union[str, os.PathLike[str]]] = None,
        **config: Any,
    ) -> None: ...
    @classmethod
    def load(cls, path: Union[str, os.PathLike[str]]) -> RewardModel: ...
    def save(self, path: Union[str, os.PathLike[str]]) -> None: ...
    @property
    def config(self) -> Dict[str, Any]: ...
    @property
    def method(self) -> str: ...
    @property
    def tasks(self) -> List[str]: ...
    @property
    def num_params(self) -> int: ...
    def pretrain(self, steps: int) -> Dict[str, Any]: ...
    def update(self, steps: int = 1, prox_steps: Optional[int] = None) -> Dict[str, Any]: ...
    def observe(self, state: npt.ArrayLike, action: npt.ArrayLike, next_state: npt.ArrayLike, done: npt.ArrayLike) -> None: ...
    def score(
        self, state: npt.ArrayLike, action: npt.ArrayLike, next_state: npt.ArrayLike, done: npt.ArrayLike
    ) -> Dict[str, npt.NDArray[np.float32]]: ...
    def __call__(
        self, state: npt.ArrayLike, action: npt.ArrayLike, next_state: npt.ArrayLike, done: npt.ArrayLike
    ) -> npt.NDArray[np.float32]: ...
