# How well decoded or generated folders reproduce the test split's articulation: over the test
# sequences whose articulation sweeps by more than 0.2 rad (a lid or scissors opening), how many
# sweep in each folder, the mean absolute angle error (degrees) on those sequences' frames, and
# the largest decoded angle; then the mean error over every frame of every articulated sequence.
# Only folders that decode the test sequences themselves (reconstructions, hand generation) have
# frame-aligned errors; a text -> HOI folder is judged by its sweep count alone.
# usage: python3 scripts/analysis/articulation.py DATA_DIR NAME=FOLDER ...
#   e.g. python3 scripts/analysis/articulation.py data/default recon=REC
import sys, json, numpy as np
from st import load

D, folders = sys.argv[1], [a.split('=', 1) for a in sys.argv[2:]]
rows = [json.loads(l) for l in open(D + '/manifest.jsonl') if '"test"' in l]
SWEEP_RAD = 0.2
angle = lambda path, i: load(path + '/seq/%s.safetensors' % i)['frames'][:, 198].astype(np.float64)
truth = {r['id']: angle(D, r['id']) for r in rows}
moving = [i for i, a in truth.items() if a.max() - a.min() > SWEEP_RAD]
articulated = [i for i, a in truth.items() if a.max() > 1e-6]
print('%d test sequences sweep an articulation (%d articulated objects)' % (len(moving), len(articulated)))
print('%-12s %8s %14s %12s %16s' % ('folder', 'sweeps', 'error on them', 'largest', 'error, all art.'))
for name, path in folders:
    got = {i: angle(path, i) for i in truth}
    sweeps = sum(a.max() - a.min() > SWEEP_RAD for a in (got[i] for i in moving))
    def err(ids):
        e = [np.abs(got[i][:len(truth[i])] - truth[i][:len(got[i])]) for i in ids]
        return np.degrees(np.concatenate(e).mean())
    print('%-12s %8d %12.1f deg %10.2f rad %13.1f deg' % (name, sweeps, err(moving), max(got[i].max() for i in moving), err(articulated)))
