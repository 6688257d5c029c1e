"""Random streams of a batched environment: one ``numpy.random.Generator`` per batch copy.

The system-model functions draw small-scale fading with a single call such as
``rng.standard_normal(batch_shape + tail)``. :class:`BatchStreams` accepts those calls and fills copy
``b`` of the leading batch axis from copy ``b``'s own generator, so that copy ``b`` of a batched core sees
exactly the numbers a single-copy core with the same seed would see (a batch equals a loop over single
environments). Seeds are derived from one root: copy ``b`` of seed ``s`` uses
``SeedSequence(s, spawn_key=(b,))``, independent of the batch size.
"""
from __future__ import annotations

import numbers
from collections.abc import Sequence

import numpy as np

__all__ = ["BatchStreams", "ReplayGenerator", "copy_seed_sequences"]


def copy_seed_sequences(seed, batch: int) -> list[np.random.SeedSequence]:
    """Per-copy seed sequences for ``seed`` (int, SeedSequence, None, or a sequence of ``batch`` of those).

    Parameters
    ----------
    seed : int, numpy.random.SeedSequence, None or sequence
        An int or SeedSequence is the root: copy ``b`` gets the child with spawn key ``(b,)``. None draws a
        fresh root from the OS. A sequence gives each copy its own seed (an int ``s`` there means
        ``SeedSequence(s)``).
    batch : int
        Number of copies.
    """
    if seed is None or isinstance(seed, (numbers.Integral, np.random.SeedSequence)):
        root = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(
            None if seed is None else _check_int(seed))
        key = tuple(root.spawn_key)
        return [np.random.SeedSequence(root.entropy, spawn_key=key + (b,)) for b in range(batch)]
    if isinstance(seed, Sequence) and not isinstance(seed, str):
        if len(seed) != batch:
            raise ValueError(f"seed is a sequence of length {len(seed)}: it must hold one seed per copy "
                             f"(batch = {batch})")
        return [s if isinstance(s, np.random.SeedSequence) else np.random.SeedSequence(_check_int(s)) for s in seed]
    raise ValueError(f"seed = {seed!r} is invalid: must be None, an integer >= 0, a numpy SeedSequence, "
                     f"or a sequence of {batch} of those")


def _check_int(s) -> int:
    if isinstance(s, bool) or not isinstance(s, numbers.Integral) or s < 0:
        raise ValueError(f"seed = {s!r} is invalid: must be an integer >= 0")
    return int(s)


class BatchStreams:
    """A stand-in for ``numpy.random.Generator`` whose draws are split along a leading batch axis.

    Parameters
    ----------
    seeds : list of numpy.random.SeedSequence
        One per copy (see :func:`copy_seed_sequences`).
    shared : bool
        If True, one generator (seeded by the first sequence's root) serves the whole batch with one
        call per draw; copies are then not separable.
    """

    #: normals drawn ahead per copy: one Python-level call per copy every few slots instead of one per link
    CHUNK = 4096

    def __init__(self, seeds: list[np.random.SeedSequence], shared: bool = False):
        self.batch = len(seeds)
        self._buf = np.empty((self.batch, 0))
        self._pos = self._end = 0
        self.shared = shared
        if shared:
            s0 = seeds[0]
            self._one = np.random.default_rng(np.random.SeedSequence(s0.entropy, spawn_key=tuple(s0.spawn_key[:-1])))
            self.generators = [self._one]
        else:
            self.generators = [np.random.default_rng(s) for s in seeds]
        self.record: list | None = None  # set to [] to keep every draw (tests, notebooks)

    def _split(self, method: str, size, **kw) -> np.ndarray:
        out = self._draw(method, size, **kw)
        if self.record is not None:
            self.record.append((method, out.copy()))
        return out

    def _draw(self, method: str, size, **kw) -> np.ndarray:
        size = (size,) if isinstance(size, numbers.Integral) else tuple(size)
        if self.shared:
            return getattr(self._one, method)(size=size, **kw)
        if not size or size[0] != self.batch:
            raise ValueError(f"a draw of shape {size} does not lead with the batch axis ({self.batch}): "
                             "every random draw of the environment must be batched")
        if method == "standard_normal" and kw.get("dtype", np.float64) == np.float64:
            return self._normals(size)
        if self.batch == 1:
            return getattr(self.generators[0], method)(size=size, **kw)
        out = np.empty(size, dtype=kw.get("dtype", np.float64))
        for b, g in enumerate(self.generators):
            out[b] = getattr(g, method)(size=size[1:], **kw)
        return out

    def _normals(self, size: tuple) -> np.ndarray:
        """Standard normals ``size`` (batch first) served from per-copy read-ahead buffers.

        Copy ``b``'s numbers are generator ``b``'s ``standard_normal`` sequence in order, whatever the
        chunking (the draws of a ``numpy`` Generator do not depend on how a sequence is split into calls).
        The buffer is refilled in place; what is handed out is a copy.
        """
        need = int(np.prod(size[1:], dtype=np.int64))
        if self._pos + need > self._end:
            left = self._end - self._pos
            if self._buf.shape[1] < left + max(need, self.CHUNK):
                grown = np.empty((self.batch, left + max(need, self.CHUNK)))
                grown[:, :left] = self._buf[:, self._pos:self._end]
                self._buf = grown
            else:
                self._buf[:, :left] = self._buf[:, self._pos:self._end]
            for b, g in enumerate(self.generators):
                g.standard_normal(out=self._buf[b, left:])
            self._pos, self._end = 0, self._buf.shape[1]
        # always a fresh contiguous copy (np.array copies; reshape of that is a view of the copy); an
        # np.shares_memory test instead costs more than the draws themselves (an exact overlap problem)
        out = np.array(self._buf[:, self._pos:self._pos + need]).reshape(size)
        self._pos += need
        return out

    def standard_normal(self, size=None, dtype=np.float64):
        """``Generator.standard_normal`` with the leading axis split over the copies."""
        return self._split("standard_normal", size, dtype=dtype)

    def random(self, size=None, dtype=np.float64):
        """``Generator.random`` with the leading axis split over the copies."""
        return self._split("random", size, dtype=dtype)

    def state(self) -> list[dict]:
        """Bit-generator states of the copies (they run up to ``CHUNK`` normals ahead of the draws served)."""
        return [g.bit_generator.state for g in self.generators]


class ReplayGenerator:
    """Replays draws recorded slot by slot as the block draws of a whole-horizon evaluation.

    ``BatchStreams.record`` of a single-copy episode holds, per slot, the same sequence of draws (one per
    link, in the fixed order of :func:`reprolib.system.channels.sample_channels`), each of shape ``(1, *tail)``.
    A function that draws all N slots at once, with shapes ``(N, *tail)`` in the same link order (as
    :func:`reprolib.system.objective.evaluate_plan` does), receives exactly the fading the episode saw.

    Parameters
    ----------
    record : list of (method, array)
        ``BatchStreams.record`` of one episode of a ``batch = 1`` core.
    draws_per_slot : int
        Number of draws per slot (5 for ``sample_channels``).
    """

    def __init__(self, record: list, draws_per_slot: int):
        if len(record) % draws_per_slot:
            raise ValueError(f"the record holds {len(record)} draws: not a multiple of draws_per_slot = "
                             f"{draws_per_slot}")
        slots = [record[i:i + draws_per_slot] for i in range(0, len(record), draws_per_slot)]
        self._blocks = [(slots[0][j][0], np.concatenate([s[j][1] for s in slots], axis=0))
                        for j in range(draws_per_slot)]
        self._next = 0

    def _take(self, method: str, size) -> np.ndarray:
        if self._next >= len(self._blocks):
            raise RuntimeError("ReplayGenerator: more draws requested than were recorded")
        m, block = self._blocks[self._next]
        size = (size,) if isinstance(size, numbers.Integral) else tuple(size)
        if m != method or block.shape != size:
            raise ValueError(f"ReplayGenerator: draw {self._next} was {m}{block.shape}, requested {method}{size}")
        self._next += 1
        return block

    def standard_normal(self, size=None, dtype=np.float64):
        """The next recorded block of ``standard_normal`` draws."""
        return self._take("standard_normal", size)

    def random(self, size=None, dtype=np.float64):
        """The next recorded block of ``random`` draws."""
        return self._take("random", size)
