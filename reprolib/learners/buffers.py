"""FIFO replay buffers D^E_u and D^M_u for all agents at once (Section IV-D, Algorithm 1).

One ring buffer holds every agent's rows as ``[U, capacity, ...]`` tensors: all agents push a row at
the same time (one environment step, or one model step of a branch), so a single write index serves
them all, while sampling draws independent indices per agent (or one shared index, for joint tuples). Capacity counts rows *per agent*
(Section V: ``|D^E| = |D^M| = 1e5``). Storage grows by doubling up to the capacity, so small runs
stay small. Each row records the training iteration that produced it, so that the PPO update can
read only the freshest rows (``PPOConfig.recent_iterations``).

Fields that are the same for every agent by construction (CPPO's global state and joint action) can be
declared ``shared``: they are stored once per row, ``[1, capacity, ...]``, and read back per agent with the
same values, shape and layout as if every agent had its own copy (at the paper profile this is the difference
between 17 and under 5 GB for a ``cppo-mb`` run on the coupled preset; paper/results/README.md).
"""
from __future__ import annotations

import torch

__all__ = ["FifoBuffer"]


class FifoBuffer:
    """First-in-first-out buffer of agent-major rows.

    Parameters
    ----------
    capacity : int
        Maximum rows per agent; older rows are overwritten first.
    num_agents : int
        ``U``.
    shared : iterable of str
        Fields equal for all agents on every row (checked at each push): stored once per row.
    """

    def __init__(self, capacity: int, num_agents: int, shared=()):
        if capacity < 1:
            raise ValueError(f"capacity={capacity}; must be >= 1")
        self.capacity, self.U = int(capacity), int(num_agents)
        self.shared = frozenset(shared)
        self.data: dict[str, torch.Tensor] = {}
        self.iteration = torch.zeros(0, dtype=torch.int64)
        self.size = 0      # valid rows
        self.head = 0      # next write position
        self._alloc = 0    # allocated rows

    def __len__(self) -> int:
        return self.size

    def _grow(self, need: int) -> None:
        new = min(self.capacity, max(need, 2 * self._alloc, 256))
        if new <= self._alloc:
            return
        for k, v in self.data.items():
            t = torch.zeros((v.shape[0], new) + tuple(v.shape[2:]), dtype=v.dtype)
            t[:, : self._alloc] = v
            self.data[k] = t
        it = torch.full((new,), -1, dtype=torch.int64)
        it[: self._alloc] = self.iteration
        self.iteration, self._alloc = it, new

    def push(self, rows: dict[str, torch.Tensor], iteration: int) -> None:
        """Append ``rows`` (each ``[U, n, ...]``); the first push fixes the set of fields."""
        n = next(iter(rows.values())).shape[1]
        if not self.data:
            self.data = {k: torch.zeros((self._lead(k), 0) + tuple(v.shape[2:]), dtype=v.dtype) for k, v in rows.items()}
        if set(rows) != set(self.data):
            raise KeyError(f"push fields {sorted(rows)} differ from buffer fields {sorted(self.data)}")
        for k in self.shared.intersection(rows):
            v = rows[k]
            if not torch.equal(v, v[:1].expand_as(v)):
                raise ValueError(f"field {k!r} is declared shared (the same for every agent) but the pushed rows "
                                 "differ between agents")
            rows = {**rows, k: v[:1]}
        if n > self.capacity:  # only the newest `capacity` rows can survive
            rows = {k: v[:, -self.capacity:] for k, v in rows.items()}
            n = self.capacity
        if self._alloc < self.capacity and self.size + n > self._alloc:
            self._grow(self.size + n)
        pos = (self.head + torch.arange(n)) % self._alloc if self._alloc == self.capacity else self.size + torch.arange(n)
        for k, v in rows.items():
            self.data[k][:, pos] = v.to(self.data[k].dtype)
        self.iteration[pos] = int(iteration)
        self.size = min(self.size + n, self.capacity)
        self.head = int(pos[-1] + 1) % self.capacity if self._alloc == self.capacity else self.size % self.capacity

    def positions(self, min_iteration: int | None = None) -> torch.Tensor:
        """Storage positions of valid rows (optionally only those from ``iteration >= min_iteration``)."""
        pos = torch.arange(self.size)
        if min_iteration is not None:
            pos = pos[self.iteration[: self.size] >= min_iteration]
        return pos

    def gather(self, idx: torch.Tensor, fields=None) -> dict[str, torch.Tensor]:
        """Rows at storage positions ``idx`` (``[n]`` shared, or ``[U, n]`` per agent)."""
        keys = self.data.keys() if fields is None else fields
        if idx.dim() == 1:
            return {k: self._per_agent(self.data[k].index_select(1, idx)) for k in keys}
        # per-agent rows: one index_select on the flattened [U * alloc] row axis (several times faster
        # than advanced indexing data[arange(U)[:, None], idx] on CPU; same values)
        U, n = idx.shape
        flat = (idx + self._alloc * torch.arange(U).unsqueeze(1)).reshape(-1)
        out = {}
        for k in keys:
            v = self.data[k]
            if v.shape[0] == 1 and U > 1:  # shared: every agent's index into the one copy
                out[k] = v[0].index_select(0, idx.reshape(-1)).reshape(U, n, *v.shape[2:])
            else:
                out[k] = v.reshape(U * v.shape[1], *v.shape[2:]).index_select(0, flat).reshape(U, n, *v.shape[2:])
        return out

    def _lead(self, field: str) -> int:
        """Leading (agent) size of ``field``'s storage: 1 for a shared field."""
        return 1 if field in self.shared else self.U

    def _per_agent(self, t: torch.Tensor) -> torch.Tensor:
        """A gathered ``[1, n, ...]`` shared field as the contiguous ``[U, n, ...]`` an unshared one would be."""
        return t.expand(self.U, *t.shape[1:]).contiguous() if t.shape[0] != self.U else t

    def sample(self, n: int, generator: torch.Generator, fields=None, shared: bool = False) -> dict[str, torch.Tensor]:
        """``n`` rows per agent drawn uniformly with replacement.

        ``shared=False``: independently per agent. ``shared=True``: one index per draw for all agents, so
        that row ``i`` of every agent is the same environment step (needed wherever the agents' rows are
        joined into one tuple, e.g. CPPO's centralised model).
        """
        if self.size == 0:
            raise ValueError("cannot sample from an empty buffer")
        idx = torch.randint(0, self.size, (n,) if shared else (self.U, n), generator=generator)
        return self.gather(idx, fields)

    def chunks(self, min_iteration: int, length: int, step_field: str = "t") -> tuple[torch.Tensor, torch.Tensor]:
        """Chunks of up to ``length`` consecutive steps among the rows of iterations ``>= min_iteration``.

        A *segment* is a run of rows pushed one after another whose ``step_field`` (the step index within
        a collected trajectory, or within a branch; equal for all agents) counts up by one within one
        iteration. Segments are cut where the step index is a multiple of ``length``, so every chunk
        holds at most ``length`` steps; shorter chunks are padded.

        Returns
        -------
        (idx, mask) : Tensor [n, length] each
            Storage positions of the chunks' rows (the padding repeats the chunk's first row) and 1 on
            real rows, 0 on padding.
        """
        pos = self.chronological()
        pos = pos[self.iteration[pos] >= min_iteration]
        if len(pos) == 0:
            return torch.zeros(0, length, dtype=torch.int64), torch.zeros(0, length)
        t = self.data[step_field][0, pos].round().long()
        it = self.iteration[pos]
        start = torch.ones(len(pos), dtype=torch.bool)
        start[1:] = (t[1:] % length == 0) | (t[1:] != t[:-1] + 1) | (it[1:] != it[:-1])
        first = torch.nonzero(start).flatten()
        chunk = torch.cumsum(start.long(), 0) - 1
        offset = torch.arange(len(pos)) - first[chunk]
        idx = pos[first].unsqueeze(1).repeat(1, length)
        idx[chunk, offset] = pos
        mask = torch.zeros(len(first), length)
        mask[chunk, offset] = 1.0
        return idx, mask

    def chronological(self) -> torch.Tensor:
        """Storage positions of the valid rows, oldest first."""
        if self.size < self.capacity or self._alloc < self.capacity:
            return torch.arange(self.size)
        return (self.head + torch.arange(self.size)) % self.capacity

    def keep_from(self, min_iteration: int) -> None:
        """Drop every row from an iteration before ``min_iteration``; the rest keep their order, oldest first."""
        pos = self.chronological()
        keep = pos[self.iteration[pos] >= min_iteration]
        if len(keep) == self.size:
            return
        n = len(keep)
        for k, v in self.data.items():
            v[:, :n] = v[:, keep].clone()
        it = self.iteration[keep].clone()
        self.iteration[:n] = it
        self.iteration[n:] = -1
        self.size, self.head = n, n % self.capacity

    def state_dict(self, recent_fields=(), min_iteration: int | None = None, successor: tuple[str, str] | None = None) -> dict:
        """The valid rows only (not the allocation), with fields that can be regenerated left out.

        Parameters
        ----------
        recent_fields : iterable of str
            Fields stored only for rows from iterations ``>= min_iteration`` (the only ones anything
            reads again); the others load as zeros.
        successor : (str, str) or None
            ``(next_field, field)``, e.g. ``("x_next", "x")``: ``next_field`` of a row is stored only where
            it differs from ``field`` of the row after it (episode ends); the rest is rebuilt on load.
        """
        n = self.size
        data, sparse = {}, {}
        recent = set(recent_fields)
        pos_recent = self.positions(min_iteration) if recent else None
        for k, v in self.data.items():
            if k in recent:
                sparse[k] = (pos_recent, v[:, pos_recent].clone())
            elif successor is not None and k == successor[0]:
                nxt = (torch.arange(n) + 1) % max(n, 1)
                same = (v[:, :n] == self.data[successor[1]][:, nxt]).flatten(2).all(-1).all(0)
                if n:
                    same[(self.head - 1) % n if n == self.capacity else n - 1] = False  # newest row: no successor
                pos = torch.nonzero(~same).flatten()
                sparse[k] = (pos, v[:, pos].clone())
            else:
                data[k] = v[:, :n].clone()
        return {"capacity": self.capacity, "U": self.U, "size": n, "head": self.head, "alloc": self._alloc,
                "shared": sorted(self.shared),
                "iteration": self.iteration[:n].clone(), "data": data, "sparse": sparse,
                "shapes": {k: (tuple(v.shape[2:]), v.dtype) for k, v in self.data.items()},
                "successor": successor}

    def load_state_dict(self, sd: dict) -> None:
        self.capacity, self.U, self.size, self.head, self._alloc = (sd["capacity"], sd["U"], sd["size"],
                                                                     sd["head"], sd["alloc"])
        n, A = self.size, self._alloc
        self.iteration = torch.full((A,), -1, dtype=torch.int64)
        self.iteration[:n] = sd["iteration"]
        self.data = {}
        for k, (shape, dtype) in sd["shapes"].items():
            lead = self._lead(k)  # a checkpoint written before the field was shared holds U equal copies
            t = torch.zeros((lead, A) + tuple(shape), dtype=dtype)
            if k in sd["data"]:
                t[:, :n] = sd["data"][k][:lead]
            self.data[k] = t
        succ = sd.get("successor")
        if succ is not None and succ[0] in self.data and n:
            self.data[succ[0]][:, :n] = self.data[succ[1]][:, (torch.arange(n) + 1) % n]
        for k, (pos, vals) in sd["sparse"].items():
            self.data[k][:, pos] = vals[: self.data[k].shape[0]]
