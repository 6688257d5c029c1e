"""The stored quick SCA plans (seed-independent, one per preset) on the environment's fading of two held-out
episodes: bits dropped by C13 and EE with and without them. Needs the plans in the store's .plans folder
(not committed: `reprolib runs run --profile quick --only tab:sota --method sca` makes them); pass the store root.
Run: python paper/investigations/solvers-on-coupled/dropped_bits.py STORE_ROOT
"""
import sys

import numpy as np, json
from reprolib.scenario import Scenario
from reprolib.system import objective
from reprolib.competitors import model
from reprolib.learners.learner import seed_int
from reprolib.learners.policy import EVAL_STREAM
for h, pre in (("d777315d344ce442ccad","paper"),("544e67847733dc017462","coupled")):
    scn = Scenario.preset(pre)
    with np.load(f"{sys.argv[1]}/.plans/{h}/plan.npz") as z:
        plan = objective.Plan(**{k: z[k] for k in z.files})
    rm = model.score_model(scn, plan)
    print(pre, "model EE", rm.ee, "feasible", model.feasible(scn, plan, rm))
    per_uav = (plan.tau_o + plan.tau_r).sum(-1)   # [N,U]
    dt = scn.slot_duration; U = scn.num_uavs
    print("  max per-UAV time share / (dt/U):", per_uav.max()/(dt/U), " fraction of (n,u) over dt/U:", (per_uav > dt/U*(1+1e-9)).mean(),
          " slot total max/dt", per_uav.sum(1).max()/dt)
    for k in range(2):
        s = seed_int(0, EVAL_STREAM, k)
        r = model.score_env(scn, plan, 0, s); sm = r.summary()
        e = r.total_energy
        print(f"  env ep{k}: EE {r.ee:.2f} dropped {sm['dropped_bits']:.3g} of offloaded {r.l_o.sum():.3g}; EE w/o dropped {(r.ee*e-sm['dropped_bits'])/e:.2f}; loc {r.l_loc.sum():.3g}")
    print("  scn.local_rule", scn.local_rule, "ee_bits", scn.ee_bits, "admission", scn.admission)
