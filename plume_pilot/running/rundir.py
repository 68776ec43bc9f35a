"""One run per results directory: the files a run owns, and the rule for an ``--out`` that
already holds one.

A run's directory is marked by its ``manifest.json`` (written first, removed last), whose
``experiment`` or ``campaign`` key says what wrote it. An ``--out`` holding a run
is refused unless resumed (``--resume`` completes it) or replaced (``--force``): replacing
removes exactly the run's own files (:class:`RunFiles`: known names and figure patterns) and
leaves anything else in the directory alone, so a directory never mixes two runs and a
user's own files are never deleted. Files of a run's names in a directory without a
manifest are not a run's: they are refused, never overwritten.
"""

from __future__ import annotations

import fnmatch
import json
import shutil
from dataclasses import dataclass
from pathlib import Path

from plume_common.dataconf import ConfigError

MANIFEST = "manifest.json"


@dataclass(frozen=True)
class RunFiles:
    """What one kind of run writes at the top of its directory: ``names`` (files or
    directories) and ``patterns`` (glob patterns of files, e.g. figures), each also with
    the ``.tmp`` suffix an interrupted atomic write leaves."""

    kind: str
    names: frozenset[str]
    patterns: tuple[str, ...] = ()

    def owns(self, name: str) -> bool:
        name = name.removesuffix(".tmp")
        return name in self.names or any(fnmatch.fnmatchcase(name, p) for p in self.patterns)

    def owned(self, d: Path) -> list[str]:
        """The entries of ``d`` a run of this kind wrote (sorted; none if ``d`` is absent)."""
        if not d.is_dir():
            return []
        return sorted(p.name for p in d.iterdir() if self.owns(p.name))

    def clear(self, d: Path) -> None:
        """Remove the run's own entries from ``d``, the manifest last (an interruption leaves
        a directory still marked as a run, to be replaced again)."""
        for name in self.owned(d):
            if name != MANIFEST:
                _remove(d / name)
        _remove(d / MANIFEST)


def _remove(p: Path) -> None:
    if p.is_dir() and not p.is_symlink():
        shutil.rmtree(p)
    else:
        p.unlink(missing_ok=True)


def manifest_kind(d: Path) -> str | None:
    """What kind of run ``d`` holds (None: no run; ``"unknown"``: an unreadable manifest)."""
    p = d / MANIFEST
    if not p.is_file():
        return None
    try:
        m = json.loads(p.read_text())
    except (OSError, ValueError):
        return "unknown"
    if not isinstance(m, dict):
        return "unknown"
    return next((k for k in ("experiment", "campaign") if k in m), "unknown")


def claim(d: Path, files: RunFiles, *, resume: bool, force: bool, what: str = "") -> None:
    """Check (and with ``force``, empty of the old run) ``d`` before a run of ``files.kind``
    writes there; raises :class:`ConfigError` (naming ``--out`` and the reason) if it may not.

    ``what``: a few words on the run found, for the message (e.g. "3 of 4 flights done")."""
    a = "an" if files.kind[0] in "aeiou" else "a"
    if resume and force:
        raise ConfigError("--resume and --force exclude each other", source=f"--out {d}")
    kind = manifest_kind(d)
    if kind is None:
        theirs = files.owned(d)
        if theirs:
            raise ConfigError(
                f"holds {', '.join(theirs)}, not written by {a} {files.kind} run (no {MANIFEST}); "
                "move them or use another --out",
                source=f"--out {d}",
            )
        return
    if kind != files.kind:
        raise ConfigError(
            f"holds a run of another kind ({kind}, see {MANIFEST}); use another --out",
            source=f"--out {d}",
        )
    if resume:
        return
    if not force:
        found = f" ({what})" if what else ""
        raise ConfigError(
            f"already holds {a} {files.kind} run{found}: --resume completes it, --force replaces it "
            "(removing that run's files only)",
            source=f"--out {d}",
        )
    files.clear(d)
