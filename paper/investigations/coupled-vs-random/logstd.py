"""dppo quick on a preset with the actor's log std initialised to a given value (local experiment; the
package initialises it to 0 in reprolib/learners/agent.py)."""
import sys
import torch
import reprolib
from reprolib.learners import agent

preset, value = sys.argv[1], float(sys.argv[2])
orig = agent.ActorCritic.__init__
def init(self, *a, **k):
    orig(self, *a, **k)
    if self.log_std is not None:
        with torch.no_grad():
            self.log_std.fill_(value)
agent.ActorCritic.__init__ = init
reprolib.train("dppo", profile="quick", seed=0, scenario=preset, out=f"runs/dppo-{preset}-logstd{value:g}")
