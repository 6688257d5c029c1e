"""Per-slot reward scale under the initial sampled policy: mean, sd, RMS, share explained by the slot index."""
import numpy as np
from reprolib.learners.train import make_uav_core
from reprolib.learners.learner import seed_int
from reprolib.learners.policy import EVAL_STREAM
for preset in ("paper", "coupled"):
    core = make_uav_core(1, 0, preset); rng = np.random.default_rng(0)
    R = []
    for k in range(5):
        core.reset(seed=seed_int(0, EVAL_STREAM, k)); ep = []
        for _ in range(core.horizon):
            a = np.clip(rng.normal(0, 1, (1, core.num_agents, core.act_dim)), -1, 1).astype(np.float32)
            _, r, _, _ = core.step(a); ep.append(np.asarray(r, np.float64)[0])
        R.append(ep)
    R = np.array(R)  # [E, N, U]
    rms = np.sqrt((R ** 2).mean())
    tmean = R.mean((0, 2))  # per-slot mean over episodes and agents
    resid = R - tmean[None, :, None]
    print(f"{preset}: act_dim {core.act_dim}; reward per agent-slot mean {R.mean():.3f} std {R.std():.3f} rms {rms:.3f}; "
          f"share of variance explained by slot index {1 - resid.var() / R.var():.2f}; residual std/rms {resid.std()/rms:.3f}; "
          f"slot-1 mean {tmean[0]:.3f}, slots 2-10 {tmean[1:10].mean():.3f}, last 10 {tmean[-10:].mean():.3f}")
