# Where the hand error sits by rotation: on the test split of a decoded dataset, the wrist's
# (global) rotation error in degrees (mean, median, 90th percentile; held and free hand-frames
# apart), the wrist translation error (mm), the object's rotation error, and each of the 15
# finger joints' rotation error (MANO order, docs/formats.md).
# usage: python3 scripts/analysis/rotations.py DECODED_DATASET [DATA_DIR [MAX_SEQUENCES]]
#   (DECODED_DATASET: `hoigpt tokenizer encode --split test` then `tokenizer decode`)
import sys, numpy as np
from st import test_sequences, rot, geo
R=sys.argv[1]; D=sys.argv[2] if len(sys.argv) > 2 else 'data/default'
N=int(sys.argv[3]) if len(sys.argv) > 3 else 10**9
W=[];T=[];Fj=[];H=[];O=[]
for r, g, p in test_sequences(R, D, N):
    n=len(g)
    for side,o in (('left',0),('right',99)):
        held=np.zeros(n,bool)
        for h in r['held']:
            if side in h['hands']: held[h['start']:h['end']]=True
        H+=list(held)
        W+=list(geo(rot(g[:,o:o+6]),rot(p[:,o:o+6])))
        T+=list(np.linalg.norm(g[:,o+96:o+99]-p[:,o+96:o+99],axis=1)*1000)
        Fj.append(geo(rot(g[:,o+6:o+96].reshape(-1,6)),rot(p[:,o+6:o+96].reshape(-1,6))).reshape(-1,15))
    O+=list(geo(rot(g[:,199:205]),rot(p[:,199:205])))
W=np.array(W);H=np.array(H);Fj=np.concatenate(Fj)
print('wrist rot deg mean %.2f median %.2f p90 %.2f | held %.2f free %.2f'%(W.mean(),np.median(W),np.percentile(W,90),W[H].mean(),W[~H].mean()))
print('wrist trans mm mean %.2f ; object rot %.2f'%(np.mean(T),np.mean(O)))
print('finger joint deg mean %.2f; per joint'%Fj.mean(), np.round(Fj.mean(0),1))
