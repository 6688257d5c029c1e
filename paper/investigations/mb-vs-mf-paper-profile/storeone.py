"""One paper-profile store run with method overrides into a separate store (issue 16).

usage: python storeone.py ROOT METHOD SEED PRESET [field=json ...]
"""
import json, sys
from reprolib.experiments.grid import RunSpec
from reprolib.experiments.store import RunStore
from reprolib.experiments.execute import run_specs
def main():
    root, method, seed, preset = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4]
    over = {k: json.loads(v) for k, v in (kv.split("=", 1) for kv in sys.argv[5:])}
    spec = RunSpec.make(method, seed, scenario=preset, profile="paper", method_overrides=over)
    print(spec, flush=True)
    print(run_specs([spec], RunStore(root), jobs=1, progress=False), flush=True)


if __name__ == "__main__":
    main()
