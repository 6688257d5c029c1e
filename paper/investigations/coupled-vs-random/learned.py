"""A saved policy on held-out seeds: mode, sampled, and hybrids with reference blocks; action statistics."""
import sys
import numpy as np, pandas as pd, torch
from reprolib.learners.policy import load_policy, EVAL_STREAM
from reprolib.learners.learner import seed_int
from reprolib.env.policies import HeuristicPolicy, RandomPolicy

run, ck = sys.argv[1], sys.argv[2]; n_ep = int(sys.argv[3]) if len(sys.argv) > 3 else 10
pol = load_policy(run, checkpoint=f"{run}/policies/{ck}.pt"); lr = pol.learner; core = lr.core
sl = core.act_layout.slices()
KEYS = ["throughput_bits", "relayed_bits", "energy_fly_j"]
ACTS = []

def learned(det, seed=0, log=False):
    st = [lr.ac.initial_state(1)]; g = torch.Generator().manual_seed(seed)
    def act(obs):
        with torch.no_grad():
            out = lr.ac(lr.make_x(obs), st[0], generator=g, deterministic=det)
        st[0] = out["state"]
        if log: ACTS.append(out["action"].numpy()[:, 0].copy())  # [U, D] unclipped
        return lr.env_action(out["action"]).astype(np.float64)
    return act

def const(v):
    return lambda obs: np.full((1, core.num_agents, core.act_dim), v)

def mix(base, blocks, other):
    def act(obs):
        a = np.array(base(obs), np.float64); b = other(obs)
        for k in blocks:
            a[..., sl[k]] = b[..., sl[k]]
        return a
    return act

def episode(act, seed):
    obs = core.reset(seed=seed); tot = 0.0; sums = dict.fromkeys(KEYS, 0.0)
    for _ in range(core.horizon):
        obs, r, done, info = core.step(act(obs))
        tot += float(np.asarray(r, np.float64)[0].sum())
        for k in KEYS: sums[k] += float(np.asarray(info[k])[0].sum())
    return dict(ret=tot, **sums)

P = {
    "mode": lambda s: learned(True, log=True),
    "sampled": lambda s: learned(False, s),
    "mode + SL accel": lambda s: mix(learned(True), ["accel"], HeuristicPolicy(core)),
    "mode + SL phase": lambda s: mix(learned(True), ["phase"], HeuristicPolicy(core)),
    "mode + random phase": lambda s: mix(learned(True), ["phase"], RandomPolicy(core, s)),
    "mode + zero phase": lambda s: mix(learned(True), ["phase"], const(0.0)),
    "mode + random accel": lambda s: mix(learned(True), ["accel"], RandomPolicy(core, s)),
    "mode + SL time": lambda s: mix(learned(True), ["tau_o", "tau_r"], HeuristicPolicy(core)),
    "SL + mode phase": lambda s: mix(HeuristicPolicy(core), ["phase"], learned(True)),
    "SL + mode accel": lambda s: mix(HeuristicPolicy(core), ["accel"], learned(True)),
    "SL + mode time": lambda s: mix(HeuristicPolicy(core), ["tau_o", "tau_r"], learned(True)),
}
only = sys.argv[4].split(",") if len(sys.argv) > 4 else list(P)
seeds = [seed_int(0, EVAL_STREAM, k) for k in range(n_ep)]
rows = []
import time; t0 = time.time()
for n in only:
    for s in seeds:
        rows.append(dict(policy=n, **episode(P[n](s), s)))
    print(n, f"{time.time()-t0:.0f}s", flush=True)
df = pd.DataFrame(rows)
g = df.groupby("policy", sort=False).agg(["mean", "std"]).round(3)
pd.set_option("display.width", 250)
print(run, ck); print(g.to_string())
if ACTS:
    A = np.stack(ACTS)  # [T, U, D]
    for k in ("accel", "tau_o", "tau_r", "phase"):
        x = A[..., sl[k]]
        print(f"mode {k}: mean {x.mean():+.3f} mean|x| {np.abs(x).mean():.3f} max|x| {np.abs(x).max():.3f} "
              f"std over slots {x.std(0).mean():.3f} std over agents {x.std(1).mean():.3f}")
sd = lr.ac.log_std.detach()
for k in ("accel", "tau_o", "tau_r", "phase"):
    print(f"log_std {k}: mean {sd[..., sl[k]].mean():+.3f} min {sd[..., sl[k]].min():+.3f} max {sd[..., sl[k]].max():+.3f}")
