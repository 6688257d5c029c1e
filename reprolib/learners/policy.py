"""Trained policies as objects that act on the PettingZoo environment, held-out evaluation, reference returns.

* :func:`load_policy` (``reprolib.load_policy``) rebuilds a run's actor from its folder (``config.json``,
  ``scenario.toml``, ``checkpoint.pt``) as a :class:`Policy`: ``policy.act(observations)`` maps a PettingZoo
  observation dict to an action dict, deterministically (the mode) or sampled, carrying the recurrent state.
* :func:`evaluate` (``reprolib evaluate RUN_DIR``) runs the policy for ``episodes`` episodes on held-out
  environment seeds derived from ``seed`` and writes one row per episode (return, per-slot metric sums,
  energy efficiency) next to the returns of the two reference policies on the same seeds.
* :func:`reference_returns`: the random policy (uniform actions) and, on the UAV env, the straight-line
  heuristic (:class:`reprolib.env.policies.HeuristicPolicy`), on one environment seed.
"""
from __future__ import annotations

import json
import pathlib

import numpy as np
import pandas as pd
import torch

from reprolib.provenance import atomic_open
from reprolib.validation import ConfigError, check_int

from .config import MethodConfig, NetConfig, ModelConfig, PPOConfig, RolloutConfig
from .learner import Learner, seed_int

__all__ = ["Policy", "load_policy", "evaluate", "reference_returns", "EVAL_STREAM"]

#: Seed stream of held-out evaluation episodes (training resets use 1000 + iteration, its evaluation 2000).
EVAL_STREAM = 3000


def _random_actions(core, rng: np.random.Generator) -> np.ndarray:
    shape = (core.batch, core.num_agents)
    if core.action_kind == "discrete":
        return rng.integers(0, core.num_actions, shape)
    return rng.uniform(-1.0, 1.0, shape + (core.act_dim,)).astype(np.float32)


def _episode_return(core, act, seed: int, max_steps: int = 10_000) -> float:
    """Sum over agents and slots of the rewards of copy 0's first episode from ``reset(seed)``."""
    obs = core.reset(seed=seed)
    total = 0.0
    for _ in range(core.horizon or max_steps):
        obs, r, done, _ = core.step(act(obs))
        total += float(np.asarray(r, np.float64)[0].sum())
        if bool(np.asarray(done)[0]):
            break
    return total


def reference_returns(core, seed: int) -> dict[str, float]:
    """Returns of the reference policies on ``core`` (batch 1) for the episode of environment seed ``seed``.

    ``random``: uniform actions in [-1, 1] (or uniform discrete choices), own generator seeded by ``seed``;
    ``straight_line``: :class:`reprolib.env.policies.HeuristicPolicy` (UAV env only).
    """
    rng = np.random.default_rng(seed_int(seed, 1))
    out = {"random": _episode_return(core, lambda _obs: _random_actions(core, rng), seed)}
    if hasattr(core, "plan"):  # the UAV core: straight line, equal time shares, aligned RIS
        from reprolib.env.policies import HeuristicPolicy

        out["straight_line"] = _episode_return(core, HeuristicPolicy(core), seed)
    return out


def _method_config(d: dict) -> MethodConfig:
    sections = {"ppo": PPOConfig, "model": ModelConfig, "rollout": RolloutConfig, "net": NetConfig}
    return MethodConfig(**{k: (sections[k](**v) if k in sections else v) for k, v in d.items()})


def run_scenario(run_dir: pathlib.Path, config: dict):
    """The UAV scenario a run was trained on (checked against the content hash in ``config.json``)."""
    from reprolib.scenario import Scenario

    rec = config.get("scenario")
    if rec is None:
        raise ConfigError(f"run {str(run_dir)!r} was not trained on the UAV environment (env = {config['env']!r}); "
                          "build its environment yourself and use Policy.act")
    path = run_dir / "scenario.toml"
    scn = Scenario.from_toml(path) if path.exists() else Scenario.preset(rec["preset"])
    if scn.content_hash() != rec["content_hash"]:
        raise ConfigError(f"scenario of run {str(run_dir)!r}: content hash {scn.content_hash()} differs from the "
                          f"recorded {rec['content_hash']}")
    return scn


class Policy:
    """A trained actor that acts on the PettingZoo ``ParallelEnv`` (one episode at a time).

    Parameters
    ----------
    learner : Learner
        Holds the networks and the observation slicing; only its actor is used.
    agents : list of str
        The environment's ``possible_agents`` (agent ``u`` of the networks is ``agents[u]``).
    seed : int
        Seed of the action sampling (``deterministic=False``).
    """

    def __init__(self, learner: Learner, agents: list[str], seed: int = 0):
        self.learner, self.agents = learner, list(agents)
        self.generator = torch.Generator().manual_seed(seed_int(seed, 7))
        self.reset()

    def reset(self) -> None:
        """Zero the recurrent state (call at the start of every episode)."""
        self.state = self.learner.ac.initial_state(1)

    @torch.no_grad()
    def act(self, observations: dict, *, deterministic: bool = True, global_state=None) -> dict:
        """Actions for one slot.

        Parameters
        ----------
        observations : dict
            ``agent -> observation`` as returned by the env's ``reset``/``step`` (every agent of ``agents``).
        deterministic : bool
            The distribution's mode (True) or a sample from the policy's own generator.
        global_state : array or None
            ``env.state()``; required by methods whose actors read the global state (CPPO).

        Returns
        -------
        dict ``agent -> action`` (float32 array in [-1, 1], or int for discrete actions).
        """
        lr = self.learner
        missing = [a for a in self.agents if a not in observations]
        if missing:
            raise KeyError(f"observations lack agent(s) {missing}; the policy acts for {self.agents}")
        obs = np.stack([np.asarray(observations[a], np.float32) for a in self.agents])[None]
        if lr.cfg.actor_input == "global":
            if global_state is None:
                raise ConfigError(f"method {lr.cfg.name!r} reads the global state: pass global_state=env.state()")
            x = lr.make_x(None, np.asarray(global_state, np.float32)[None])
        else:
            x = lr.make_x(obs)
        out = lr.ac(x, self.state, generator=self.generator, deterministic=deterministic)
        self.state = out["state"]
        act = lr.env_action(out["action"])[0]
        return {a: (int(act[u]) if lr.dims.action_kind == "discrete" else act[u]) for u, a in enumerate(self.agents)}


def load_policy(run_dir, *, seed: int = 0, checkpoint=None) -> Policy:
    """The trained policy of the run in ``run_dir`` (written by ``reprolib.train(..., out=run_dir)``).

    Only runs on the UAV environment can be rebuilt from their folder (the environment fixes the
    network sizes); the policy acts on :func:`reprolib.env.pz.parallel_env` of the run's scenario.
    ``checkpoint``: None for the run's latest policy (``checkpoint.pt``), or a file holding an earlier one
    (the snapshots the run saved at its evaluations, :func:`reprolib.learners.train.policy_snapshots`).
    """
    from reprolib.env.pz import parallel_env

    run_dir = pathlib.Path(run_dir)
    cfile = run_dir / "config.json"
    ckpt = run_dir / "checkpoint.pt" if checkpoint is None else pathlib.Path(checkpoint)
    for f in (cfile, ckpt):
        if not f.exists():
            raise ConfigError(f"run_dir = {str(run_dir)!r} is invalid: {f.name} is missing (not a finished training run)")
    config = json.loads(cfile.read_text())
    scn = run_scenario(run_dir, config)
    env = parallel_env(scn, **config["profile"]["env_options"])
    from .train import make_uav_core

    core = make_uav_core(1, 0, scn, **config["profile"]["env_options"])
    lr = Learner(_method_config(config["method_config"]), core, seed=0, steps=1, total_iterations=1)
    saved = torch.load(ckpt, weights_only=False)
    lr.ac.load_state_dict(saved["learner"]["ac"] if "learner" in saved else saved["ac"])
    pol = Policy(lr, env.possible_agents, seed=seed)
    pol.config, pol.scenario, pol.env_options = config, scn, dict(config["profile"]["env_options"])
    return pol


def evaluate(run_dir, *, episodes: int = 10, seed: int = 0, deterministic: bool = True,
             out=None, checkpoint=None) -> pd.DataFrame:
    """Per-episode metrics of a run's policy on held-out seeds, with the reference returns on the same seeds.

    Episode ``k`` resets the PettingZoo env with ``seed_int(seed, EVAL_STREAM, k)`` (never a training
    or in-training evaluation seed). Columns: ``episode``, ``env_seed``, ``return`` (sum over agents and
    slots), ``random_return``, ``straight_line_return``, the episode sums of the per-agent ``info``
    metrics summed over agents (``throughput_bits``, ``energy_total_j``, ...) and ``ee_bits_per_j``.
    Written to ``out`` (default ``run_dir/evaluation.csv``). ``checkpoint``: which policy
    (:func:`load_policy`; None: the latest).
    """
    from reprolib.env.core import COPY_INFO_KEYS
    from reprolib.env.pz import parallel_env

    check_int("episodes", episodes, low=1)
    check_int("seed", seed, low=0)
    pol = load_policy(run_dir, seed=seed, checkpoint=checkpoint)
    env = parallel_env(pol.scenario, **pol.env_options)
    ref_core = pol.learner.core
    rows = []
    for k in range(episodes):
        s = seed_int(seed, EVAL_STREAM, k)
        obs, _ = env.reset(seed=s)
        pol.reset()
        row = {"episode": k, "env_seed": s, "return": 0.0}
        sums: dict[str, float] = {}
        while env.agents:
            act = pol.act(obs, deterministic=deterministic,
                          global_state=env.state() if pol.learner.cfg.actor_input == "global" else None)
            obs, rew, _, _, infos = env.step(act)
            row["return"] += float(sum(rew.values()))
            for u, info in enumerate(infos.values()):
                for key, v in info.items():  # per-agent metrics summed over agents, per-copy ones once
                    if np.ndim(v) == 0 and ("bits" in key or key.endswith("_j")) and (u == 0 or key not in COPY_INFO_KEYS):
                        sums[key] = sums.get(key, 0.0) + float(v)
        refs = reference_returns(ref_core, s)
        row.update({f"{n}_return": v for n, v in refs.items()})
        row.update(sums)
        if sums.get("energy_total_j", 0.0) > 0 and "throughput_bits" in sums:
            row["ee_bits_per_j"] = sums["throughput_bits"] / sums["energy_total_j"]
        rows.append(row)
    df = pd.DataFrame(rows)
    path = pathlib.Path(out) if out is not None else pathlib.Path(run_dir) / "evaluation.csv"
    with atomic_open(path, "w") as fh:
        df.to_csv(fh, index=False)
    return df
