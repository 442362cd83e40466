# Held-hand error against an oracle: on the test split's held spans, the decoded wrist error
# ('dec') next to the error of the true grasp (wrist in the true object's frame) carried by the
# *decoded* object pose, per frame ('oracle_frame') and averaged over the span ('oracle_span'),
# and the decoded object's translation (mm) and rotation (deg) error on those frames.
# usage: python3 scripts/analysis/oracle.py DECODED_DATASET [DATA_DIR]
#   (DECODED_DATASET: `hoigpt tokenizer encode --split test` then `tokenizer decode`)
import sys, numpy as np
from st import test_sequences, rot
R=sys.argv[1]; D=sys.argv[2] if len(sys.argv) > 2 else 'data/default'
E={'dec':[],'oracle_frame':[],'oracle_span':[],'obj':[],'objrot':[]}
for r, g, p in test_sequences(R, D):
    Rg=rot(g[:,199:205]); Rp=rot(p[:,199:205]); tg=g[:,205:208]; tp=p[:,205:208]
    for h in r['held']:
        s,e=h['start'],h['end']
        for side in h['hands']:
            o={'left':0,'right':99}[side]+96
            th=g[s:e,o:o+3]
            rel=np.einsum('tji,tj->ti',Rg[s:e],th-tg[s:e])
            comp=np.einsum('tij,tj->ti',Rp[s:e],rel)+tp[s:e]
            comp2=np.einsum('tij,j->ti',Rp[s:e],rel.mean(0))+tp[s:e]
            E['dec']+=list(np.linalg.norm(p[s:e,o:o+3]-th,axis=1))
            E['oracle_frame']+=list(np.linalg.norm(comp-th,axis=1))
            E['oracle_span']+=list(np.linalg.norm(comp2-th,axis=1))
            E['obj']+=list(np.linalg.norm(tp[s:e]-tg[s:e],axis=1))
            c=np.einsum('tij,tij->t',Rg[s:e],Rp[s:e]); E['objrot']+=list(np.degrees(np.arccos(np.clip((c-1)/2,-1,1))))
for k,v in E.items(): print(k, len(v), '%.1f'%(np.mean(v)*(1 if k=='objrot' else 1000)))
