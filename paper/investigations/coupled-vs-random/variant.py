"""dppo quick seed 0 with method overrides: python variant.py PRESET NAME '{"ppo__adam_eps": 1e-8}' (run in runs/NAME)."""
import sys, json
import reprolib
preset, name, over = sys.argv[1], sys.argv[2], json.loads(sys.argv[3])
reprolib.train("dppo", profile="quick", seed=0, scenario=preset, method_overrides=over,
               out=f"runs/{name}")
