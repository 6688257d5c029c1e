"""All U agents' actors and critics as one stacked module (pi^{theta_u}, V^{phi_u}, Section IV-D).

Rows are agent-major: every tensor is ``[U, N, ...]`` (N = environment copies while acting, minibatch
rows while updating). Actor and critic have disjoint parameters (theta_u, phi_u), each with the trunk
of the method's communication scheme (``reprolib.learners.nets``).

Recurrence in minibatches: every stored transition carries the LSTM states (and ``pi[n-1]``) that
were current when it was generated. An update either re-runs one LSTM step from them with the current
weights (``PPOConfig.chunk_len = 1``), or runs chunks of consecutive steps from the state stored at
each chunk's first row and back-propagates through the chunk (truncated BPTT,
:meth:`ActorCritic.evaluate_sequence`; paper/errata/learner-recurrent-training.toml).
"""
from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import nn

from .config import MethodConfig
from .nets import StackedLinear, Trunk, TrunkSpec
from .ppo import categorical_logp_entropy, gaussian_logp_entropy

__all__ = ["Dims", "RunningMoments", "ActorCritic", "reset_rows", "CARRIED_KEYS"]

#: State fields a sequence forward carries from step to step, with their gradient: the agent's own
#: actor and critic LSTM states. The others are read from the stored rows at every step: ``pi[n-1]`` of
#: Eq. (52) (back-propagating through the previous policy output slowed learning on the toy tasks;
#: paper/errata/learner-recurrent-training.toml), messages of other agents, the previous joint action.
CARRIED_KEYS = ("ah", "ac", "ch", "cc")


@dataclass(frozen=True)
class Dims:
    """Sizes the networks need.

    Attributes
    ----------
    U : int
        Number of agents.
    x_dim : int
        Length of each agent's network input (its sliced observation, or the global state for CPPO).
    action_kind : {"box", "discrete"}
    act_dim : int
        Continuous action length (box) or 1 (discrete).
    num_actions : int
        Discrete choices (0 for box).
    """

    U: int
    x_dim: int
    action_kind: str
    act_dim: int
    num_actions: int = 0

    @property
    def act_feat_dim(self) -> int:
        """Length of an action as a network input (one-hot for discrete)."""
        return self.num_actions if self.action_kind == "discrete" else self.act_dim


class RunningMoments(nn.Module):
    """Per-group running mean and variance (Chan et al. parallel merge), stored as buffers.

    ``update(x)`` takes ``[G, N, D]``; ``normalise(x)`` returns ``clip((x - mean) / std, +-10)``.
    """

    def __init__(self, groups: int, dim: int, clip: float = 10.0):
        super().__init__()
        self.register_buffer("mean", torch.zeros(groups, 1, dim, dtype=torch.float64))
        self.register_buffer("var", torch.ones(groups, 1, dim, dtype=torch.float64))
        self.register_buffer("count", torch.zeros((), dtype=torch.float64))
        self.clip = clip
        self._cached = None  # (buffers and their versions, float32 mean, float32 std): see moments32

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        x = x.to(torch.float64)
        n = x.shape[1]
        if n == 0:
            return
        m = x.mean(1, keepdim=True)
        v = x.var(1, unbiased=False, keepdim=True)
        tot = self.count + n
        delta = m - self.mean
        self.mean += delta * n / tot
        self.var.copy_((self.var * self.count + v * n + delta ** 2 * self.count * n / tot) / tot)
        self.count.fill_(tot)

    def std(self) -> torch.Tensor:
        return torch.sqrt(self.var + 1e-8).to(torch.float32)

    def moments32(self) -> tuple[torch.Tensor, torch.Tensor]:
        """``(mean, std)`` in float32, recomputed only when a buffer changed (in place or replaced): the
        same values as converting them at every call, without two conversions and a sqrt per forward pass."""
        key = tuple((t, t._version) for t in (self.mean, self.var))
        c = self._cached
        if c is None or any(a is not b or va != vb for (a, va), (b, vb) in zip(c[0], key)):
            c = self._cached = (key, self.mean.to(torch.float32), self.std())
        return c[1], c[2]

    def normalise(self, x: torch.Tensor) -> torch.Tensor:
        if self.count.item() == 0:
            return x
        mean, std = self.moments32()
        return torch.clamp((x - mean) / std, -self.clip, self.clip)


class ActorCritic(nn.Module):
    """Stacked per-agent actor and critic for one method.

    Parameters
    ----------
    cfg : MethodConfig
        The method (communication scheme and network options).
    dims : Dims
        Input/action sizes.
    generator : torch.Generator
        Initialisation randomness.
    """

    def __init__(self, cfg: MethodConfig, dims: Dims, *, generator: torch.Generator):
        super().__init__()
        self.cfg, self.dims = cfg, dims
        U, H, net = dims.U, cfg.net.hidden, cfg.net
        self.central = cfg.critic == "central"
        self.pi_dim = dims.act_feat_dim
        parts = [("x", dims.x_dim)]
        if cfg.local_behaviours:
            parts += [("pi", self.pi_dim), ("h", H)]
        spec = TrunkSpec(tuple(parts), kind=net.trunk, encoder=net.encoder, hidden=H, comm=cfg.gate)
        self.actor = Trunk(spec, U, generator=generator)
        if dims.action_kind == "box":
            self.mu = StackedLinear(U, H, dims.act_dim, generator=generator, gain=0.01)
            self.log_std = nn.Parameter(torch.zeros(U, 1, dims.act_dim))
        else:
            self.mu = StackedLinear(U, H, dims.num_actions, generator=generator, gain=0.01)
            self.log_std = None
        self.gate_head = StackedLinear(U, H, 2, generator=generator, gain=0.01) if cfg.gate else None
        if self.central:
            self.critic_action = net.cppo_critic_action
            cparts = [("x", dims.x_dim)]
            if self.critic_action != "none":
                cparts.append(("ja", U * dims.act_feat_dim))
            # CPPO, Eq. (53): V = LSTM(concat({s_u, a_u})): no relu, one network for all agents.
            cspec = TrunkSpec(tuple(cparts), kind=net.trunk, encoder="none" if net.trunk == "lstm" else net.encoder,
                              hidden=H)
            self.critic = Trunk(cspec, 1, generator=generator)
            self.v = StackedLinear(1, H, U, generator=generator, gain=1.0)
        else:
            self.critic = Trunk(spec, U, generator=generator)
            self.v = StackedLinear(U, H, 1, generator=generator, gain=1.0)
        self.obs_rms = RunningMoments(U, dims.x_dim)
        self.rew_rms = RunningMoments(U, 1)
        self.hidden = H

    # -- parameter groups (per-agent ones have the leading U axis) --------------------------------
    def agent_parameters(self, part: str = "all") -> list[nn.Parameter]:
        """Parameters with a leading agent axis: ``"actor"`` (trunk, heads, log std), ``"critic"`` (the
        per-agent critic; none for CPPO) or ``"all"`` of them."""
        actor = list(self.actor.parameters()) + list(self.mu.parameters())
        actor += [self.log_std] if self.log_std is not None else []
        actor += list(self.gate_head.parameters()) if self.gate_head is not None else []
        critic = [] if self.central else list(self.critic.parameters()) + list(self.v.parameters())
        return {"actor": actor, "critic": critic, "all": actor + critic}[part]

    def shared_parameters(self) -> list[nn.Parameter]:
        """Parameters of the CPPO centralised critic (one network, clipped on its own)."""
        return list(self.critic.parameters()) + list(self.v.parameters()) if self.central else []

    # -- state -------------------------------------------------------------------------------------
    def initial_state(self, n: int) -> dict[str, torch.Tensor]:
        """Zero recurrent state for ``n`` rows per agent (actor, critic, pi[n-1], gate, message)."""
        U, H = self.dims.U, self.hidden
        z = lambda *s: torch.zeros(*s)  # noqa: E731
        st = {"pi": z(U, n, self.pi_dim)}
        if self.cfg.net.trunk == "lstm":
            st.update(ah=z(U, n, H), ac=z(U, n, H), ch=z(U, n, H), cc=z(U, n, H))
        if self.cfg.gate:
            st.update(gate=z(U, n), comm=z(U, n, H))
        if self.central and self.critic_action == "previous":
            st["ja"] = z(U, n, U * self.dims.act_feat_dim)
        return st

    def action_features(self, action: torch.Tensor) -> torch.Tensor:
        """Action as a network input: clipped to [-1, 1] (box) or one-hot (discrete)."""
        if self.dims.action_kind == "discrete":
            return torch.nn.functional.one_hot(action.long(), self.dims.num_actions).to(torch.float32)
        return torch.clamp(action, -1.0, 1.0)

    def joint_action(self, action: torch.Tensor) -> torch.Tensor:
        """``[U, N, ...]`` actions -> the joint action feature ``[U, N, U * act_feat]`` (same on every row)."""
        f = self.action_features(action)  # [U, N, F]
        U, N, F = f.shape
        return f.permute(1, 0, 2).reshape(1, N, U * F).expand(U, N, U * F)

    # -- forward -----------------------------------------------------------------------------------
    def _actor(self, x, st):
        inputs = {"x": x}
        if self.cfg.local_behaviours:
            inputs["pi"] = st["pi"]
        if self.cfg.gate:
            inputs["comm"] = st["comm"]
        state = (st["ah"], st["ac"]) if self.cfg.net.trunk == "lstm" else ()
        return self.actor(inputs, state)

    def _critic(self, x, st, ja_current=None):
        state = (st["ch"], st["cc"]) if self.cfg.net.trunk == "lstm" else ()
        if not self.central:
            inputs = {"x": x}
            if self.cfg.local_behaviours:
                inputs["pi"] = st["pi"]
            if self.cfg.gate:
                inputs["comm"] = st["comm"]
            feat, new = self.critic(inputs, state)
            return self.v(feat).squeeze(-1), new
        U, N, _ = x.shape
        flat = lambda t: t.reshape(1, U * N, t.shape[-1])  # noqa: E731
        inputs = {"x": flat(x)}
        if self.critic_action == "previous":
            inputs["ja"] = flat(st["ja"])
        elif self.critic_action == "current":
            inputs["ja"] = flat(ja_current)
        feat, new = self.critic(inputs, tuple(flat(s) for s in state))
        v_all = self.v(feat).reshape(U, N, U)
        idx = torch.arange(U)
        value = v_all[idx, :, idx]  # agent u's row reads head u
        new = tuple(s.reshape(U, N, -1) for s in new)
        return value, new

    def forward(self, x: torch.Tensor, st: dict[str, torch.Tensor], *, action=None, gate=None,
                generator: torch.Generator | None = None, deterministic: bool = False,
                detach_state: bool = True) -> dict:
        """Evaluate (``action`` given) or act (sample with ``generator``, or the mode if ``deterministic``).

        Parameters
        ----------
        x : Tensor [U, N, x_dim]
            Raw network input (normalised here with the running statistics).
        st : dict
            Recurrent state and previous-step features (``initial_state`` layout).
        detach_state : bool
            False: the returned state keeps its graph in the :data:`CARRIED_KEYS` fields (for
            back-propagation through time); True: all of it is detached.

        Returns
        -------
        dict with ``action`` [U, N, A] (float) or [U, N] (long), ``logp``, ``entropy``, ``value`` [U, N],
        ``pi`` (the distribution features for Eq. (52)), ``gate`` and the next ``state``.
        """
        xn = self.obs_rms.normalise(x) if self.cfg.net.obs_norm else x
        feat, ast = self._actor(xn, st)
        out = {}
        if self.dims.action_kind == "box":
            mean = self.mu(feat)
            log_std = self.log_std.expand_as(mean)
            if action is None:
                if deterministic:
                    action = mean.detach()
                else:
                    noise = torch.randn(mean.shape, generator=generator)
                    action = (mean + noise * log_std.exp()).detach()
            logp, ent = gaussian_logp_entropy(action, mean, log_std)
            pi_feat = mean
        else:
            logits = self.mu(feat)
            if action is None:
                if deterministic:
                    action = logits.argmax(-1)
                else:
                    p = torch.softmax(logits.detach(), -1).reshape(-1, logits.shape[-1])
                    action = torch.multinomial(p, 1, generator=generator).reshape(logits.shape[:-1])
            logp, ent = categorical_logp_entropy(action, logits)
            pi_feat = torch.softmax(logits, -1)
        if self.gate_head is not None:
            glog = self.gate_head(feat)
            if gate is None:
                if deterministic:
                    gate = glog.argmax(-1)
                else:
                    p = torch.softmax(glog.detach(), -1).reshape(-1, 2)
                    gate = torch.multinomial(p, 1, generator=generator).reshape(glog.shape[:-1])
            glp, gent = categorical_logp_entropy(gate, glog)
            logp, ent = logp + glp, ent + gent
            out["gate"] = gate
        ja_cur = self.joint_action(action) if self.central and self.critic_action == "current" else None
        value, cst = self._critic(xn, st, ja_cur)
        out.update(action=action, logp=logp, entropy=ent, value=value, pi=pi_feat)
        keep = (lambda t: t.detach()) if detach_state else (lambda t: t)  # noqa: E731
        new = {"pi": keep(pi_feat)}
        if self.cfg.net.trunk == "lstm":
            new.update(ah=keep(ast[0]), ac=keep(ast[1]), ch=keep(cst[0]), cc=keep(cst[1]))
        if self.cfg.gate:
            g = gate.to(torch.float32)
            h = ast[0].detach()
            U = h.shape[0]
            talk = (g.unsqueeze(-1) * h)  # [U, N, H]; a message is sent at the next step
            new["gate"] = g
            new["comm"] = (talk.sum(0, keepdim=True) - talk) / max(U - 1, 1)
        if self.central and self.critic_action == "previous":
            new["ja"] = self.joint_action(action)
        out["state"] = new
        return out

    def evaluate_sequence(self, x: torch.Tensor, stored: dict[str, torch.Tensor], action: torch.Tensor,
                          reset: torch.Tensor, gate: torch.Tensor | None = None) -> dict:
        """Re-evaluate chunks of consecutive steps with back-propagation through time.

        Step 0 of every chunk starts from the state stored with its first row; step ``l > 0`` carries
        the :data:`CARRIED_KEYS` state (with its graph) from step ``l - 1``, except where ``reset`` is
        set (an episode began: the stored, zeroed state is used, as during collection). The other
        state fields come from the stored rows at every step.

        Parameters
        ----------
        x : Tensor [U, n, L, x_dim]
            Raw inputs of ``n`` chunks of ``L`` steps per agent.
        stored : dict of Tensor [U, n, L, ...]
            State fields stored with every row.
        action : Tensor [U, n, L, ...]
            Actions taken (and ``gate`` actions, if the method has a gate).
        reset : Tensor [n, L] or [U, n, L], bool
            Where the stored state replaces the carried one (ignored at ``l = 0``).

        Returns
        -------
        dict with ``logp``, ``entropy``, ``value`` : Tensor [U, n, L]
        """
        L = x.shape[2]
        reset = reset.expand(x.shape[:3]) if reset.dim() == 3 else reset.unsqueeze(0).expand(x.shape[:3])
        carried: dict[str, torch.Tensor] = {}
        outs = []
        for t in range(L):
            st = {k: v[:, :, t] for k, v in stored.items()}
            if t > 0:
                r = reset[:, :, t]
                for k, v in carried.items():
                    st[k] = torch.where(r.view(*r.shape, *([1] * (v.dim() - 2))), st[k], v)
            out = self(x[:, :, t], st, action=action[:, :, t], gate=None if gate is None else gate[:, :, t],
                       detach_state=False)
            carried = {k: out["state"][k] for k in CARRIED_KEYS if k in out["state"] and k in stored}
            outs.append(out)
        return {k: torch.stack([o[k] for o in outs], dim=2) for k in ("logp", "entropy", "value")}

    @torch.no_grad()
    def value_only(self, x: torch.Tensor, st: dict[str, torch.Tensor]) -> torch.Tensor:
        """``V(s)`` for bootstrapping from state ``st`` (the critic step that would follow)."""
        xn = self.obs_rms.normalise(x) if self.cfg.net.obs_norm else x
        ja = None
        if self.central and self.critic_action == "current":
            ja = torch.zeros_like(st.get("ja", torch.zeros(x.shape[0], x.shape[1], self.dims.U * self.dims.act_feat_dim)))
        return self._critic(xn, st, ja)[0]


def reset_rows(st: dict[str, torch.Tensor], done: torch.Tensor) -> dict[str, torch.Tensor]:
    """Zero the recurrent state of the rows whose episode ended (``done`` bool [N])."""
    if not bool(done.any()):
        return st
    keep = (~done).to(torch.float32)
    return {k: v * keep.view(1, -1, *([1] * (v.dim() - 2))) for k, v in st.items()}

