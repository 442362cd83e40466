# Minimal safetensors reader (numpy) and rotation helpers for the analysis scripts.
import json, struct, numpy as np
def load(p):
    b=open(p,'rb').read(); n=struct.unpack('<Q',b[:8])[0]; h=json.loads(b[8:8+n]); out={}
    for k,v in h.items():
        if k=='__metadata__': continue
        s,e=v['data_offsets']; dt={'F32':np.float32,'I64':np.int64,'I32':np.int32}[v['dtype']]
        out[k]=np.frombuffer(b[8+n+s:8+n+e],dtype=dt).reshape(v['shape'])
    return out

def rot(r6):
    """6D rotations [..., 6] (the frame layout's two columns) -> matrices [N, 3, 3] (Gram-Schmidt)."""
    a=r6.reshape(-1,3,2); a1=a[:,:,0]; a2=a[:,:,1]
    b1=a1/np.linalg.norm(a1,axis=1,keepdims=True); b2=a2-(b1*a2).sum(1,keepdims=True)*b1
    b2/=np.linalg.norm(b2,axis=1,keepdims=True); b3=np.cross(b1,b2); return np.stack([b1,b2,b3],-1)
def geo(A,B):
    """Geodesic angle (degrees) between rotation matrices [N, 3, 3]."""
    c=(np.einsum('nij,nij->n',A,B)-1)/2; return np.degrees(np.arccos(np.clip(c,-1,1)))
def test_sequences(R, D, limit=None):
    """(manifest row, true frames, decoded frames) of each test sequence: truth from dataset D,
    the decoded copy from dataset R (first `limit` only, when given)."""
    rows=[json.loads(l) for l in open(D+'/manifest.jsonl') if '"test"' in l][:limit]
    for r in rows:
        yield r, load(D+'/seq/%s.safetensors'%r['id'])['frames'], load(R+'/seq/%s.safetensors'%r['id'])['frames']
