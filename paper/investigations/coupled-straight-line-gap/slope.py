"""Sampled return on the learned trajectory when the RIS phase mean moves toward the aligned phases.

Phases = clip(c * a_SL + sigma * z, -1, 1) with z ~ N(0, 1) drawn from one seeded stream per episode (paired
over c); trajectory = the recorded learned one (hybrids.Tracking), time shares equal. This is the objective
a Gaussian policy with log std log(sigma) optimises in the phase block.

    python paper/investigations/coupled-straight-line-gap/slope.py [EPISODES]
"""
import sys

import numpy as np

from hybrids import Tracking, learned_reference, run
from reprolib.learners.learner import seed_int
from reprolib.learners.policy import EVAL_STREAM, _copy_seeds
from reprolib.learners.train import make_uav_core


def main(n_ep=20):
    seeds = [seed_int(0, EVAL_STREAM, k) for k in range(n_ep)]
    core = make_uav_core(len(seeds), 0, "coupled", auto_reset=False)
    core.reset(seed=_copy_seeds(seeds))
    ref = learned_reference(core.scn.slot_duration, core.q[0].copy(), core.v[0].copy())
    sl = core.act_layout.slices()["phase"]
    for sigma in (1.0, 0.3):
        base = None
        for c in (0.0, 0.25, 1.0):
            rngs = [np.random.default_rng(seed_int(s, 11)) for s in seeds]
            pol = Tracking(core, ref)

            def act(obs, pol=pol, rngs=rngs, c=c):
                a = pol(obs)
                z = np.concatenate([g.standard_normal((1, core.num_agents, sl.stop - sl.start)) for g in rngs])
                a[..., sl] = np.clip(c * a[..., sl] + sigma * z, -1.0, 1.0)
                return a
            ret = run(core, act, seeds)[0]
            base = ret if base is None else base
            d = ret - base
            print(f"sigma {sigma}  c {c:4.2f}  return {ret.mean():8.1f}  diff to c=0 {d.mean():+7.1f} "
                  f"+- {d.std(ddof=1) / np.sqrt(len(d)):.1f}", flush=True)


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 20)
