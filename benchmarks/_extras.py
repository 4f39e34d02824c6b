"""The benchmarks' optional extras, checked before a benchmark starts: a missing one is one line
naming it and a non-zero exit, not a traceback midway through the run."""

from __future__ import annotations

import importlib
import sys
from pathlib import Path


def require(module: str, extra: str) -> None:
    """Exit with one line naming `extra` and how to install it, unless `module` imports."""
    try:
        importlib.import_module(module)
    except ImportError:
        sys.exit(
            f"{Path(sys.argv[0]).name}: {module} is not installed; install the {extra} extra: pip install -e '.[{extra}]'"
        )
