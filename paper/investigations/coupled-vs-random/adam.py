"""Median sqrt(v) of Adam's second moments per parameter tensor in a run's checkpoint, against eps."""
import sys, torch
from reprolib.learners.policy import load_policy
for run in sys.argv[1:]:
    pol = load_policy(run); ac = pol.learner.ac
    c = torch.load(f"{run}/checkpoint.pt", weights_only=False)["learner"]
    names = {id(p): n for n, p in ac.named_parameters()}
    st = c["opt"]["state"]; groups = c["opt"]["param_groups"]
    order = [names[id(p)] for g in pol.learner.opt.param_groups for p in g["params"]]
    print(run, "eps", groups[0]["eps"], "lr", groups[0]["lr"])
    for i, n in enumerate(order):
        if i not in st: continue
        v = st[i]["exp_avg_sq"].sqrt(); m = st[i]["exp_avg"]
        if any(k in n for k in ("mu.", "log_std", "actor", "critic", "v.")):
            print(f"  {n:40s} median sqrt(v) {v.median():.2e}  median |m|/(sqrt(v)+eps) {(m.abs()/(v+groups[0]['eps'])).median():.3f}")
