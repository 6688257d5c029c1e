"""One-step error of ours-mb's fitted local models per observation block (issue 16).

usage: python model_blocks.py ITERS PRESET [field=json ...]   (prints JSON)

Trains the first ITERS iterations of the seed-0 paper-profile run (as prefix.py), collects the next
iteration's 1600 real rows per UAV (unseen by the model) and reports, per block of the observation
(reprolib.env.layout.ObsLayout), the model's squared error of the standardised change s' - s, the variance of
that target on these rows and R^2 = 1 - error / variance; and the same for the reward head.
"""
import json
import sys

import torch

from reprolib.learners import algorithm as A

from prefix import build


def main():
    iters, preset = int(sys.argv[1]), sys.argv[2]
    overrides = {k: json.loads(v) for k, v in (kv.split("=", 1) for kv in sys.argv[3:])}
    torch.set_num_threads(1)
    lr = build("ours-mb", 0, preset, overrides)
    while lr.iteration < iters:
        A.run_iteration(lr)
    rows, _ = A.collect(lr)
    x, a, xn, r, m = A._model_io(lr, rows)
    keep = m[0] > 0
    x, a, xn, r = x[:, keep], a[:, keep], xn[:, keep], r[:, keep]
    with torch.no_grad():
        ps, pr = lr.model._net(x, a)
        ts = lr.model.tgt_rms.normalise(lr.model._target(x, xn))
        tr = lr.model.rew_rms.normalise(r)
    err, var = ((ps - ts) ** 2).mean((0, 1)), ts.var((0, 1))
    blocks = {}
    for name, s in lr.core.obs_layout.slices().items():
        s = slice(s.start, min(s.stop, x.shape[-1]))
        if s.start >= s.stop:
            continue
        e, v = float(err[s].sum()), float(var[s].sum())
        blocks[name] = {"size": s.stop - s.start, "err": e / (s.stop - s.start), "var": v / (s.stop - s.start),
                        "r2": (1 - e / v) if v > 1e-6 else None}
    re, rv = float(((pr - tr) ** 2).mean()), float(tr.var())
    print(json.dumps({"iters": iters, "preset": preset, "overrides": overrides, "state_err": float(err.mean()),
                      "reward_err": re, "reward_var": rv, "reward_r2": 1 - re / rv, "blocks": blocks}, indent=1))


if __name__ == "__main__":
    main()
