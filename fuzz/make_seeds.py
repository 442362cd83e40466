#!/usr/bin/python3
"""Writes the fuzz targets' valid seeds, tests/fuzz/<reader>/valid_*, from the repository's own
files: the shipped models, the prompt templates, the WebXR hand asset, a dataset made by
`hoigpt data synth` (default data/default) and the token corpus `make demo` writes (out/demo). Each seed is cut small (a few windows, a few
sequences), so the fuzzer mutates files of the real layout quickly. Needs Debian's python3-numpy.

    /usr/bin/python3 fuzz/make_seeds.py [--data data/default] [--assets ~/.cache/hoigpt/assets]
"""
import argparse
import io
import json
import os
import pickle
import struct
import sys
import types
import zipfile

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SEP = b"\n=====\n"  # fuzz/readers.h kPartSeparator


def out(reader, name, data):
    d = os.path.join(ROOT, "tests", "fuzz", reader)
    os.makedirs(d, exist_ok=True)
    with open(os.path.join(d, name), "wb") as f:
        f.write(data if isinstance(data, bytes) else data.encode())


def read(path):
    with open(path, "rb") as f:
        return f.read()


DTYPES = {"F32": np.float32, "F64": np.float64, "I64": np.int64, "I32": np.int32, "U8": np.uint8}


def st_read(path):
    b = read(path)
    n = struct.unpack("<Q", b[:8])[0]
    header = json.loads(b[8:8 + n])
    meta = header.pop("__metadata__", {})
    tensors = {}
    for k, v in header.items():
        a, e = v["data_offsets"]
        tensors[k] = np.frombuffer(b[8 + n + a:8 + n + e], DTYPES[v["dtype"]]).reshape(v["shape"])
    return tensors, meta


def st_bytes(tensors, meta=None):
    names = {np.dtype(v): k for k, v in DTYPES.items()}
    header, blobs, at = {}, [], 0
    if meta:
        header["__metadata__"] = meta
    for k in sorted(tensors):
        a = np.ascontiguousarray(tensors[k])
        raw = a.tobytes()
        header[k] = {"dtype": names[a.dtype], "shape": list(a.shape), "data_offsets": [at, at + len(raw)]}
        blobs.append(raw)
        at += len(raw)
    h = json.dumps(header, separators=(",", ":")).encode()
    h += b" " * (-len(h) % 8)
    return struct.pack("<Q", len(h)) + h + b"".join(blobs)


def npy_bytes(a):
    f = io.BytesIO()
    np.save(f, a)
    return f.getvalue()


def first_lines(path, n):
    with open(path, "rb") as f:
        return b"".join(f.readline() for _ in range(n))


def stand_in(name, cls):
    """A class pickled under another module's name (MANO's chumpy and scipy objects)."""
    parts = name.split(".")
    for i in range(1, len(parts) + 1):
        sys.modules.setdefault(".".join(parts[:i]), types.ModuleType(".".join(parts[:i])))
    c = type(cls, (object,), {})
    c.__module__, c.__qualname__ = name, cls
    setattr(sys.modules[name], cls, c)
    return c


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", default=os.path.join(ROOT, "data", "default"))
    ap.add_argument("--assets", default=os.environ.get("HOIGPT_ASSETS", os.path.expanduser("~/.cache/hoigpt/assets")))
    a = ap.parse_args()
    model = os.path.join(ROOT, "models", "hoigpt-small")

    out("safetensors", "valid_small.safetensors",
        st_bytes({"a": np.arange(6, dtype=np.float32).reshape(2, 3), "b": np.arange(4, dtype=np.int64)}, {"k": "v"}))

    # A sequence of 8 frames, a manifest of 3 lines.
    seq_path = os.path.join(a.data, "seq", "test_000000.safetensors")
    t, meta = st_read(seq_path)
    out("sequence", "valid_8_frames.safetensors", st_bytes({"frames": t["frames"][:8], "origin": t["origin"]}, meta))
    out("manifest", "valid_3_lines.jsonl", first_lines(os.path.join(a.data, "manifest.jsonl"), 3))

    # The LM corpus's test split cut to its first 2 sequences.
    corpus = os.path.join(a.data, "lm-corpus")
    split_dir = next(os.path.join(corpus, d) for d in sorted(os.listdir(corpus))
                     if os.path.exists(os.path.join(corpus, d, "test.safetensors")))
    t, meta = st_read(os.path.join(split_dir, "test.safetensors"))
    cut = {}
    for k in ["codes", "head", "prefix", "tail"]:
        off = t[k + "_offsets"][:3]
        cut[k], cut[k + "_offsets"] = t[k][:off[-1]], off
    meta["tokenizer"] = "models/hoigpt-small/tokenizer"
    out("task_corpus", "valid_2_sequences", st_bytes(cut, meta) + SEP + first_lines(os.path.join(split_dir, "test.jsonl"), 2))

    # A tokenizer corpus (`hoigpt tokenizer encode`, as `make demo` writes it) cut to 3 sequences.
    tok_dir = os.path.join(ROOT, "out", "demo", "tokens")
    t, meta = st_read(os.path.join(tok_dir, "tokens.safetensors"))
    off = t["offsets"][:4]
    tok = {"ids": t["ids"][:off[-1]], "offsets": off, "n_frames": t["n_frames"][:3], "origin": t["origin"][:3]}
    out("token_corpus", "valid_3_sequences", st_bytes(tok, meta) + SEP + first_lines(os.path.join(tok_dir, "tokens.jsonl"), 3))

    out("tokenizer_config", "valid_small.json", read(os.path.join(model, "tokenizer", "config.json")))
    out("evaluator_config", "valid_small.json", read(os.path.join(ROOT, "models", "evaluator-small", "config.json")))
    out("t5_config", "valid_mini.json", read(os.path.join(model, "lm", "config.json")))

    # A tiny T5 (fuzz/readers.cpp's fixed config: d_model 8, d_ff 16, 2 heads of 4, one layer each, 16 tokens) in one shard.
    rng = np.random.default_rng(0)
    w = {"shared.weight": (16, 8), "lm_head.weight": (16, 8), "encoder.final_layer_norm.weight": (8,),
         "decoder.final_layer_norm.weight": (8,)}
    for side, layers in [("encoder", ["SelfAttention"]), ("decoder", ["SelfAttention", "EncDecAttention"])]:
        p = f"{side}.block.0.layer."
        for i, att in enumerate(layers):
            for m in "qkvo":
                w[f"{p}{i}.{att}.{m}.weight"] = (8, 8)
            w[f"{p}{i}.layer_norm.weight"] = (8,)
        w[f"{p}0.SelfAttention.relative_attention_bias.weight"] = (32, 2)
        f = len(layers)
        w[f"{p}{f}.DenseReluDense.wi_0.weight"] = (16, 8)
        w[f"{p}{f}.DenseReluDense.wi_1.weight"] = (16, 8)
        w[f"{p}{f}.DenseReluDense.wo.weight"] = (8, 16)
        w[f"{p}{f}.layer_norm.weight"] = (8,)
    shard = {k: rng.standard_normal(s).astype(np.float32) for k, s in w.items()}
    index = {"metadata": {"total_size": sum(v.nbytes for v in shard.values())},
             "weight_map": {k: "model-00001-of-00001.safetensors" for k in sorted(shard)}}
    out("t5_index", "valid_tiny", json.dumps(index, indent=1).encode() + SEP + st_bytes(shard, {"format": "pt"}))

    out("spiece", "valid_mini.model", read(os.path.join(model, "lm", "spiece.model")))
    out("hand_gltf", "valid_right.glb", read(os.path.join(a.assets, "hand", "right.glb")))
    out("hoi_text", "valid_two_windows.txt", "<hoi> <hand_12> <hand_507> <obj_3> <hand_8191> <hand_0> <obj_511> </hoi>")
    out("hoi_text", "masked_prompt.txt", "<hoi> <hand_1> <hand_2> <obj_3> <hoi_mask> <hoi_mask> <hoi_mask> </hoi>")
    out("templates", "valid_builtin.json", read(os.path.join(ROOT, "src", "hoi", "tasks", "templates.json")))

    out("npy", "valid_f4.npy", npy_bytes(np.arange(6, dtype="<f4").reshape(2, 3)))
    out("npy", "valid_fortran_f8.npy", npy_bytes(np.asfortranarray(np.arange(6, dtype="<f8").reshape(2, 3))))
    out("npy", "valid_dict.npy", npy_bytes(np.array({"trans": np.zeros((2, 3), np.float32), "n": 2}, dtype=object)))
    z = io.BytesIO()
    with zipfile.ZipFile(z, "w") as zf:
        zf.writestr("a.npy", npy_bytes(np.arange(4, dtype="<i8")))
        zf.writestr(zipfile.ZipInfo("b.npy"), npy_bytes(np.ones((2, 2), "<f4")), compress_type=zipfile.ZIP_DEFLATED)
    out("npz", "valid_two_arrays.npz", z.getvalue())
    for proto in (0, 2, 4):
        out("pickle", f"valid_p{proto}.pkl", pickle.dumps(
            {"name": "mug", "frames": [1, 2.5, None, True], "pose": np.arange(6, dtype=np.float32).reshape(2, 3),
             "nested": {"t": (1, "x"), "b": b"\x00\x01"}}, protocol=proto))

    # MANO's layout with tiny arrays: chumpy and scipy.sparse objects through stand-in classes.
    Ch, Csc = stand_in("chumpy.ch", "Ch"), stand_in("scipy.sparse.csc", "csc_matrix")
    V = 8
    m = {"v_template": rng.standard_normal((V, 3)), "posedirs": rng.standard_normal((V, 3, 135)) * 0.01,
         "weights": np.full((V, 16), 1 / 16), "hands_components": np.eye(45)[:4], "hands_mean": np.zeros(45),
         "kintree_table": np.array([[4294967295] + list(range(15)), list(range(16))], np.int64),
         "f": np.array([[0, 1, 2], [2, 3, 4]], np.uint32), "bs_style": "lbs"}
    s = Ch()
    s.x, s._dirty_vars = rng.standard_normal((V, 3, 10)), set()
    m["shapedirs"] = s
    j = Csc()
    j.data, j.indices, j.indptr = np.ones(V), np.arange(V, dtype=np.int32), np.arange(V + 1, dtype=np.int32)
    j._shape, j.maxprint = (16, V), 50
    m["J_regressor"] = j
    out("mano_pickle", "valid_tiny.pkl", pickle.dumps(m, protocol=2))
    # Column pointers that run past the data before they decrease (an overflow CI's fuzzing found).
    j.indptr = np.array([0, V + 1000] + list(range(2, V + 1)), np.int32)
    out("mano_pickle", "crash_indptr_past_data.pkl", pickle.dumps(m, protocol=2))

    out("mesh_obj", "valid_tetrahedron.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n")
    out("mesh_obj", "valid_corners_and_polygons.obj",  # v/vt/vn corners, negative indices, a concave hexagon
        "# comment\nmtllib x.mtl\no part\nv 0 0 0\nv 2 0 0\nv 2 1 0\nv 1 1 0\nv 1 2 0\nv 0 2 \\\n 0\n"
        "vt 0 0\nvn 0 0 1\ns off\nf 1/1/1 2/1/1 3/1/1 4//1 5 6\nf -6 -4 -3\nl 1 2\np 3\n")
    ply_box = "".join(f"{x} {y} {z}\n" for z in (0, 1) for y in (0, 1) for x in (0, 1))
    out("mesh_ply", "valid_ascii_box.ply",
        "ply\nformat ascii 1.0\ncomment a unit box\nelement vertex 8\nproperty float x\nproperty float y\n"
        "property float z\nelement face 6\nproperty list uchar int vertex_indices\nend_header\n" + ply_box +
        "4 0 4 6 2\n4 1 3 7 5\n4 0 1 5 4\n4 2 6 7 3\n4 0 2 3 1\n4 4 5 7 6\n")
    tet = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], np.float32)
    faces = [[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]
    for order, fmt in (("<", "binary_little_endian"), (">", "binary_big_endian")):
        body = tet.astype(order + "f4").tobytes() + b"".join(
            bytes([3]) + np.array(f, order + "i4").tobytes() for f in faces)
        out("mesh_ply", f"valid_{fmt}.ply", ("ply\nformat " + fmt + " 1.0\nelement vertex 4\nproperty float x\n"
            "property float y\nproperty float z\nelement face 4\nproperty list uchar int vertex_indices\n"
            "end_header\n").encode() + body)
    out("mesh_json", "valid_triangle.json", json.dumps({"positions": [[0, 0, 0], [1, 0, 0], [0, 1, 0]], "cells": [[0, 1, 2]]}))
    t, meta = st_read(os.path.join(a.data, "objects", "mug.safetensors"))
    out("object_file", "valid_dataset_record.safetensors", st_bytes({k: v[:64] for k, v in t.items()}, meta))
    out("generated_text", "valid_two.jsonl", '{"id": "test_000000", "text": "The right hand grasps the mug."}\n'
                                             '{"id": "test_000001", "text": "A hand reaches toward the cup."}\n')


if __name__ == "__main__":
    main()
