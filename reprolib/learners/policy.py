"""Trained policies as objects that act on the PettingZoo environment, held-out evaluation, reference returns.

* :func:`load_policy` (``reprolib.load_policy``) rebuilds a run's actor from its folder (``config.json``,
  ``scenario.toml``, ``checkpoint.pt``) as a :class:`Policy`: ``policy.act(observations)`` maps a PettingZoo
  observation dict to an action dict, deterministically (the mode) or sampled, carrying the recurrent state.
* :func:`evaluate` (``reprolib evaluate RUN_DIR``) runs the policy for ``episodes`` episodes on held-out
  environment seeds derived from ``seed`` (all of them as one batch of the core) and writes one row per
  episode (return, per-slot metric sums, energy efficiency) next to the returns of the two reference
  policies on the same seeds.
* :func:`reference_returns`: the random policy (uniform actions) and, on the UAV env, the straight-line
  heuristic (:class:`reprolib.env.policies.HeuristicPolicy`), on one environment seed;
  :func:`reference_table` the same for many seeds in one batch (once per run, for all its policies).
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

__all__ = ["Policy", "load_policy", "evaluate", "reference_returns", "reference_table", "EVAL_STREAM"]

#: Seed stream of held-out evaluation episodes (training resets use 1000 + iteration, its evaluation 2000).
EVAL_STREAM = 3000


def _random_actions(core, rngs: list[np.random.Generator]) -> np.ndarray:
    """Uniform actions for every copy of ``core``; copy ``b`` draws its ``[1, U, ...]`` block from ``rngs[b]``."""
    shape = (1, core.num_agents)
    if core.action_kind == "discrete":
        return np.concatenate([g.integers(0, core.num_actions, shape) for g in rngs])
    return np.concatenate([g.uniform(-1.0, 1.0, shape + (core.act_dim,)) for g in rngs]).astype(np.float32)


def _episode_returns(core, act, reset_seed, max_steps: int = 10_000) -> np.ndarray:
    """Per copy: the sum over agents and slots of the rewards of the copy's first episode from ``reset(reset_seed)``."""
    obs = core.reset(seed=reset_seed)
    total, live = np.zeros(core.batch), np.ones(core.batch, bool)
    for _ in range(core.horizon or max_steps):
        obs, r, done, _ = core.step(act(obs))
        total[live] += np.asarray(r, np.float64)[live].sum(-1)
        live &= ~np.asarray(done, bool)
        if not live.any():
            break
    return total


def _copy_seeds(seeds) -> list[np.random.SeedSequence]:
    """Per-copy seed sequences under which copy ``b`` of a batched core draws what a one-copy core reset with
    ``seeds[b]`` (the PettingZoo env's ``reset(seed=...)``) draws."""
    from reprolib.env.streams import copy_seed_sequences

    return [copy_seed_sequences(int(s), 1)[0] for s in seeds]


def _reference_rows(core, seeds, reset_seed) -> dict[str, np.ndarray]:
    """Returns of the reference policies on the ``core.batch`` episodes from ``core.reset(reset_seed)``;
    copy ``b``'s random policy draws from its own generator, seeded by ``seeds[b]``."""
    rngs = [np.random.default_rng(seed_int(s, 1)) for s in seeds]
    out = {"random": _episode_returns(core, lambda _obs: _random_actions(core, rngs), reset_seed)}
    if hasattr(core, "plan"):  # the UAV core: straight line, equal time shares, aligned RIS
        from reprolib.env.policies import HeuristicPolicy

        out["straight_line"] = _episode_returns(core, HeuristicPolicy(core), reset_seed)
    return out


def reference_returns(core, seed: int) -> dict[str, float]:
    """Returns of the reference policies on ``core`` (batch 1) for the episode of environment seed ``seed``.

    ``random``: uniform actions in [-1, 1] (or uniform discrete choices), own generator seeded by ``seed``;
    ``straight_line``: :class:`reprolib.env.policies.HeuristicPolicy` (UAV env only).
    """
    if core.batch != 1:
        raise ValueError(f"reference_returns needs a core with batch 1 (got batch = {core.batch}); "
                         "reference_table evaluates many seeds in one batch")
    return {k: float(v[0]) for k, v in _reference_rows(core, [seed], seed).items()}


def _separable(env_options: dict) -> bool:
    """Copies of a batched UAV core are independent episodes (not with one shared random stream)."""
    return dict(env_options).get("rng_streams", "per-copy") != "shared"


def reference_table(scenario, seeds, env_options=None) -> pd.DataFrame:
    """:func:`reference_returns` of the UAV env on every environment seed of ``seeds``, in one batch.

    The reference returns depend only on the scenario, the environment options and the episode's seed,
    so a run computes them once for all the policies it evaluates (``evaluate(references=...)``).
    Columns ``env_seed``, ``random_return``, ``straight_line_return``; row ``k`` equals
    ``reference_returns(UavMecCore(scenario, batch=1, **env_options), seeds[k])`` to float tolerance.
    """
    from .train import make_uav_core

    opts = dict(env_options or {})
    seeds = [int(s) for s in seeds]
    groups = [seeds] if _separable(opts) else [[s] for s in seeds]
    cols: dict[str, list] = {"env_seed": seeds}
    for g in groups:
        core = make_uav_core(len(g), 0, scenario, **opts)
        for k, v in _reference_rows(core, g, _copy_seeds(g)).items():
            cols.setdefault(f"{k}_return", []).extend(float(x) for x in v)
    return pd.DataFrame(cols)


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


def _policy_rows(pol: Policy, seeds: list[int], deterministic: bool) -> list[dict]:
    """One row per episode of ``pol`` on a batched UAV core whose copy ``b`` is the PettingZoo env after
    ``reset(seed=seeds[b])``: ``return`` and the episode sums of :func:`evaluate`.

    The environment steps all copies at once; the actor acts for each copy on its own (one row, as
    :meth:`Policy.act`): its float32 kernels round differently at other batch sizes, and a trained
    policy's episode amplifies those last bits (relative 1e-5 in returns, 1e-4 in energy terms, measured
    on a quick-profile ours-mb run). Sampled actions use one generator per copy, each in the state the shared
    generator would have at the start of that episode (:func:`_episode_generators`); where the draws depend on
    the policy (:func:`_sampling_is_fixed` is False) the copies share ``pol.generator``, so such episodes must
    come one per call. Each sum accumulates the same float64 additions, in the same order (slot by slot, agent
    by agent), as the PettingZoo loop (``return += sum(rewards.values())``, ``sums[key] += info[agent][key]``).
    """
    from reprolib.env.core import COPY_INFO_KEYS

    from .train import make_uav_core

    lr, B = pol.learner, len(seeds)
    core = make_uav_core(B, 0, pol.scenario, **{**pol.env_options, "auto_reset": False})
    obs = core.reset(seed=_copy_seeds(seeds))
    states = [lr.ac.initial_state(1) for _ in range(B)]
    if deterministic or not _sampling_is_fixed(pol):  # (evaluate plays those sampled episodes one at a time)
        gens = [pol.generator] * B
    else:
        gens = _episode_generators(pol, B, core.horizon)
    ret, sums = np.zeros(B), {}
    with torch.no_grad():
        for _ in range(core.horizon):
            gs = core.global_state() if lr.cfg.actor_input == "global" else None
            acts = []
            for b in range(B):
                x = lr.make_x(obs[b:b + 1]) if gs is None else lr.make_x(None, gs[b:b + 1])
                out = lr.ac(x, states[b], generator=gens[b], deterministic=deterministic)
                states[b] = out["state"]
                acts.append(lr.env_action(out["action"]))
            obs, rew, _, info = core.step(np.concatenate(acts))
            r = np.asarray(rew, np.float64)
            slot = np.zeros(B)
            for u in range(core.num_agents):
                slot += r[:, u]
            ret += slot
            if not sums:  # the keys the PettingZoo infos hold as scalars: per-agent ones first, then per-copy
                keys = [k for k, v in info.items() if k not in COPY_INFO_KEYS and np.ndim(v) == 2]
                keys += [k for k, v in info.items() if k in COPY_INFO_KEYS and np.ndim(v) == 1]
                sums = {k: np.zeros(B) for k in keys if "bits" in k or k.endswith("_j")}
            for k, acc in sums.items():
                v = np.asarray(info[k], np.float64)
                if k in COPY_INFO_KEYS:
                    acc += v
                else:
                    for u in range(core.num_agents):
                        acc += v[:, u]
    return [{"return": float(ret[b]), **{k: float(acc[b]) for k, acc in sums.items()}} for b in range(B)]


def _sampling_is_fixed(pol: Policy) -> bool:
    """Whether a sampled action consumes the same draws whatever the inputs: one Gaussian noise tensor per step
    (box actions, no IC3Net gate, whose categorical draw depends on the probabilities)."""
    return pol.learner.dims.action_kind == "box" and not pol.learner.cfg.gate


def _episode_generators(pol: Policy, episodes: int, horizon: int) -> list[torch.Generator]:
    """For ``episodes`` sampled episodes played one after another with ``pol.generator``: a generator per episode
    in the state the shared one would have at that episode's start, and ``pol.generator`` advanced past them all.

    One sampled step draws ``torch.randn([U, 1, act_dim])`` (:meth:`ActorCritic.forward` on one copy), so
    skipping ``horizon`` such draws reaches the next episode's state without playing the episode; the episodes
    can then be stepped together and give the draws, and so the numbers, of the one-at-a-time loop.
    """
    lr, out = pol.learner, []
    shape = (lr.U, 1, lr.dims.act_dim)
    for _ in range(episodes):
        out.append(torch.Generator().set_state(pol.generator.get_state()))
        for _ in range(horizon):
            torch.randn(shape, generator=pol.generator)
    return out


def evaluate(run_dir, *, episodes: int = 10, seed: int = 0, deterministic: bool = True,
             out=None, checkpoint=None, references: pd.DataFrame | None = None) -> pd.DataFrame:
    """Per-episode metrics of a run's policy on held-out seeds, with the reference returns on the same seeds.

    Episode ``k`` is the PettingZoo env's episode after ``reset(seed=seed_int(seed, EVAL_STREAM, k))`` (never a
    training or in-training evaluation seed). Columns: ``episode``, ``env_seed``, ``return`` (sum over agents and
    slots), ``random_return``, ``straight_line_return``, the episode sums of the per-agent ``info``
    metrics summed over agents (``throughput_bits``, ``energy_total_j``, ...) and ``ee_bits_per_j``.
    Written to ``out`` (default ``run_dir/evaluation.csv``). ``checkpoint``: which policy
    (:func:`load_policy`; None: the latest). ``references``: a :func:`reference_table` holding these seeds
    (a run evaluating several policies computes it once); None computes it.

    The episodes run as one batch of the core (copy ``k`` = episode ``k``; the actor acts row by row), which gives
    the numbers of stepping the PettingZoo env one episode at a time (bit-identical where measured). Sampled actions
    (``deterministic=False``) are batched too, each episode with the sampling generator's state at its start in
    the one-at-a-time order (:func:`_episode_generators`), except where a draw depends on the policy's output (the
    IC3Net gate): those, and shared random streams, run one episode at a time.
    """
    check_int("episodes", episodes, low=1)
    check_int("seed", seed, low=0)
    pol = load_policy(run_dir, seed=seed, checkpoint=checkpoint)
    seeds = [seed_int(seed, EVAL_STREAM, k) for k in range(episodes)]
    if references is None:
        references = reference_table(pol.scenario, seeds, pol.env_options)
    refs = references.set_index("env_seed")
    missing = [s for s in seeds if s not in refs.index]
    if missing:
        raise ConfigError(f"references lack env_seed(s) {missing[:3]}{'...' if len(missing) > 3 else ''}: "
                          "give a reference_table of this evaluation's seeds")
    batched = _separable(pol.env_options) and (deterministic or _sampling_is_fixed(pol))
    groups = [seeds] if batched else [[s] for s in seeds]
    results = [r for g in groups for r in _policy_rows(pol, g, deterministic)]
    rows = []
    for k, (s, res) in enumerate(zip(seeds, results)):
        row = {"episode": k, "env_seed": s, "return": res.pop("return")}
        row.update({c: float(refs.at[s, c]) for c in refs.columns})
        row.update(res)
        if res.get("energy_total_j", 0.0) > 0 and "throughput_bits" in res:
            row["ee_bits_per_j"] = res["throughput_bits"] / res["energy_total_j"]
        rows.append(row)
    df = pd.DataFrame(rows)
    path = pathlib.Path(out) if out is not None else pathlib.Path(run_dir) / "evaluation.csv"
    with atomic_open(path, "w") as fh:
        df.to_csv(fh, index=False)
    return df
