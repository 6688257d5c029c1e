"""Shift only UAV 0's acceleration mean toward the straight line (sigma 1): UAV 0's own return vs the others'."""
import numpy as np
from reprolib.learners.train import make_uav_core
from reprolib.learners.learner import seed_int
from reprolib.learners.policy import EVAL_STREAM
from reprolib.env.policies import HeuristicPolicy
for preset in ("paper", "coupled"):
    core = make_uav_core(1, 0, preset); sl = core.act_layout.slices()["accel"]
    def run(c, seed):
        rng = np.random.default_rng(seed + 17); h = HeuristicPolicy(core); core.reset(seed=seed); tot = np.zeros(core.num_agents)
        for _ in range(core.horizon):
            a = h(None); mean = np.zeros_like(a); mean[0, 0, sl] = c * a[0, 0, sl]
            _, r, _, _ = core.step(np.clip(mean + rng.normal(size=a.shape), -1, 1)); tot += np.asarray(r, np.float64)[0]
        return tot
    seeds = [seed_int(0, EVAL_STREAM, k) for k in range(8)]
    base = np.array([run(0.0, s) for s in seeds])
    for c in (0.5, 1.0):
        d = np.array([run(c, s) for s in seeds]) - base
        print(f"{preset} c={c}: UAV 0 own return {d[:, 0].mean():+.1f} +- {d[:, 0].std(ddof=1)/np.sqrt(len(d)):.1f} "
              f"(base {base[:, 0].mean():.1f}, sd {base[:, 0].std(ddof=1):.1f}); other UAVs {d[:, 1:].mean():+.2f} +- {d[:, 1:].mean(1).std(ddof=1)/np.sqrt(len(d)):.2f}")
