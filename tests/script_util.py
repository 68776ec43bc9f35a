"""The repository's example scripts (files, not packages) loaded as modules, for the tests
that run their parts."""

from __future__ import annotations

import importlib.util
from pathlib import Path
from types import ModuleType

ROOT = Path(__file__).resolve().parent.parent


def load_script(rel_path: str, name: str) -> ModuleType:
    """The script at ``rel_path`` (from the repository's root), run as module ``name``."""
    spec = importlib.util.spec_from_file_location(name, ROOT / rel_path)
    assert spec is not None and spec.loader is not None, rel_path
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod
