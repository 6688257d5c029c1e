"""The solvers' channel model against the environment's, at the reference plan (straight line, equal shares).

Prints, per preset and receive combiner, the median UE->UAV SINR (dB) on the solvers' model (every Rician
K at the LoS limit, reprolib.competitors.model) and on the environment's fading of held-out episodes, and the
bits the plan offloads. Run: python paper/investigations/solvers-on-coupled/probe.py (about a minute).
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
            rm = model.score_model(scn, plan)
            env = [model.score_env(scn, plan, 0, seed_int(0, EVAL_STREAM, k)) for k in range(3)]
            print(f"{preset:8s} {combiner:5s} jammer={'on ' if jammer else 'off'}  median SINR model "
                  f"{db(rm.snr_uav):7.2f} dB, env {np.mean([db(r.snr_uav) for r in env]):7.2f} dB; offloaded bits "
                  f"model {rm.l_o.sum():.3g}, env {np.mean([r.l_o.sum() for r in env]):.3g}"
                  + ("  <- the preset's own combiner" if combiner == base.receive_combiner and jammer else ""))
