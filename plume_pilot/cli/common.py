"""What every face of the command line shares: the help layout and the bundled-file note
(plume_common.cli's, which the SITL's own command line shares too), the argparse types of
numbers that must be in range (a bad one is exit 2, naming the option), and how an outcome
line names the end action."""

from __future__ import annotations

import argparse
import errno
import math
import sys

# The faces import these from here; the SITL's command line (python -m sim.sitl) shares them.
from plume_common.cli import BUNDLED, HelpFormatter  # noqa: F401

# A write that failed for want of space (disk full, quota): not bad input; exit 3, and what
# was finished is kept.
DISK_FULL = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)


def cli_error(command: str, text: str, code: int = 2) -> int:
    """Say on stderr what stopped ``plume-pilot <command>``; returns its exit code (2: bad
    input; 3: a write that failed, what was finished kept)."""
    print(f"plume-pilot {command}: error: {text}", file=sys.stderr)
    return code


def end_action_text(action: str | None) -> str:
    """An outcome line's's end action: ``None`` means none was performed (e.g. stopped before
    take-off, or the vehicle handed to someone else)."""
    return f"end action {action}" if action else "no end action"


def positive_float(text: str) -> float:
    """argparse type: a finite number > 0 (argparse names the option in its error)."""
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {text!r}") from None
    if not (math.isfinite(x) and x > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return x


def nonnegative_int(text: str) -> int:
    """argparse type: a whole number >= 0 (a seed)."""
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a whole number >= 0, got {text!r}") from None
    if n < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {n}")
    return n
