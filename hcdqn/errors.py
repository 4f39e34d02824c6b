"""User-facing errors: one line, naming the key and what is allowed."""

from __future__ import annotations

import importlib
from types import ModuleType


class ConfigError(ValueError):
    """A configuration, scenario, spec or CLI value is invalid."""


class MissingExtraError(ImportError):
    """An optional dependency is not installed."""


def require_extra(module: str, extra: str) -> ModuleType:
    """Import `module`, or raise a one-line error naming the extra that provides it."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise MissingExtraError(
            f"{module} is not installed; install it with: pip install 'hcdqn[{extra}]' ({exc})"
        ) from None
