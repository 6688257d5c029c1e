"""Where the coupled solver plan's C13 drops on the environment come from (the relay links' LoS model).

Scores the quick-profile SCA plan of the coupled preset (the run store's shared plan; run
`reprolib runs run --profile quick --only tab:sota --method sca` first, the plan lives in the ignored
paper/results/.plans/) on the model and on one held-out episode of the environment, and prints the offloaded,
relayed, computed and dropped bits and the median relay SINR at the AP.
Run: python paper/investigations/solvers-on-coupled/relay_drops.py (about 20 s).
"""
import warnings

import numpy as np

from reprolib.competitors import model
from reprolib.learners.learner import seed_int
from reprolib.learners.policy import EVAL_STREAM
from reprolib.scenario import Scenario

from _plan import quick_sca_plan

warnings.filterwarnings("ignore")

scn = Scenario.preset("coupled")
plan = quick_sca_plan()
m = model.score_model(scn, plan)
p, r = model.score_env(scn, plan, 0, seed_int(0, EVAL_STREAM, 0))
print("model: l_o %.3g relay cap %.3g l_r %.3g l_comp %.3g dropped %.3g" % (m.l_o.sum(), m.l_r_capacity.sum(), m.l_r.sum(), m.l_comp.sum(), m.dropped.sum()))
print("env:   l_o %.3g relay cap %.3g l_r %.3g l_comp %.3g dropped %.3g" % (r.l_o.sum(), r.l_r_capacity.sum(), r.l_r.sum(), r.l_comp.sum(), r.dropped.sum()))
print("median relay SINR dB model %.2f env %.2f" % (10*np.log10(np.median(m.snr_ap[m.snr_ap>0])), 10*np.log10(np.median(r.snr_ap[r.snr_ap>0]))))
to, tr = plan.tau_o.sum((1,2)), plan.tau_r.sum((1,2))
print("slots with offloading", (to>1e-6).sum(), "with relaying", (tr>1e-6).sum(), "both", ((to>1e-6)&(tr>1e-6)).sum())
