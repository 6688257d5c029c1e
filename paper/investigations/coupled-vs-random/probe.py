"""Reference and probe policies on a preset: per-episode return and its parts, mean over held-out seeds."""
import sys, time
import numpy as np, pandas as pd
from reprolib.learners.train import make_uav_core
from reprolib.learners.learner import seed_int
from reprolib.learners.policy import EVAL_STREAM
from reprolib.env.policies import HeuristicPolicy, RandomPolicy

preset = sys.argv[1]; n_ep = int(sys.argv[2]) if len(sys.argv) > 2 else 5
core = make_uav_core(1, 0, preset)
sl = core.act_layout.slices(); D = core.act_dim
KEYS = ["throughput_bits", "offloaded_bits", "local_bits", "relayed_bits", "computed_bits", "violation_C13",
        "energy_fly_j", "energy_uav_comp_j", "energy_ue_tx_j", "energy_ue_comp_j", "energy_relay_tx_j", "energy_total_j"]

def const(v):
    return lambda obs: np.full((1, core.num_agents, D), v, np.float32)

def gauss(std, seed):
    rng = np.random.default_rng(seed)
    return lambda obs: np.clip(rng.normal(0, std, (1, core.num_agents, D)), -1, 1).astype(np.float32)

def mix(base, blocks, other):
    def act(obs):
        a = np.array(base(obs), np.float64); b = other(obs)
        for k in blocks:
            a[..., sl[k]] = b[..., sl[k]]
        return a
    return act

def episode(make, seed):
    act = make()
    obs = core.reset(seed=seed); tot = 0.0; sums = dict.fromkeys(KEYS, 0.0)
    for _ in range(core.horizon):
        obs, r, done, info = core.step(act(obs))
        tot += float(np.asarray(r, np.float64)[0].sum())
        for k in KEYS:
            sums[k] += float(np.asarray(info[k])[0].sum())
    return dict(ret=tot, **sums)

P = {
    "random": lambda s: (lambda: RandomPolicy(core, seed_int(s, 1))),
    "straight": lambda s: (lambda: HeuristicPolicy(core)),
    "zero": lambda s: (lambda: const(0.0)),
    "gauss1 (init sampled)": lambda s: (lambda: gauss(1.0, s)),
    "zero + SL accel": lambda s: (lambda: mix(const(0.0), ["accel"], HeuristicPolicy(core))),
    "zero + SL time": lambda s: (lambda: mix(const(0.0), ["tau_o", "tau_r"], HeuristicPolicy(core))),
    "zero + SL phase": lambda s: (lambda: mix(const(0.0), ["phase"], HeuristicPolicy(core))),
    "zero + random phase": lambda s: (lambda: mix(const(0.0), ["phase"], RandomPolicy(core, s))),
    "zero + random time": lambda s: (lambda: mix(const(0.0), ["tau_o", "tau_r"], RandomPolicy(core, s))),
    "zero + random accel": lambda s: (lambda: mix(const(0.0), ["accel"], RandomPolicy(core, s))),
    "SL + zero phase": lambda s: (lambda: mix(HeuristicPolicy(core), ["phase"], const(0.0))),
    "SL + zero time": lambda s: (lambda: mix(HeuristicPolicy(core), ["tau_o", "tau_r"], const(0.0))),
    "SL + random time": lambda s: (lambda: mix(HeuristicPolicy(core), ["tau_o", "tau_r"], RandomPolicy(core, s))),
    "SL + random phase": lambda s: (lambda: mix(HeuristicPolicy(core), ["phase"], RandomPolicy(core, s))),
    "random + SL accel": lambda s: (lambda: mix(RandomPolicy(core, s), ["accel"], HeuristicPolicy(core))),
    "random + zero phase": lambda s: (lambda: mix(RandomPolicy(core, s), ["phase"], const(0.0))),
    "random + zero time": lambda s: (lambda: mix(RandomPolicy(core, s), ["tau_o", "tau_r"], const(0.0))),
}
only = sys.argv[3].split(",") if len(sys.argv) > 3 else list(P)
seeds = [seed_int(0, EVAL_STREAM, k) for k in range(n_ep)]
rows = []
t0 = time.time()
for name in only:
    for s in seeds:
        rows.append(dict(policy=name, seed=s, **episode(P[name](s), s)))
    print(name, f"{time.time()-t0:.0f}s", flush=True)
df = pd.DataFrame(rows)
g = df.groupby("policy", sort=False).mean(numeric_only=True).drop(columns="seed")
g["ret_sd"] = df.groupby("policy", sort=False)["ret"].std()
for c in g.columns:
    if c.endswith("_j"): g[c] = g[c] / 1e3
    if "bits" in c or c == "violation_C13": g[c] = g[c] / 1e9
pd.set_option("display.width", 250)
print(g.round(3).to_string())
