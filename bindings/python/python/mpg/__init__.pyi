from typing import List

from . import datasets as datasets
from . import wrappers as wrappers
from .envs import ExpertPolicy as ExpertPolicy
from .envs import MPGEnv as MPGEnv
from .envs import MPGVectorEnv as MPGVectorEnv
from .errors import CheckpointError as CheckpointError
from .errors import DatasetFormatError as DatasetFormatError
from .errors import ExpertError as ExpertError
from .errors import InternalError as InternalError
from .errors import InvalidOptionsError as InvalidOptionsError
from .errors import InvalidValueError as InvalidValueError
from .errors import MpgError as MpgError
from .errors import MpgIOError as MpgIOError
from .errors import RewardError as RewardError
from .errors import ShapeError as ShapeError
from .errors import StateError as StateError
from .errors import UnimplementedError as UnimplementedError
from .errors import UnknownEnvError as UnknownEnvError
from .errors import UnknownOptionError as UnknownOptionError
from .reward import RewardModel as RewardModel

__version__: str

def ids() -> List[str]: ...
def register_envs() -> List[str]: ...
