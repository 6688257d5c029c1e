"""Would a sample-average model of the relay links make the coupled solver plans C13-feasible on held-out episodes?

Scores the quick-profile SCA plan of the coupled preset (the run store's shared plan, in the ignored
paper/results/.plans/; compute it first with `reprolib runs run --profile quick --only tab:sota --method sca`)
on the first EPISODES held-out episodes of seed 0 (default 10) and compares:

* the bits it drops now (C13: offloaded in slot n, neither forwarded nor computed in slot n+1);
* the bits a plan would drop whose offloading into every used (slot, UAV) equals, on average over the
  episodes, what the next slot forwards: sum over links of max(0, (A_e - mean A) - (C_e - mean C)), A the
  arrivals and C the relay capacity of episode e. That is what removing the LoS model's bias leaves: the
  per-episode fading of both links. It is an estimate (the on-board CPU's fixed share is left out).

Run: python paper/investigations/solvers-on-coupled/dispersion.py [EPISODES]   (about 2 s per episode)
"""
import sys
import warnings

import numpy as np

from reprolib.competitors import model
from reprolib.learners.learner import seed_int
from reprolib.learners.policy import EVAL_STREAM
from reprolib.scenario import Scenario

from _plan import quick_sca_plan

warnings.filterwarnings("ignore")

episodes = int(sys.argv[1]) if len(sys.argv) > 1 else 10
scn = Scenario.preset("coupled")
plan = quick_sca_plan()
arrivals, capacity, dropped, offloaded = [], [], [], []
for e in range(episodes):
    _, r = model.score_env(scn, plan, 0, seed_int(0, EVAL_STREAM, e))
    arrivals.append(r.l_o.sum(-1)[:-1])           # [N-1, U]: offloaded in slot n
    capacity.append(r.l_r_capacity.sum(-1)[1:])   # [N-1, U]: relay capacity of slot n+1
    dropped.append(r.dropped.sum())
    offloaded.append(r.l_o.sum())
A, C = np.array(arrivals), np.array(capacity)
used = (A.mean(0) > 0) & (C.mean(0) > 0)
spread = np.maximum(0.0, (A - A.mean(0)) - (C - C.mean(0)))[:, used].sum(axis=1)
print(f"{episodes} held-out episodes: offloaded {np.mean(offloaded):.3g} bits per episode")
print(f"dropped now (LoS relay model): {np.mean(dropped):.3g} ({100 * np.mean(dropped) / np.mean(offloaded):.2f} %)")
print(f"dropped by a plan sized at the mean (dispersion only): {spread.mean():.3g} "
      f"({100 * spread.mean() / np.mean(offloaded):.2f} %), > 1 bit in {int((spread > 1).sum())} of {episodes} episodes")
