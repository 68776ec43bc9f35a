"""A batch's flights as the compiled loop keeps them (``experiment.fused``): blocks of
``BLOCK_STEPS`` steps, each holding only the fliers still flying or waiting as it opens.

Why not one (steps+1, fliers, 2) array: a paper batch's fliers are done (crossed) three
quarters of the time, so three quarters of that array (~190 MB) would hold nothing. Here a
block's rows are (step, column) with one column per flier not yet done, so per step the
fliers still flying write side by side, as in the dense array, and the memory touched is
what was flown (~50 MB). This machine pays ~3 ms for each MB a process touches for the first
time, once per worker. The blocks are laid out in order in one buffer per thread, reserved
at the dense size (never touched beyond what the blocks use) and kept from batch to batch.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

# Steps per block (>= 2).
BLOCK_STEPS = 64


@dataclass(frozen=True)
class BlockedPaths:
    """Flights ``c`` = 0..n-1: the position at step ``s`` (from the step the flight started
    to its last) is ``pool[base[b] + (s - b L) * ncol[b] + col[b, c]]``, ``b = s // L``,
    ``L`` the block length."""

    pool: np.ndarray  # (rows, 2), m
    col: np.ndarray  # (blocks, n) column of each flight in each block, -1: none
    base: np.ndarray  # (blocks,) first row of each block
    ncol: np.ndarray  # (blocks,) columns of each block
    block: int

    def at(self, c: int, steps: np.ndarray) -> np.ndarray:
        """(len(steps), 2) positions of flight ``c`` at ``steps`` (within its flight), m."""
        s = np.asarray(steps, dtype=np.int64)
        b = s // self.block
        return self.pool[self.base[b] + (s - b * self.block) * self.ncol[b] + self.col[b, c]]

    def columns(self, sl: slice) -> BlockedPaths:
        return BlockedPaths(self.pool, self.col[:, sl], self.base, self.ncol, self.block)


@dataclass(frozen=True)
class Blocks:
    """The compiled loop's block layout for ``n`` kept flights over ``n_steps`` steps."""

    pool: np.ndarray
    col: np.ndarray
    base: np.ndarray
    ncol: np.ndarray

    def paths(self) -> BlockedPaths:
        return BlockedPaths(self.pool, self.col, self.base, self.ncol, BLOCK_STEPS)


_POOL = threading.local()


def blocks_for(n: int, n_steps: int) -> Blocks:
    """The layout's arrays; the buffer is this thread's, valid until its next call (a batch's
    rows are made from it before the next batch starts)."""
    n_blocks = n_steps // BLOCK_STEPS + 1
    rows = n_blocks * BLOCK_STEPS * n
    pool = getattr(_POOL, "pool", None)
    if rows == 0:
        # Nothing kept (the first run of a batch flown twice): the thread's buffer stays.
        pool = np.empty((1, 2))
    elif pool is None or pool.shape[0] < rows:
        _POOL.pool = None  # the old one is freed before the new one is touched
        # Reserved, not touched: only the rows the blocks take are ever written.
        pool = _POOL.pool = np.empty((rows, 2))
    col = np.empty((n_blocks, n), dtype=np.int64)
    return Blocks(pool, col, np.zeros(n_blocks, dtype=np.int64), np.zeros(n_blocks, dtype=np.int64))
