"""Writing a run's files: whole or not at all, and the hash of the configuration a resume
must match."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path


def atomic_write(path: Path, text: str) -> None:
    """``path`` written whole or not at all (a temporary file, then a rename); a failed
    write (disk full) leaves no temporary file and the old ``path`` as it was."""
    tmp = path.with_suffix(path.suffix + ".tmp")
    try:
        tmp.write_text(text)
        os.replace(tmp, path)
    except OSError:
        try:
            tmp.unlink(missing_ok=True)
        except OSError:
            pass
        raise


def config_hash(cfg: dict) -> str:
    """SHA-256 of ``cfg`` as sorted JSON (a value JSON cannot hold, by its ``str``): a resume
    refuses a directory whose manifest holds another."""
    return hashlib.sha256(json.dumps(cfg, sort_keys=True, default=str).encode()).hexdigest()
