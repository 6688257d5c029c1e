"""Return of the Gaussian policy clip(c * a_SL + sigma * z) around the initial policy (c = 0, sigma = 1):
how much the sampled policy's return (what PPO optimises) moves when its mean moves toward the straight line."""
import sys
import numpy as np
from reprolib.learners.train import make_uav_core
from reprolib.learners.learner import seed_int
from reprolib.learners.policy import EVAL_STREAM
from reprolib.env.policies import HeuristicPolicy

preset = sys.argv[1]; n_ep = int(sys.argv[2])
core = make_uav_core(1, 0, preset); sl = core.act_layout.slices()
seeds = [seed_int(0, EVAL_STREAM, k) for k in range(n_ep)]

def run(c, sigma, blocks, seed):
    rng = np.random.default_rng(seed + 17); h = HeuristicPolicy(core)
    obs = core.reset(seed=seed); tot = 0.0
    for _ in range(core.horizon):
        a = h(obs); mean = np.zeros_like(a)
        for k in blocks: mean[..., sl[k]] = c * a[..., sl[k]]
        x = np.clip(mean + sigma * rng.normal(size=a.shape), -1, 1)
        obs, r, _, _ = core.step(x); tot += float(np.asarray(r, np.float64)[0].sum())
    return tot

for blocks in (["accel"], ["phase"], ["accel", "tau_o", "tau_r", "phase"]):
    for sigma in (1.0, 0.3, 0.0):
        vals = {c: np.array([run(c, sigma, blocks, s) for s in seeds]) for c in (0.0, 0.25, 0.5, 1.0)}
        base = vals[0.0]
        print(f"{preset} shift {'+'.join(blocks)} sigma {sigma}: " + "  ".join(
            f"c={c}: {v.mean():.0f} (diff {np.mean(v - base):+.0f} +- {np.std(v - base, ddof=1) / np.sqrt(len(v)):.0f})"
            for c, v in vals.items()), flush=True)
