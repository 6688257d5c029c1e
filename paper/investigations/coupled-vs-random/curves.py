"""Training return in 20-episode blocks of the committed dppo seed-0 runs and of the runs under RUNS."""
import pandas as pd, sys, glob, json
def blocks(r, w=20): return " ".join(f"{r[i:i+w].mean():.0f}" for i in range(0, len(r), w))
ref = {}
for d in glob.glob('paper/results/quick/*/*/'):
    j = json.load(open(d + 'run.json'))
    if j['spec']['method'] == 'dppo' and j['spec']['seed'] == 0:
        ref[j['spec']['scenario']] = pd.read_csv(d + 'episodes.csv.gz')['return']
for k, r in ref.items(): print(f"committed dppo {k}: {blocks(r)}")
for d in sorted(glob.glob(sys.argv[1] + '/*/')):
    e = pd.read_csv(d + 'episodes.csv'); a = pd.read_csv(d + 'agents.csv')
    print(f"{d.split('/')[-2]} ({len(e)} ep): {blocks(e['return'])}; clipfrac {a.clipfrac.mean():.3f} kl {a.approx_kl.mean():.4f}")
