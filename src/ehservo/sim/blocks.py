"""Reused output memory: the ``y`` / ``u`` block of a batch whose results are gone serves the next batch.

A batch of 30 ten-second runs writes ``y`` and ``u`` into 4.8 MB. Fresh memory of
that size is mapped page by page as the loop first writes it (measured 1.3-2 ms
of page faults per call on a 2-core VM, against 0.25-0.45 ms to write memory
already mapped), and the C allocator returns it to the system whenever another
large block is alive at the time, which is the usual case in a program that
keeps one result while it computes the next. :class:`BlockPool` keeps the
blocks it handed out and gives one again only when nothing else refers to it:
no result, no view of it (a NumPy view refers to the block that owns the
memory), no other thread. "Nothing else" is read from ``sys.getrefcount``,
compared with that of a block the pool never hands out, counted by the same
expression: no assumption on how the interpreter counts. The loop writes every element of the block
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
        # the first entry is a block never handed out: its reference count, taken by the same
        # code as the others', is that of a free block (whatever the interpreter counts)
        self._blocks: list[np.ndarray] = [np.empty(0)]
        self._lock = threading.Lock()

    def _free(self) -> list[bool]:
        """For each kept block after the first: whether nothing outside the pool refers to it."""
        refs = [sys.getrefcount(block) for block in self._blocks]  # one expression for all
        return [r <= refs[0] for r in refs[1:]]

    def take(self, shape: tuple[int, ...]) -> np.ndarray:
        """An uninitialised C-contiguous float64 array of ``shape``: a free kept one, or a new one."""
        shape = tuple(int(n) for n in shape)
        with self._lock:
            free = self._free()  # before any other reference to the blocks is made here
            for i, ok in enumerate(free, start=1):
                if ok and self._blocks[i].shape == shape:
                    return self._blocks[i]
            block = np.empty(shape)
            self._keep(block)
            return block

    def _keep(self, block: np.ndarray) -> None:
        if block.nbytes > self.max_bytes:
            return
        total = self.nbytes + block.nbytes
        if total > self.max_bytes:  # drop free blocks, oldest first, to make room
            free = self._free()
            drop = set()
            for i, ok in enumerate(free, start=1):
                if ok and total > self.max_bytes:
                    total -= self._blocks[i].nbytes
                    drop.add(i)
            self._blocks = [b for i, b in enumerate(self._blocks) if i not in drop]
        if total <= self.max_bytes:
            self._blocks.append(block)

    @property
    def nbytes(self) -> int:
        """The memory the pool keeps [bytes]."""
        return sum(b.nbytes for b in self._blocks)


#: the simulator's pool for the ``y`` / ``u`` blocks of ``simulate_batch``
OUTPUTS = BlockPool(64 * 2**20)
