# Memoryless-quantiser bound: k-means on the held object's orientation (first frame of each 4-frame
# window, 9-d rotation matrix, chordal distance) fitted on train windows, angle error on test windows.
# usage: python3 scripts/analysis/sobound.py [DATA_DIR]
import json, sys, numpy as np
from st import load
D=sys.argv[1] if len(sys.argv) > 1 else 'data/default'
def rot(r6):
    a=r6.reshape(-1,3,2); a1=a[:,:,0]; a2=a[:,:,1]
    b1=a1/np.linalg.norm(a1,axis=1,keepdims=True); b2=a2-(b1*a2).sum(1,keepdims=True)*b1
    b2/=np.linalg.norm(b2,axis=1,keepdims=True); b3=np.cross(b1,b2); return np.stack([b1,b2,b3],-1)
def windows(split, limit):
    out=[]; rows=[json.loads(l) for l in open(D+'/manifest.jsonl') if '"%s"'%split in l][:limit]
    for r in rows:
        g=load(D+'/seq/%s.safetensors'%r['id'])['frames']; R=rot(g[:,199:205])
        for h in r['held']:
            for t in range((h['start']+3)//4*4, h['end'], 4): out.append(R[t].reshape(9))
    return np.array(out)
tr=windows('train',2000); te=windows('test',500); print('windows', len(tr), len(te))
rng=np.random.default_rng(0)
def ang(a,b):
    c=(a.reshape(-1,3,3)*b.reshape(-1,3,3)).sum((1,2)); return np.degrees(np.arccos(np.clip((c-1)/2,-1,1)))
for K in (512,2048,8192):
    C=tr[rng.choice(len(tr),K,replace=False)].copy()
    for it in range(15):
        d=(tr**2).sum(1)[:,None]-2*tr@C.T+(C**2).sum(1)[None]; a=d.argmin(1)
        for k in range(K):
            m=a==k
            if m.any(): C[k]=tr[m].mean(0)
    d=(te**2).sum(1)[:,None]-2*te@C.T+(C**2).sum(1)[None]; a=d.argmin(1)
    print(K, 'test angle error mean %.1f deg, median %.1f'%(ang(te,C[a]).mean(), np.median(ang(te,C[a]))))
