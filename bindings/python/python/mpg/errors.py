"""The exception tree of :mod:`mpg`.

Every error the Rust core reports arrives as one of these classes (the mapping is in one
place, ``bindings/python/src/error.rs``). Each class also derives from the builtin exception of
the same kind, so ``except ValueError`` still catches a bad shape or value.
"""

from __future__ import annotations

from typing import Optional

__all__ = [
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
]


class MpgError(Exception):
    """Base class of every error raised by mpg."""


class UnknownEnvError(MpgError, KeyError):
    """No environment is registered under this id."""

    # KeyError's str() quotes its argument; a message reads better without.
    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


class InvalidOptionsError(MpgError, ValueError):
    """Options (keyword arguments) are unknown, malformed, or do not apply to this env."""


class UnknownOptionError(InvalidOptionsError, TypeError):
    """An env constructor got a keyword argument that is no MPG option. Also a ``TypeError``
    whose message reads like Python's own ("got an unexpected keyword argument 'x'"), which
    libraries that probe constructors with optional kwargs (torchrl's ``frameskip``) rely on."""


class ShapeError(MpgError, ValueError):
    """An array has the wrong shape (an action, a batch of actions, a buffer)."""


class InvalidValueError(MpgError, ValueError):
    """A value is NaN, infinite, or outside what the space allows."""


class StateError(MpgError, RuntimeError):
    """A call came in the wrong order (``step`` before ``reset``, after the episode ended)."""


class UnimplementedError(MpgError, NotImplementedError):
    """The feature exists in the API but is not available (e.g. an env that does not render)."""


class DatasetFormatError(MpgError, ValueError):
    """A dataset file is malformed, truncated, or does not match its metadata.

    ``path`` names the file at fault.
    """

    def __init__(self, message: str, path: Optional[str] = None) -> None:
        super().__init__(message)
        self.path = path


class MpgIOError(MpgError, OSError):
    """A file could not be read or written; ``filename`` names it."""

    def __init__(self, message: str, path: Optional[str] = None) -> None:
        super().__init__(message)
        self.filename = path

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


class ExpertError(MpgError, RuntimeError):
    """A scripted expert could not act, or too few of its episodes succeeded."""


class CheckpointError(MpgError, ValueError):
    """A reward checkpoint is malformed, incomplete, or for another env; ``path`` names it."""

    def __init__(self, message: str, path: Optional[str] = None) -> None:
        super().__init__(message)
        self.path = path


class RewardError(MpgError, RuntimeError):
    """The reward's networks or its LP solver failed."""


class InternalError(MpgError, RuntimeError):
    """A bug in mpg (a panic in the Rust core, caught at the boundary)."""
