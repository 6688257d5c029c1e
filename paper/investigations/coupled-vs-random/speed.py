"""Per-slot reward under the initial sampled policy (clip(N(0, 1))) against the UAV speed, both presets."""
import numpy as np
from reprolib.learners.train import make_uav_core
from reprolib.learners.learner import seed_int
from reprolib.learners.policy import EVAL_STREAM
for preset in ("paper", "coupled"):
    core = make_uav_core(1, 0, preset); rng = np.random.default_rng(0); R, V = [], []
    for k in range(4):
        core.reset(seed=seed_int(0, EVAL_STREAM, k))
        for n in range(core.horizon):
            a = np.clip(rng.normal(0, 1, (1, core.num_agents, core.act_dim)), -1, 1).astype(np.float32)
            _, r, _, info = core.step(a)
            if n >= 1: R.append(np.asarray(r, np.float64)[0]); V.append(np.linalg.norm(info["velocity"][0], axis=-1))
    R, V = np.concatenate(R), np.concatenate(V)
    c = np.corrcoef(R, V)[0, 1]
    bins = np.quantile(V, [0, .25, .5, .75, 1])
    idx = np.digitize(V, bins[1:-1])
    print(f"{preset}: corr(r_u[n], |V_u[n]|) = {c:.2f} (R^2 {c*c:.2f}); speed quartiles " +
          ", ".join(f"{bins[i]:.1f}-{bins[i+1]:.1f} m/s: r {R[idx == i].mean():.2f}" for i in range(4)))
