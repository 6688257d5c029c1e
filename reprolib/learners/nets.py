"""Agent-stacked network layers: U small networks applied with one batched matmul.

Every learnable tensor carries a leading *group* axis ``G`` (one group per agent, or ``G = 1`` for a
centralised network). A layer maps ``x[G, N, in] -> y[G, N, out]`` with ``torch.baddbmm``, so the U
agents' networks run in one kernel call instead of a Python loop over modules (measured by
``reprolib bench train``). Parameters of different groups never meet in a computation, so the gradient of
a sum of per-agent losses is, group by group, the gradient of that agent's own loss.

The recurrent trunks implement the communication schemes of Section IV-C:

* Eqs. (51) and (54) (DPPO): ``h[n] = LSTM(h[n-1], relu(W s))``;
* Eq. (52): ``h[n] = LSTM(h[n-1], concat(relu(W_s s_N), relu(W_pi pi[n-1]), relu(W_h h[n-1])))``;
* Eq. (53) (CPPO): ``V[n] = LSTM(concat({s_u, a_u}))`` (no relu, as printed).

Inputs named in ``TrunkSpec.parts`` are encoded separately and concatenated in the listed order.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import nn

__all__ = [
    "StackedLinear",
    "StackedLSTMCell",
    "TrunkSpec",
    "Trunk",
    "orthogonal_stacked_",
    "clip_grad_norm_per_group_",
]


def orthogonal_stacked_(weight: torch.Tensor, gain: float, generator: torch.Generator) -> torch.Tensor:
    """Orthogonal initialisation of each group's ``[in, out]`` matrix (CleanRL/MAPPO convention).

    One batched QR decomposition of a Gaussian ``[G, max(in, out), min(in, out)]`` tensor, with the
    signs fixed by ``diag(R)`` (Saxe et al.; the recipe of ``torch.nn.init.orthogonal_``).

    Parameters
    ----------
    weight : Tensor [G, in, out]
        Stacked weights, filled in place.
    gain : float
        Scale of the orthogonal matrix (sqrt(2) hidden, 0.01 policy head, 1 value head).
    generator : torch.Generator
        Source of randomness (the only one used).
    """
    G, n_in, n_out = weight.shape
    rows, cols = max(n_in, n_out), min(n_in, n_out)
    with torch.no_grad():
        a = torch.randn(G, rows, cols, generator=generator)
        q, r = torch.linalg.qr(a)
        q = q * torch.sign(torch.diagonal(r, dim1=-2, dim2=-1)).unsqueeze(-2)
        q = q if n_in >= n_out else q.transpose(-1, -2)
        weight.copy_(gain * q)
    return weight


class StackedLinear(nn.Module):
    """``G`` independent affine maps applied at once: ``y[g] = x[g] @ W[g] + b[g]``.

    Parameters
    ----------
    groups, in_features, out_features : int
        Number of stacked networks and the per-network layer shape.
    generator : torch.Generator
        Initialisation randomness.
    gain : float
        Orthogonal-init gain; bias starts at zero.
    """

    def __init__(self, groups: int, in_features: int, out_features: int, *, generator: torch.Generator,
                 gain: float = math.sqrt(2.0)):
        super().__init__()
        self.groups, self.in_features, self.out_features = groups, in_features, out_features
        self.weight = nn.Parameter(orthogonal_stacked_(torch.empty(groups, in_features, out_features), gain, generator))
        self.bias = nn.Parameter(torch.zeros(groups, 1, out_features))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Apply the map; ``x`` is ``[G, N, in]``, the result ``[G, N, out]``."""
        return torch.baddbmm(self.bias, x, self.weight)


class StackedLSTMCell(nn.Module):
    """``G`` independent LSTM cells (gate order i, f, g, o as ``torch.nn.LSTMCell``).

    The input and recurrent weights are one ``[G, in + H, 4H]`` tensor so that a step is a single
    batched matmul over ``concat(x, h)``.
    """

    def __init__(self, groups: int, in_features: int, hidden: int, *, generator: torch.Generator):
        super().__init__()
        self.groups, self.in_features, self.hidden = groups, in_features, hidden
        w = torch.empty(groups, in_features + hidden, 4 * hidden)
        # CleanRL's LSTM agents: orthogonal weights (gain 1), zero biases; init input and recurrent
        # blocks separately so each is orthogonal, as for nn.LSTMCell's two matrices.
        orthogonal_stacked_(w[:, :in_features], 1.0, generator)
        orthogonal_stacked_(w[:, in_features:], 1.0, generator)
        self.weight = nn.Parameter(w)
        self.bias = nn.Parameter(torch.zeros(groups, 1, 4 * hidden))

    def forward(self, x: torch.Tensor, h: torch.Tensor, c: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """One step: ``x[G,N,in]``, ``h, c[G,N,H]`` -> ``(h', c')``."""
        gates = torch.baddbmm(self.bias, torch.cat((x, h), dim=-1), self.weight)
        i, f, g, o = gates.chunk(4, dim=-1)
        c2 = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
        h2 = torch.sigmoid(o) * torch.tanh(c2)
        return h2, c2


@dataclass(frozen=True)
class TrunkSpec:
    """Structure of one recurrent (or feed-forward) trunk.

    Attributes
    ----------
    parts : tuple of (name, dim)
        Named inputs, encoded separately and concatenated in this order. The name ``"h"`` means the
        trunk's own previous hidden state (Eq. (52)); it is supplied by the trunk, not the caller.
    kind : {"lstm", "mlp"}
        ``lstm``: encoders then one LSTM cell (Section IV-C). ``mlp``: two tanh layers, no state
        (the CleanRL PPO network, used for the parity check).
    encoder : {"linear-relu", "raw-relu", "none"}
        How each part enters: ``relu(W x + b)`` (default reading of ``relu(s)``), a literal ``relu(x)``,
        or ``x`` unchanged (the CPPO critic of Eq. (53) has no relu).
    hidden : int
        Encoder width (per part) and LSTM hidden size.
    comm : bool
        Add a linear map of an incoming message to the LSTM input (original IC3Net).
    """

    parts: tuple[tuple[str, int], ...]
    kind: str = "lstm"
    encoder: str = "linear-relu"
    hidden: int = 64
    comm: bool = False

    def __post_init__(self):
        if self.kind not in ("lstm", "mlp"):
            raise ValueError(f"TrunkSpec.kind={self.kind!r}; allowed: 'lstm', 'mlp'")
        if self.encoder not in ("linear-relu", "raw-relu", "none"):
            raise ValueError(f"TrunkSpec.encoder={self.encoder!r}; allowed: 'linear-relu', 'raw-relu', 'none'")
        if self.hidden < 1:
            raise ValueError(f"TrunkSpec.hidden={self.hidden}; must be >= 1")
        if self.kind == "mlp" and (self.comm or any(n == "h" for n, _ in self.parts)):
            raise ValueError("TrunkSpec: an 'mlp' trunk has no hidden state to feed back or communicate")


class Trunk(nn.Module):
    """Stacked feature extractor ``(inputs, state) -> (feature, state')`` for ``G`` groups.

    ``inputs`` maps part names to ``[G, N, dim]`` tensors; ``state`` is ``(h, c)`` each ``[G, N, H]``
    (ignored and returned empty for ``mlp``). For ``comm`` trunks ``inputs["comm"]`` is ``[G, N, H]``.
    """

    def __init__(self, spec: TrunkSpec, groups: int, *, generator: torch.Generator):
        super().__init__()
        self.spec, self.groups = spec, groups
        H = spec.hidden
        if spec.kind == "mlp":
            d_in = sum(d for _, d in spec.parts)
            self.l1 = StackedLinear(groups, d_in, H, generator=generator)
            self.l2 = StackedLinear(groups, H, H, generator=generator)
            self.out_dim = H
            return
        self.enc = nn.ModuleDict()
        d_lstm = 0
        for name, dim in spec.parts:
            dim = H if name == "h" else dim
            if spec.encoder == "linear-relu":
                self.enc[name] = StackedLinear(groups, dim, H, generator=generator)
                d_lstm += H
            else:
                d_lstm += dim
        if spec.comm:
            self.comm_map = StackedLinear(groups, H, d_lstm, generator=generator, gain=1.0)
        self.cell = StackedLSTMCell(groups, d_lstm, H, generator=generator)
        self.out_dim = H

    def forward(self, inputs: dict[str, torch.Tensor], state: tuple[torch.Tensor, ...]):
        """Compute the feature ``[G, N, H]`` and the next recurrent state."""
        spec = self.spec
        if spec.kind == "mlp":
            x = torch.cat([inputs[n] for n, _ in spec.parts], dim=-1) if len(spec.parts) > 1 else inputs[spec.parts[0][0]]
            y = torch.tanh(self.l2(torch.tanh(self.l1(x))))
            return y, ()
        h, c = state
        pieces = []
        for name, _ in spec.parts:
            v = h if name == "h" else inputs[name]
            if spec.encoder == "linear-relu":
                v = torch.relu(self.enc[name](v))
            elif spec.encoder == "raw-relu":
                v = torch.relu(v)
            pieces.append(v)
        x = torch.cat(pieces, dim=-1) if len(pieces) > 1 else pieces[0]
        if spec.comm:
            x = x + self.comm_map(inputs["comm"])
        h2, c2 = self.cell(x, h, c)
        return h2, (h2, c2)

    def initial_state(self, n: int) -> tuple[torch.Tensor, ...]:
        """Zero state for ``n`` rows per group (empty tuple for ``mlp``)."""
        if self.spec.kind == "mlp":
            return ()
        z = torch.zeros(self.groups, n, self.spec.hidden)
        return (z, z.clone())


def clip_grad_norm_per_group_(params: list[nn.Parameter], max_norm: float) -> torch.Tensor:
    """Clip gradients so that each group's (agent's) joint norm over ``params`` is at most ``max_norm``.

    A global clip would couple agents: one agent's large gradient would shrink every other agent's
    step (as in MAPPO's per-agent clipping). All ``params`` must share the leading group axis.

    Returns
    -------
    Tensor [G]
        Per-group gradient norms before clipping.
    """
    grads = [p.grad for p in params if p.grad is not None]
    if not grads:
        return torch.zeros(0)
    flat = [g.reshape(g.shape[0], -1) for g in grads]
    sq = torch.stack([(f * f).sum(1) for f in flat]).sum(0)  # f * f: the bits of pow(2), faster on CPU
    norm = sq.sqrt()
    coef = torch.clamp(max_norm / (norm + 1e-6), max=1.0)
    if bool((coef < 1.0).any()):  # multiplying by 1.0 changes no bit: skip it when no group is clipped
        torch._foreach_mul_(grads, [coef.view(-1, *([1] * (g.dim() - 1))) for g in grads])
    return norm
