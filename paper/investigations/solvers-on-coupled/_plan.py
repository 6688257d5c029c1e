"""The quick-profile SCA plan of the coupled preset, as the run store keeps it (shared by the scripts here)."""
import sys

import numpy as np

from reprolib.experiments import RunStore
from reprolib.experiments.grid import specs
from reprolib.system import objective


def quick_sca_plan() -> objective.Plan:
    """The shared plan of `sca` on `coupled` at the quick profile (in the ignored paper/results/.plans/); exits
    naming the command that computes it if it is not there."""
    spec = next(s for s in specs("tab:sota", "quick", "coupled") if s.method == "sca" and s.seed == 0)
    path = RunStore().plan_path(spec) / "plan.npz"
    if not path.exists():
        sys.exit(f"no plan at {path}: compute it with reprolib runs run --profile quick --only tab:sota --method sca")
    with np.load(path) as z:
        return objective.Plan(**{k: z[k] for k in z.files})
