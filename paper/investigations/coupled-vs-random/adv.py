"""GAE advantages of one collected training episode, by slot: where the advantage variance sits."""
import json, pathlib, sys

import numpy as np
import torch

from reprolib.learners.policy import _method_config, run_scenario
from reprolib.learners.learner import Learner
from reprolib.learners.train import make_uav_core
from reprolib.learners.algorithm import collect
for run in sys.argv[1:]:
    conf = json.load(open(f"{run}/config.json"))
    scn = run_scenario(pathlib.Path(run), conf)
    core = make_uav_core(1, 5, scn)
    lr = Learner(_method_config(conf["method_config"]), core, seed=0, steps=100, total_iterations=100)
    lr.load_state_dict(torch.load(f"{run}/checkpoint.pt", weights_only=False)["learner"])
    rows, stats = collect(lr)
    adv = rows["adv"]  # [U, 100]
    ret, val = rows["ret"], rows["value"]
    r = rows["r"] / lr.reward_scale()
    a = adv.numpy(); tot = (a ** 2).sum()
    share = lambda s: (a[:, s] ** 2).sum() / tot
    print(f"{run.split('/')[-1]} (iteration {lr.iteration}): return {stats['return']:.0f}; scaled reward slot1 {r[:, 0].mean():.3f} "
          f"slots 2-99 {r[:, 1:99].mean():.3f} (sd {r[:, 1:99].std():.3f}) slot 100 {r[:, 99].mean():.3f}; "
          f"|adv| slot1 {np.abs(a[:, 0]).mean():.2f}, 2-10 {np.abs(a[:, 1:10]).mean():.2f}, 11-90 {np.abs(a[:, 10:90]).mean():.2f}, 91-100 {np.abs(a[:, 90:]).mean():.2f}; "
          f"share of sum adv^2: slot1 {share(slice(0, 1)):.2f}, slots 1-10 {share(slice(0, 10)):.2f}, last 10 {share(slice(90, 100)):.2f}; "
          f"value RMSE {((ret - val) ** 2).mean().sqrt():.1f} on targets of mean {ret.mean():.1f}")
