"""State of one training run: environment, networks, local models, buffers, optimisers, random streams.

:class:`Learner` holds what Algorithm 1 reads and writes; the algorithm itself (one iteration, steps I-IV)
is :mod:`reprolib.learners.algorithm`, and the run loop with its records and checkpoints is
:mod:`reprolib.learners.train`. Every random stream derives from the run seed (:data:`STREAMS`).
"""
from __future__ import annotations

import pickle

import numpy as np
import torch

from .agent import ActorCritic, Dims
from .buffers import FifoBuffer
from .config import MethodConfig
from .model import LocalModel

__all__ = ["Learner", "STREAMS", "seed_int", "make_adam"]

#: D^E fields only the PPO update reads (rows of older iterations are never read for them again).
UPDATE_ONLY_FIELDS = ("logp", "value", "adv", "ret", "done", "g", "t")
#: Buffer fields a centralised learner (CPPO) holds identically for every agent (``FifoBuffer(shared=...)``).
CENTRAL_SHARED_FIELDS = ("x", "x_next", "ja")

#: Independent random streams of a run (all derived from its seed).
STREAMS = {"init": 1, "model_init": 2, "act": 3, "model": 4, "rollout": 5, "ppo": 6}


def seed_int(*parts: int) -> int:
    """A 31-bit seed derived from ``parts`` (``numpy.random.SeedSequence``)."""
    return int(np.random.SeedSequence([int(p) for p in parts]).generate_state(1)[0] & 0x7FFFFFFF)


def _generator(seed: int, stream: int) -> torch.Generator:
    g = torch.Generator()
    g.manual_seed(seed_int(seed, stream))
    return g


#: CPU ``fused=True`` Adam exists from torch 2.4 on; the pin's lower bound is 2.3 (same update rule either way).
FUSED_ADAM = tuple(int(p) for p in torch.__version__.split("+")[0].split(".")[:2]) >= (2, 4)


def make_adam(params, lr: float, eps: float) -> torch.optim.Adam:
    """Adam, fused on CPU where this torch supports it (``FUSED_ADAM``)."""
    return torch.optim.Adam(params, lr=lr, eps=eps, **({"fused": True} if FUSED_ADAM else {}))


class Learner:
    """State of one training run (what Algorithm 1 operates on).

    Parameters
    ----------
    cfg : MethodConfig
    core : vector core
        Training environment (``batch`` copies).
    seed : int
        Run seed; every random stream is derived from it.
    steps : int
        Steps per iteration and copy.
    total_iterations : int
        For learning-rate annealing.
    """

    def __init__(self, cfg: MethodConfig, core, *, seed: int, steps: int, total_iterations: int):
        self.cfg, self.core, self.seed, self.steps, self.total = cfg, core, seed, steps, total_iterations
        U = core.num_agents
        self.U = U
        self.kappa = self._resolve_kappa()
        x_dim = self._x_dim()
        self.dims = Dims(U, x_dim, core.action_kind, core.act_dim if core.action_kind == "box" else 1,
                         getattr(core, "num_actions", 0) if core.action_kind == "discrete" else 0)
        self.gens = {k: _generator(seed, s) for k, s in STREAMS.items()}
        self.ac = ActorCritic(cfg, self.dims, generator=self.gens["init"])
        p = cfg.ppo
        self.opt = make_adam(self.ac.parameters(), p.lr, p.adam_eps)
        self.model = None
        if cfg.model_based:
            central = cfg.critic == "central"
            self.model = LocalModel(1 if central else U, x_dim,
                                    U * self.dims.act_feat_dim if central else self.dims.act_feat_dim,
                                    U if central else 1, cfg.model, generator=self.gens["model_init"])
            self.model_opt = make_adam(self.model.parameters(), cfg.model.lr, p.adam_eps)
        # CPPO's agents all read the global state and the joint action: one stored copy per row
        shared = CENTRAL_SHARED_FIELDS if cfg.critic == "central" else ()
        self.DE = FifoBuffer(cfg.model.capacity, U, shared=shared)
        self.DM = FifoBuffer(cfg.rollout.capacity, U, shared=shared)
        self.iteration = 0
        self.fresh_reset = core.horizon is not None
        # whole episodes per iteration (fixed horizon, steps = N): B; otherwise iterations are counted
        self.episodes_per_iteration = core.batch if self.fresh_reset and steps == core.horizon else 1
        self._obs = None
        self._st = None
        self._slot = None
        self._ret = None
        self.completed_returns: list[float] = []  # every finished episode's return (not checkpointed)
        self.env_seconds = 0.0  # wall time spent inside core.step (for the benchmark; not checkpointed)

    def run_iteration(self) -> tuple[dict, list[dict]]:
        """One iteration of Algorithm 1 (:func:`reprolib.learners.algorithm.run_iteration`)."""
        from .algorithm import run_iteration

        return run_iteration(self)

    # -- inputs --------------------------------------------------------------------------------------
    def _resolve_kappa(self) -> int:
        core, cfg = self.core, self.cfg
        if cfg.actor_input != "neighbourhood":
            return 0
        k = core.kappa if cfg.kappa is None else cfg.kappa
        if k > core.kappa:
            raise ValueError(f"MethodConfig.kappa={k} but the environment provides {core.kappa} neighbour "
                             "blocks; build the environment with a larger kappa")
        return k

    def _x_dim(self) -> int:
        core = self.core
        if self.cfg.actor_input == "global":
            return int(core.state_dim)
        if self.kappa == 0:
            return int(core.local_obs_dim)
        block = (core.obs_dim - core.local_obs_dim) // core.kappa
        return int(core.local_obs_dim + self.kappa * block)

    def make_x(self, obs: np.ndarray, state: np.ndarray | None = None, core=None) -> torch.Tensor:
        """Network input ``[U, B, x_dim]`` from observations ``[B, U, obs_dim]`` (or the global state of ``core``).

        Always a copy: with ``U = 1`` the transpose is a view, and the caller writes final observations
        into the result (an alias would overwrite the next episode's first observation).
        """
        if self.cfg.actor_input == "global":
            s = (core or self.core).global_state() if state is None else state
            return torch.tensor(np.asarray(s, np.float32)).unsqueeze(0).expand(self.U, -1, -1).contiguous()
        return torch.tensor(np.asarray(obs, np.float32)[..., : self.dims.x_dim].transpose(1, 0, 2))

    def env_action(self, a: torch.Tensor) -> np.ndarray:
        """Network actions ``[U, B, ...]`` -> the core's ``[B, U, ...]`` (box actions clipped to [-1, 1])."""
        if self.dims.action_kind == "discrete":
            return a.T.numpy().astype(np.int64)
        return np.clip(a.permute(1, 0, 2).numpy(), -1.0, 1.0).astype(np.float32)

    def reward_scale(self) -> torch.Tensor:
        """Per-agent reward divisor ``[U, 1]``: the running root-mean-square of the real rewards.

        RMS rather than standard deviation, so that a constant reward (CartPole's +1) is not blown up.
        """
        rm = self.ac.rew_rms
        if not self.cfg.net.reward_norm or rm.count.item() == 0:
            return torch.ones(self.U, 1)
        rms = torch.sqrt(rm.var + rm.mean ** 2).to(torch.float32).reshape(self.U, 1)
        return torch.clamp(rms, min=1e-8)

    def episode_index(self, iteration: int | None = None) -> int:
        """Index of the last training episode collected by ``iteration`` (default: the current one).

        With ``B`` whole episodes per iteration, iteration ``i`` collects episodes ``iB .. iB + B - 1``
        and the records carry the last one; otherwise episode = iteration.
        """
        i = self.iteration if iteration is None else iteration
        return (i + 1) * self.episodes_per_iteration - 1

    # -- evaluation ---------------------------------------------------------------------------------------------
    @torch.no_grad()
    def evaluate(self, core, seed: int, max_steps: int = 10_000) -> list[dict]:
        """One deterministic (mode-action) episode on ``core`` (batch 1); per-slot, per-agent rows."""
        obs = core.reset(seed=seed)
        st = self.ac.initial_state(1)
        out_rows = []
        for n in range(core.horizon or max_steps):
            x = self.make_x(obs, core=core)
            out = self.ac(x, st, deterministic=True)
            obs, r, done, info = core.step(self.env_action(out["action"]))
            for u in range(self.U):
                row = {"slot": n, "agent": u, "reward": float(np.asarray(r)[0, u])}
                for k, v in info.items():
                    if k in ("final_obs", "final_state", "terminated"):
                        continue
                    a = np.asarray(v)
                    if a.dtype.kind not in "fiub":
                        continue
                    if a.ndim == 2 and a.shape[1] == self.U:
                        row[k] = float(a[0, u])
                    elif a.ndim == 3 and a.shape[1] == self.U and a.shape[2] <= 3:
                        for j, c in enumerate("xyz"[: a.shape[2]]):
                            row[f"{k}_{c}"] = float(a[0, u, j])
                    elif a.ndim == 1:
                        row[k] = float(a[0])
                out_rows.append(row)
            st = out["state"]
            if bool(np.asarray(done)[0]):
                break
        return out_rows

    # -- checkpoint -------------------------------------------------------------------------------------------
    def state_dict(self) -> dict:
        # what the next iterations read: D^E rows of old iterations only for the model fit and branch anchors
        lo = self.iteration - self.cfg.ppo.recent_iterations + 1
        sd = {"iteration": self.iteration, "ac": self.ac.state_dict(), "opt": self.opt.state_dict(),
              "DE": self.DE.state_dict(UPDATE_ONLY_FIELDS, lo, successor=("x_next", "x")), "DM": self.DM.state_dict(),
              "gens": {k: g.get_state() for k, g in self.gens.items()},
              "carry": None}
        if self.model is not None:
            sd["model"], sd["model_opt"] = self.model.state_dict(), self.model_opt.state_dict()
        if not self.fresh_reset and self._obs is not None:
            # open-ended envs carry state across iterations: keep the core and the agents' state
            sd["carry"] = {"core": pickle.dumps(self.core), "obs": self._obs, "st": self._st,
                           "slot": self._slot, "ret": self._ret}
        return sd

    def load_state_dict(self, sd: dict) -> None:
        self.iteration = sd["iteration"]
        self.ac.load_state_dict(sd["ac"])
        self.opt.load_state_dict(sd["opt"])
        self.DE.load_state_dict(sd["DE"])
        self.DM.load_state_dict(sd["DM"])
        for k, s in sd["gens"].items():
            self.gens[k].set_state(s)
        if self.model is not None:
            self.model.load_state_dict(sd["model"])
            self.model_opt.load_state_dict(sd["model_opt"])
        if sd["carry"] is not None:
            c = sd["carry"]
            self.core = pickle.loads(c["core"])
            self._obs, self._st, self._slot, self._ret = c["obs"], c["st"], c["slot"], c["ret"]
