# The wrist error by sequence length: on the test split of a decoded dataset, per length group,
# the sequences, frames, the held share (hand-frames inside the manifest's `held` spans) and the
# mean wrist translation error (mm) of both hands per frame.
# usage: python3 scripts/analysis/by_length.py DECODED_DATASET [DATA_DIR]
#   (DECODED_DATASET: `hoigpt tokenizer encode --split test` then `tokenizer decode`)
import sys, numpy as np
from st import test_sequences
R=sys.argv[1]; D=sys.argv[2] if len(sys.argv) > 2 else 'data/default'
edges=[0,48,64,100,150,10**9]
G=[{'n':0,'err':[],'held':0} for _ in edges[:-1]]
for r, g, p in test_sequences(R, D):
    n=len(g); k=max(i for i in range(len(edges)-1) if n>=edges[i])
    e=[np.linalg.norm(g[:,o+96:o+99]-p[:,o+96:o+99],axis=1)*1000 for o in (0,99)]
    G[k]['n']+=1; G[k]['err'].append((e[0]+e[1])/2)
    G[k]['held']+=sum((h['end']-h['start'])*len(h['hands']) for h in r['held'])
for i,x in enumerate(G):
    if not x['n']: continue
    c=np.concatenate(x['err'])
    span='%3d-%3d'%(edges[i],edges[i+1]-1) if edges[i+1]<10**9 else '%3d+   '%edges[i]
    print('length %s: %3d sequences, %5d frames, held share %.0f%%, wrist error %.2f mm'%(
        span,x['n'],len(c),100*x['held']/(2*len(c)),c.mean()))
