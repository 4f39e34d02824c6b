"""User-facing errors: one line, naming the key and what is allowed."""

from __future__ import annotations

import importlib
import sys
from types import ModuleType

_WARNED: set[str] = set()


class ConfigError(ValueError):
    """A configuration, scenario, spec or CLI value is invalid."""


def deprecated(old: str, new: str) -> None:
    """One line on stderr, once per process: `old` still works, as `new`."""
    if old not in _WARNED:
        _WARNED.add(old)
        print(f"hcdqn: warning: {old} is deprecated; use {new}", file=sys.stderr)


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
