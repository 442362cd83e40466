# Would a rigid grasp help the held hands? On the test split's held spans (the truth's), each
# decoded hand is re-posed as the *decoded* object's pose composed with the span's mean decoded
# hand-in-object pose, and both versions are measured against the truth: wrist rotation error
# ('rot_dec', 'rot_lock', deg), wrist translation error ('tr_dec', 'tr_lock', mm), and the decoded
# object's rotation and translation error on those frames ('objrot', 'objtr').
# usage: python3 scripts/analysis/held_lock.py DECODED_DATASET [DATA_DIR]
import sys, numpy as np
from st import test_sequences, rot, geo
R=sys.argv[1]; D=sys.argv[2] if len(sys.argv) > 2 else 'data/default'
def proj(M):
    u,s,vt=np.linalg.svd(M); d=np.sign(np.linalg.det(u@vt)); u[:,-1]*=d; return u@vt
E={k:[] for k in ('rot_dec','rot_lock','tr_dec','tr_lock','objrot','objtr')}
for r, g, p in test_sequences(R, D):
    Rog=rot(g[:,199:205]); Rop=rot(p[:,199:205]); tog=g[:,205:208]; top=p[:,205:208]
    for h in r['held']:
        s,e=h['start'],h['end']
        for side in h['hands']:
            o={'left':0,'right':99}[side]
            Rhg=rot(g[s:e,o:o+6]); Rhp=rot(p[s:e,o:o+6]); thg=g[s:e,o+96:o+99]; thp=p[s:e,o+96:o+99]
            relR=np.einsum('tji,tjk->tik',Rop[s:e],Rhp); relt=np.einsum('tji,tj->ti',Rop[s:e],thp-top[s:e])
            mR=proj(relR.mean(0)); mt=relt.mean(0)
            lockR=np.einsum('tij,jk->tik',Rop[s:e],mR); lockt=np.einsum('tij,j->ti',Rop[s:e],mt)+top[s:e]
            E['rot_dec']+=list(geo(Rhp,Rhg)); E['rot_lock']+=list(geo(lockR,Rhg))
            E['tr_dec']+=list(np.linalg.norm(thp-thg,axis=1)*1000); E['tr_lock']+=list(np.linalg.norm(lockt-thg,axis=1)*1000)
            E['objrot']+=list(geo(Rop[s:e],Rog[s:e])); E['objtr']+=list(np.linalg.norm(top[s:e]-tog[s:e],axis=1)*1000)
for k,v in E.items(): print(k, '%.2f'%np.mean(v))
