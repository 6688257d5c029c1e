"""Small synthetic test environments: a multi-agent swarm (:class:`SwarmEnv`) and a memory task (:class:`CueMemoryEnv`).

:class:`SwarmEnv` is a tiny PettingZoo ``ParallelEnv`` with neighbour structure.

Used by the learner tests and notebook 06 as a fast stand-in with the same observation layout as the
UAV env: each agent's observation is its local block followed by ``kappa`` neighbour blocks, nearest
first. Agents move point masses in the unit square towards private targets and are penalised for
crowding each other, so neighbour information matters.

Dynamics (per agent, one step): ``v' = m v + (1 - m) a``, ``p' = clip(p + dt v', -1, 1)`` (defaults
``m = 0.8``, ``dt = 0.1``) with
``a`` in ``[-1, 1]^2``; reward ``r_u = -|p_u - g_u| - c sum_{v != u} max(0, rho - |p_u - p_v|)``.
Local block: ``(p, v, g - p)`` (6 numbers); neighbour block: ``(p_v - p_u, v_v)`` (4 numbers).
"""
from __future__ import annotations

import gymnasium
import numpy as np
from gymnasium import spaces
from pettingzoo.utils.env import ParallelEnv

__all__ = ["SwarmEnv", "CueMemoryEnv"]


class SwarmEnv(ParallelEnv):
    """Point-mass swarm with private targets and a crowding penalty.

    Parameters
    ----------
    num_agents : int
        ``U``.
    kappa : int
        Neighbour blocks in each observation (``<= U - 1``).
    horizon : int
        Episode length (all agents truncate together).
    crowd : float
        Crowding penalty weight ``c``.
    discrete : bool
        Use ``Discrete(5)`` actions (stay, +-x, +-y) instead of ``Box(-1, 1, (2,))``.
    inertia, dt : float
        Velocity memory ``m`` and position step ``dt``.
    """

    metadata = {"name": "swarm_v0", "render_modes": []}
    local_obs_dim = 6

    def __init__(self, num_agents: int = 4, kappa: int = 1, horizon: int = 25, crowd: float = 1.0,
                 rho: float = 0.3, discrete: bool = False, inertia: float = 0.8, dt: float = 0.1):
        if not 0 <= kappa <= num_agents - 1:
            raise ValueError(f"kappa={kappa}; allowed 0..{num_agents - 1}")
        self.possible_agents = [f"agent_{i}" for i in range(num_agents)]
        self.agents = []
        self.U, self.kappa, self.horizon, self.crowd, self.rho, self.discrete = (
            num_agents, kappa, horizon, crowd, rho, discrete)
        self.inertia, self.dt = inertia, dt
        dim = self.local_obs_dim + 4 * kappa
        self._obs_space = spaces.Box(-np.inf, np.inf, (dim,), np.float32)
        self._act_space = spaces.Discrete(5) if discrete else spaces.Box(-1.0, 1.0, (2,), np.float32)
        self._rng = np.random.default_rng(0)
        self.p = self.v = self.g = None
        self.t = 0

    def observation_space(self, agent):
        return self._obs_space

    def action_space(self, agent):
        return self._act_space

    def _nearest(self) -> np.ndarray:
        d = np.linalg.norm(self.p[:, None] - self.p[None], axis=-1)
        np.fill_diagonal(d, np.inf)
        return np.argsort(d, axis=1, kind="stable")[:, : self.kappa]

    def neighbours(self) -> np.ndarray:
        """Indices ``[U, kappa]`` of each agent's nearest other agents."""
        return self._nearest()

    def _obs(self) -> dict:
        nb = self._nearest()
        out = {}
        for i, a in enumerate(self.possible_agents):
            blocks = [self.p[i], self.v[i], self.g[i] - self.p[i]]
            for j in nb[i]:
                blocks += [self.p[j] - self.p[i], self.v[j]]
            out[a] = np.concatenate(blocks).astype(np.float32)
        return out

    def state(self) -> np.ndarray:
        return np.concatenate([self.p.ravel(), self.v.ravel(), self.g.ravel()]).astype(np.float32)

    def reset(self, seed=None, options=None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self.p = self._rng.uniform(-1, 1, (self.U, 2))
        self.v = np.zeros((self.U, 2))
        self.g = self._rng.uniform(-1, 1, (self.U, 2))
        self.t = 0
        self.agents = list(self.possible_agents)
        return self._obs(), {a: {} for a in self.agents}

    def step(self, actions):
        if self.discrete:
            moves = np.array([[0, 0], [1, 0], [-1, 0], [0, 1], [0, -1]], float)
            a = np.stack([moves[int(actions[ag])] for ag in self.possible_agents])
        else:
            a = np.clip(np.stack([np.asarray(actions[ag], float) for ag in self.possible_agents]), -1, 1)
        self.v = self.inertia * self.v + (1.0 - self.inertia) * a
        self.p = np.clip(self.p + self.dt * self.v, -1, 1)
        d = np.linalg.norm(self.p[:, None] - self.p[None], axis=-1)
        np.fill_diagonal(d, np.inf)
        crowd = np.maximum(0.0, self.rho - d).sum(1)
        r = -np.linalg.norm(self.p - self.g, axis=1) - self.crowd * crowd
        self.t += 1
        trunc = self.t >= self.horizon
        names = self.possible_agents
        obs = self._obs()
        rewards = {ag: float(r[i]) for i, ag in enumerate(names)}
        terms = {ag: False for ag in names}
        truncs = {ag: trunc for ag in names}
        infos = {ag: {} for ag in names}
        if trunc:
            self.agents = []
        return obs, rewards, terms, truncs, infos


class CueMemoryEnv(gymnasium.Env):
    """A memory task: answer at step ``delay`` with the sign of a cue shown only at step 0.

    Observation ``(cue, query, noise)``: ``cue = +-1`` at step 0 and 0 afterwards, ``query = 1`` at the
    answering step ``delay`` and 0 before, ``noise ~ N(0, 1)`` at every step (a distractor). Actions
    ``Discrete(2)``; the reward is 0 before the answer and ``+1`` (action = cue bit) or ``-1`` at step
    ``delay``, which terminates the episode. A memoryless policy returns 0 on average, a policy that
    carries the cue for ``delay`` steps returns 1. Used to check that recurrent training learns memory
    (paper/errata/learner-recurrent-training.toml).

    Parameters
    ----------
    delay : int
        Steps between the cue and the answer (``k >= 1``).
    """

    observation_space = spaces.Box(-np.inf, np.inf, (3,), np.float32)
    action_space = spaces.Discrete(2)

    def __init__(self, delay: int = 6):
        if delay < 1:
            raise ValueError(f"delay={delay}; must be >= 1")
        self.delay, self.t, self.cue = int(delay), 0, 0

    def _obs(self) -> np.ndarray:
        return np.array([(2 * self.cue - 1) if self.t == 0 else 0.0, float(self.t == self.delay),
                         self.np_random.normal()], np.float32)

    def reset(self, seed=None, options=None):
        super().reset(seed=seed)
        self.t, self.cue = 0, int(self.np_random.integers(2))
        return self._obs(), {}

    def step(self, action):
        if self.t < self.delay:
            self.t += 1
            return self._obs(), 0.0, False, False, {}
        return self._obs(), 1.0 if int(action) == self.cue else -1.0, True, False, {}
