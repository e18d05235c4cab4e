"""Reused output memory: the ``y`` / ``u`` block of a batch whose results are gone serves the next batch.

A batch of 30 ten-second runs writes ``y`` and ``u`` into 4.8 MB. Fresh memory of
that size is mapped page by page as the loop first writes it (measured 1.3-2 ms
of page faults per call on a 2-core VM, against 0.25-0.45 ms to write memory
already mapped), and the C allocator returns it to the system whenever another
large block is alive at the time, which is the usual case in a program that
keeps one result while it computes the next. :class:`BlockPool` keeps the
blocks it handed out and gives one again only when nothing else refers to it:
no result, no view of it (a NumPy view refers to the block that owns the
memory), no other thread. The loop writes every element of the block
(``NaN`` after a failure), so a reused block gives the same result as a new one.

The pool holds at most ``max_bytes`` (64 MB for the simulator's); larger blocks
are not kept. ``simulate_batch(workspace=...)`` is the explicit alternative for
a caller that wants its own memory reused (tuning).
"""

from __future__ import annotations

import sys
import threading

import numpy as np

__all__ = ["BlockPool", "OUTPUTS"]

#: references to a block that nobody else holds, as ``sys.getrefcount`` counts them inside
#: ``BlockPool.take``: the pool's list, the loop variable and getrefcount's own argument
_FREE = 3


class BlockPool:
    """Float64 blocks handed out for writing and reused once nothing refers to them.

    Parameters
    ----------
    max_bytes : int
        The most memory the pool keeps (blocks in use included); a block that
        would exceed it is made and handed out without being kept.

    Examples
    --------
    >>> pool = BlockPool(2**20)
    >>> a = pool.take((2, 3))
    >>> pool.take((2, 3)) is a          # a is referenced: another block
    False
    >>> first = id(a)
    >>> del a
    >>> id(pool.take((2, 3))) == first  # nothing refers to it any more: reused
    True
    """

    def __init__(self, max_bytes: int) -> None:
        if not max_bytes >= 0:
            raise ValueError(f"max_bytes: must be >= 0 (got {max_bytes!r})")
        self.max_bytes = int(max_bytes)
        self._blocks: list[np.ndarray] = []
        self._lock = threading.Lock()

    def take(self, shape: tuple[int, ...]) -> np.ndarray:
        """An uninitialised C-contiguous float64 array of ``shape``: a free kept one, or a new one."""
        shape = tuple(int(n) for n in shape)
        with self._lock:
            for block in self._blocks:
                if block.shape == shape and sys.getrefcount(block) <= _FREE:
                    return block
            block = np.empty(shape)
            self._keep(block)
            return block

    def _keep(self, block: np.ndarray) -> None:
        if block.nbytes > self.max_bytes:
            return
        total = sum(b.nbytes for b in self._blocks) + block.nbytes
        if total > self.max_bytes:  # drop free blocks, oldest first, to make room
            kept = []
            for old in self._blocks:
                if total > self.max_bytes and sys.getrefcount(old) <= _FREE:
                    total -= old.nbytes
                else:
                    kept.append(old)
                del old
            self._blocks = kept
        if total <= self.max_bytes:
            self._blocks.append(block)

    @property
    def nbytes(self) -> int:
        """The memory the pool keeps [bytes]."""
        return sum(b.nbytes for b in self._blocks)


#: the simulator's pool for the ``y`` / ``u`` blocks of ``simulate_batch``
OUTPUTS = BlockPool(64 * 2**20)
