# Where generated motion differs from the real test split: per-sequence motion features (wrist
# speed mean and 90th percentile, wrist acceleration, finger-pose rate, object speed and rotation
# rate, articulation sweeps) averaged over the split for the truth and each generated folder, and,
# given evaluator embeddings (`hoigpt eval embed`), how far each folder's mean embedding sits from
# the truth's (FID's mean term) and along which direction, per object and per first action.
# usage: python3 scripts/analysis/fid_gap.py DATA_DIR NAME=GEN_DIR[:EMB.safetensors] ... [--real-emb EMB]
#   e.g. python3 scripts/analysis/fid_gap.py data/default gen=GEN:GEN.emb recon=REC:REC.emb --real-emb TEST.emb
import sys, json, numpy as np
from collections import defaultdict
from st import load

args = sys.argv[1:]
real_emb = None
if '--real-emb' in args:
    k = args.index('--real-emb'); real_emb = load(args[k + 1])['motion']; del args[k:k + 2]
D = args[0]
folders = []
for a in args[1:]:
    name, rest = a.split('=', 1)
    path, emb = (rest.split(':', 1) + [None])[:2]
    folders.append((name, path, emb))
rows = [json.loads(l) for l in open(D + '/manifest.jsonl') if '"test"' in l]
FPS = 20.0
SWEEP_RAD = 0.2  # an articulation that moves by more than this within the sequence

def features(f):
    f = f.astype(np.float64); r = {}
    for s, o in (('left', 0), ('right', 99)):
        w = f[:, o + 96:o + 99]; v = np.linalg.norm(np.diff(w, axis=0), axis=1) * FPS
        r[s + ' wrist speed mean (m/s)'] = v.mean()
        r[s + ' wrist speed p90 (m/s)'] = np.quantile(v, 0.9)
        r[s + ' wrist acceleration (m/s2)'] = np.linalg.norm(np.diff(w, 2, axis=0), axis=1).mean() * FPS * FPS if len(w) > 2 else 0
        r[s + ' finger 6D rate (1/s)'] = np.abs(np.diff(f[:, o + 6:o + 96], axis=0)).mean() * FPS
    ot = f[:, 205:208]
    r['object speed mean (m/s)'] = (np.linalg.norm(np.diff(ot, axis=0), axis=1) * FPS).mean()
    r['object 6D rate (1/s)'] = np.abs(np.diff(f[:, 199:205], axis=0)).mean() * FPS
    a = f[:, 198]; r['articulation sweeps'] = float(a.max() - a.min() > SWEEP_RAD)
    return r

def table(path):
    F = [features(load(path + '/seq/%s.safetensors' % r['id'])['frames']) for r in rows]
    return {k: np.array([x[k] for x in F]) for k in F[0]}

T = table(D)
G = [(n, table(p)) for n, p, _ in folders]
print('%-30s %10s' % ('feature (test split means)', 'truth') + ''.join('%12s' % n for n, _ in G))
for k in T:
    agg = np.sum if k == 'articulation sweeps' else np.mean
    print('%-30s %10.4g' % (k, agg(T[k])) + ''.join('%12.4g' % agg(g[k]) for _, g in G))

if real_emb is not None:
    for name, _, emb in folders:
        if not emb: continue
        E = load(emb)['motion']; d = real_emb.mean(0) - E.mean(0); u = d / np.linalg.norm(d)
        pt, pg = real_emb @ u, E @ u
        print('\n%s: FID mean term |mu_real - mu_gen|^2 = %.4f; along its direction the truth sits at %.3f '
              '(sd %.3f), the generations at %.3f (sd %.3f)' % (name, (d ** 2).sum(), pt.mean(), pt.std(), pg.mean(), pg.std()))
        for label, key in (('object', lambda r: r['object']), ('first action', lambda r: r['actions'][0]['name'])):
            g = defaultdict(list)
            for i, r in enumerate(rows): g[key(r)].append(i)
            cells = sorted(((k, np.array(ix)) for k, ix in g.items()), key=lambda x: -len(x[1]))
            print('  shift along it by %s: ' % label + ', '.join('%s %.2f' % (k, (pt[ix] - pg[ix]).mean()) for k, ix in cells))
