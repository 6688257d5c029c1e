"""The solvers' channel model against the environment's, at the reference plan (straight line, equal shares).

Prints, per preset and receive combiner, the median UE->UAV SINR (dB) on the solvers' two models
(reprolib.competitors.model: "los" = every Rician K at the LoS limit, MODEL_DRAWS = 0, the model before
2026-12-17; "saa" = the offloading links averaged over the model's fixed fading draws, the effective SINR of
the mean rate) and on the environment's fading of held-out episodes, and the bits the plan offloads.
Run: python paper/investigations/solvers-on-coupled/probe.py (about a minute).
"""
import numpy as np

from reprolib.competitors import model
from reprolib.learners.learner import seed_int
from reprolib.learners.policy import EVAL_STREAM
from reprolib.scenario import Scenario
from reprolib.system import objective


def db(x):
    return 10 * np.log10(np.median(x))


for preset in ("paper", "coupled"):
    base = Scenario.preset(preset)
    for combiner in ("mrc", "mmse"):
        for jammer in (True, False):
            scn = base.replace(receive_combiner=combiner)
            if not jammer:
                scn = scn.replace(jammer_power=0.0)
            plan = objective.reference_plan(scn)
            env = [model.score_env(scn, plan, 0, seed_int(0, EVAL_STREAM, k))[1] for k in range(3)]
            cols = []
            for name, draws in (("los", 0), ("saa", model.MODEL_DRAWS)):
                snr = model.offload_gains(scn, plan.q, draws)[0]
                bits = model.score_model(scn, plan, draws).l_o.sum()
                cols.append(f"{name} {db(snr):6.2f} dB {bits:.3g} bit")
            print(f"{preset:8s} {combiner:5s} jammer={'on ' if jammer else 'off'}  median SINR, offloaded bits: "
                  + ", ".join(cols) + f"; env {np.mean([db(r.snr_uav) for r in env]):6.2f} dB "
                  f"{np.mean([r.l_o.sum() for r in env]):.3g} bit"
                  + ("  <- the preset's own combiner" if combiner == base.receive_combiner and jammer else ""))
