"""Is the trajectory block's rate surrogate a lower bound on the solvers' model? (the reason a step is rejected)

At the straight line, every UAV position of every slot is moved by a random 10 m step; on each link the
SCA surrogate log2(1 + g D^-a) linearised in D at the anchor (reprolib.competitors.bounds.rate_lower_bound,
g = gamma D^a recovered at the anchor, as blocks._trajectory_step does) is compared with the model's rate
at the moved position (reprolib.competitors.model.offload_gains). Prints, per preset and model (LoS limit,
sample average), the share of links where the surrogate exceeds the rate, and the median excess.
Run: python paper/investigations/solvers-on-coupled/surrogate.py (about a minute).
"""
import numpy as np

from reprolib.competitors import bounds, model
from reprolib.scenario import Scenario
from reprolib.system import kinematics

rng = np.random.default_rng(0)
for preset in ("paper", "coupled"):
    scn = Scenario.preset(preset)
    q, _, _ = kinematics.straight_line_plan(scn)
    step = rng.normal(size=q.shape)
    step[0] = 0.0
    q_new = q + 10.0 * step / np.linalg.norm(step, axis=-1, keepdims=True).clip(1e-12)
    a = scn.alpha_ue_uav / 2
    for name, draws in (("LoS limit", 0), ("sample average", model.MODEL_DRAWS)):
        snr_r, d2_r = model.offload_gains(scn, q, draws)
        snr_n, d2_n = model.offload_gains(scn, q_new, draws)
        lb = bounds.rate(d2_r, snr_r * d2_r ** a, a) + bounds.rate_slope(d2_r, snr_r * d2_r ** a, a) * (d2_n - d2_r)
        true = np.log2(1 + snr_n)
        over = lb > true * (1 + 1e-9)
        excess = (lb - true)[over] / true[over]
        print(f"{preset:8s} {name:15s}: surrogate above the rate on {over.mean():6.1%} of links, "
              f"median excess {np.median(excess) if over.any() else 0:.2%}")
