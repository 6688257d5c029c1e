"""The first ITERS iterations of a paper-profile run, with learner internals per iteration (issue 16).

usage: python prefix.py NAME ITERS SEED PRESET METHOD [field=json ...]   (writes NAME.jsonl here)

The learner is built as ``reprolib.train`` builds it (same seed streams, ``total_iterations`` of the full
2000-episode run), so the returns of the first ITERS iterations equal those of the store run with the same
method, overrides and seed (checked: ours-mb and dppo seed 0 match ``paper/results/paper/paper`` to the
printed digit). Per iteration it logs the training return, the mean over agents of the PPO losses, the
model's one-step error on the new rows *before* it trains on them (state and reward terms of Eq. (59) in
standardised units: 1 = no better than the running mean), and the mean return target, advantage and value of
the real rows and of the model rows generated in that iteration.
"""
import json
import math
import pathlib
import sys
import time

import numpy as np
import torch

from reprolib.learners import algorithm as A
from reprolib.learners.config import apply_overrides
from reprolib.learners.learner import Learner, seed_int
from reprolib.learners.train import _build_core, resolve_scenario
from reprolib.methods import learner_config
from reprolib.profiles import get_profile


def build(method, seed, preset, overrides):
    prof = get_profile("paper")
    cfg = apply_overrides(learner_config(method), {**prof.method_overrides, **overrides})
    scn, _ = resolve_scenario(preset)
    core = _build_core(None, scn, prof.num_envs, seed_int(seed, 10), prof.env_options)
    return Learner(cfg, core, seed=seed, steps=core.horizon,
                   total_iterations=math.ceil(prof.episodes / prof.num_envs))


def _means(buf, pos, prefix):
    g = buf.gather(pos, ["ret", "adv", "value"])
    out = {f"{prefix}_{k}": round(v.mean().item(), 3) for k, v in g.items()}
    out[f"{prefix}_vmse"] = round(((g["ret"] - g["value"]) ** 2).mean().item(), 3)
    return out


def main():
    name, iters, seed, preset, method = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), sys.argv[4], sys.argv[5]
    overrides = {k: json.loads(v) for k, v in (kv.split("=", 1) for kv in sys.argv[6:])}
    torch.set_num_threads(1)
    lr = build(method, seed, preset, overrides)
    extra = {}
    fit, branch = A.fit_model, A.branch

    def fit_logged(lr_, rows):
        if lr_.model.in_rms.count > 0:
            with torch.no_grad():
                _, s, r = lr_.model.loss(*A._model_io(lr_, rows))
            extra.update(val_state=s.mean().item(), val_reward=r.mean().item())
        return fit(lr_, rows)

    def branch_logged(lr_, n_real):
        n = branch(lr_, n_real)
        with torch.no_grad():  # D^M rows of this iteration are dropped after the update: read them now
            extra.update(_means(lr_.DM, lr_.DM.positions(lr_.iteration), "model"))
        return n

    A.fit_model, A.branch = fit_logged, branch_logged
    t0 = time.time()
    with open(pathlib.Path(__file__).with_name(f"{name}.jsonl"), "w") as log:
        while lr.iteration < iters:
            it = lr.iteration
            ep, agents = A.run_iteration(lr)
            row = {"it": it, "episode": ep["episode"], "return": ep["return"], "secs": round(time.time() - t0, 1),
                   **{k: float(np.mean([a[k] for a in agents])) for k in ("value_loss", "policy_loss",
                                                                          "approx_kl", "entropy")},
                   "model_rows": ep.get("model_rows"), **extra}
            with torch.no_grad():
                row.update(_means(lr.DE, lr.DE.positions(it), "real"))
            log.write(json.dumps(row) + "\n")
            log.flush()


if __name__ == "__main__":
    main()
