import os
from typing import Any, Dict, List, Optional, Tuple, Union

PathLike = Union[str, os.PathLike[str]]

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
) -> Dict[str, Any]: ...
def save(
    data: Dict[str, Any],
    path: PathLike,
    *,
    options: Optional[Dict[str, Any]] = None,
    policy: Optional[str] = None,
    seed: Optional[int] = None,
    only_successful: Optional[bool] = None,
) -> Dict[str, Any]: ...
def load(path: PathLike) -> Dict[str, Any]: ...
def preset(name: str) -> Dict[str, Any]: ...
def default_data_dir() -> str: ...
def preset_data(env_id: str, data_dir: Optional[PathLike] = None) -> Tuple[Dict[str, Any], Dict[str, Any]]: ...
def episodes(data: Dict[str, Any]) -> List[Dict[str, Any]]: ...
def concat(parts: List[Dict[str, Any]]) -> Dict[str, Any]: ...
def to_minari(data: Dict[str, Any], dataset_id: str, **kwargs: Any) -> Any: ...
