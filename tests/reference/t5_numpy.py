#!/usr/bin/python3
"""Independent NumPy reference of the T5 encoder-decoder forward pass (T5ForConditionalGeneration).

It reads a Hugging Face style model folder (config.json + model.safetensors, or shards listed in
model.safetensors.index.json) and computes decoder logits in float64. It uses nothing but NumPy and
the standard library, so it shares no code with the C++ model it checks.

Sub-commands:
  forward  --model DIR --encoder-ids 1,2,3 --decoder-ids 0,5 [--encoder-mask 1,1,0]
           prints {"shape": [n_dec, vocab], "logits": [[...], ...]}
  make     --out DIR --seed S [size options]   writes a random model folder in the HF layout
  buckets  --bidirectional 0|1 --buckets 32 --max-distance 128 --positions -1,1,40
           prints the relative-position bucket of each relative position (key - query)
  selftest runs checks of the reference that need no other program
"""

import argparse
import json
import math
import os
import struct
import sys
import tempfile

import numpy as np


class ModelError(Exception):
    """A model folder that cannot be read; the message names the file."""


# ---------------------------------------------------------------------------------------------
# safetensors

_NP_DTYPES = {
    "F64": np.dtype("<f8"), "F32": np.dtype("<f4"), "F16": np.dtype("<f2"),
    "I64": np.dtype("<i8"), "I32": np.dtype("<i4"), "I16": np.dtype("<i2"), "I8": np.dtype("i1"),
    "U8": np.dtype("u1"), "BOOL": np.dtype("?"),
}


def read_safetensors(path):
    """Returns {name: float64 array} for every tensor of the file (integer tensors kept as is)."""
    try:
        with open(path, "rb") as f:
            blob = f.read()
    except OSError as e:
        raise ModelError(f"{path}: cannot read: {e.strerror}")
    if len(blob) < 8:
        raise ModelError(f"{path}: file of {len(blob)} bytes is too short for a safetensors header")
    (hlen,) = struct.unpack("<Q", blob[:8])
    if hlen > len(blob) - 8:
        raise ModelError(f"{path}: header length {hlen} runs past the end of the file ({len(blob)} bytes)")
    try:
        header = json.loads(blob[8:8 + hlen].decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ModelError(f"{path}: header is not valid JSON: {e}")
    if not isinstance(header, dict):
        raise ModelError(f"{path}: header is not a JSON object")
    data = memoryview(blob)[8 + hlen:]
    out = {}
    for name, info in header.items():
        if name == "__metadata__":
            continue
        try:
            dtype, shape, (begin, end) = info["dtype"], [int(s) for s in info["shape"]], info["data_offsets"]
        except (KeyError, TypeError, ValueError):
            raise ModelError(f"{path}: tensor {name}: malformed header entry {info!r}")
        count = int(np.prod(shape)) if shape else 1
        if not (0 <= begin <= end <= len(data)):
            raise ModelError(f"{path}: tensor {name}: data_offsets [{begin}, {end}] outside the "
                             f"{len(data)} data bytes (file truncated?)")
        raw = data[begin:end]
        if dtype == "BF16":
            if len(raw) != 2 * count:
                raise ModelError(f"{path}: tensor {name}: {len(raw)} bytes for {count} BF16 values")
            bits = np.frombuffer(raw, dtype="<u2").astype(np.uint32) << 16
            arr = bits.view(np.float32).astype(np.float64)
        elif dtype in _NP_DTYPES:
            npd = _NP_DTYPES[dtype]
            if len(raw) != npd.itemsize * count:
                raise ModelError(f"{path}: tensor {name}: {len(raw)} bytes for {count} {dtype} values")
            arr = np.frombuffer(raw, dtype=npd)
            arr = arr.astype(np.float64) if npd.kind == "f" else arr.copy()
        else:
            raise ModelError(f"{path}: tensor {name}: unsupported dtype {dtype}")
        out[name] = arr.reshape(shape)
    return out


def float32_to_bf16_bits(x):
    """Round-to-nearest-even float32 -> bfloat16, returned as uint16 bit patterns."""
    bits = np.ascontiguousarray(x, dtype=np.float32).view(np.uint32).astype(np.uint64)
    rounded = (bits + 0x7FFF + ((bits >> 16) & 1)) >> 16
    return rounded.astype(np.uint16)


def write_safetensors(path, tensors, dtype, metadata=None):
    """tensors: list of (name, array). dtype: F32, F16 or BF16 for every tensor."""
    header, chunks, offset = {}, [], 0
    if metadata:
        header["__metadata__"] = metadata
    for name, arr in tensors:
        if dtype == "BF16":
            raw = float32_to_bf16_bits(arr).astype("<u2").tobytes()
        elif dtype == "F16":
            raw = np.asarray(arr, dtype="<f2").tobytes()
        elif dtype == "F32":
            raw = np.asarray(arr, dtype="<f4").tobytes()
        else:
            raise ValueError(f"unsupported dtype {dtype}")
        header[name] = {"dtype": dtype, "shape": list(arr.shape), "data_offsets": [offset, offset + len(raw)]}
        chunks.append(raw)
        offset += len(raw)
    hbytes = json.dumps(header, separators=(",", ":")).encode("utf-8")
    hbytes += b" " * ((8 - len(hbytes) % 8) % 8)  # the data starts 8-byte aligned, as HF writes it
    with open(path, "wb") as f:
        f.write(struct.pack("<Q", len(hbytes)))
        f.write(hbytes)
        for c in chunks:
            f.write(c)
    return offset


# ---------------------------------------------------------------------------------------------
# model folder

def load_config(model_dir):
    path = os.path.join(model_dir, "config.json")
    try:
        with open(path) as f:
            cfg = json.load(f)
    except OSError as e:
        raise ModelError(f"{path}: cannot read: {e.strerror}")
    except json.JSONDecodeError as e:
        raise ModelError(f"{path}: not valid JSON: {e}")
    for key in ("vocab_size", "d_model", "d_kv", "d_ff", "num_layers", "num_heads"):
        if key not in cfg:
            raise ModelError(f"{path}: missing key {key}")
    c = {
        "vocab_size": int(cfg["vocab_size"]), "d_model": int(cfg["d_model"]), "d_kv": int(cfg["d_kv"]),
        "d_ff": int(cfg["d_ff"]), "num_layers": int(cfg["num_layers"]),
        "num_decoder_layers": int(cfg.get("num_decoder_layers") if cfg.get("num_decoder_layers") is not None
                                  else cfg["num_layers"]),
        "num_heads": int(cfg["num_heads"]),
        "num_buckets": int(cfg.get("relative_attention_num_buckets", 32)),
        "max_distance": int(cfg.get("relative_attention_max_distance", 128)),
        "eps": float(cfg.get("layer_norm_epsilon", 1e-6)),
        "tied": bool(cfg.get("tie_word_embeddings", True)),
    }
    proj = cfg.get("feed_forward_proj", "relu")
    parts = proj.split("-")
    if len(parts) > 2 or (len(parts) == 2 and parts[0] != "gated"):
        raise ModelError(f"{path}: feed_forward_proj {proj!r} is not 'ACT' or 'gated-ACT'")
    c["gated"] = parts[0] == "gated" and len(parts) == 2
    act = parts[-1]
    if proj == "gated-gelu":
        act = "gelu_new"  # as transformers' T5Config maps it
    # a stored dense_act_fn is what transformers ends up using (config kwargs are set last)
    act = cfg.get("dense_act_fn", act)
    if act not in _ACTS:
        raise ModelError(f"{path}: activation {act!r} not supported by the reference")
    c["act"] = act
    return c


def load_weights(model_dir):
    single = os.path.join(model_dir, "model.safetensors")
    index = os.path.join(model_dir, "model.safetensors.index.json")
    if os.path.exists(single):
        return read_safetensors(single)
    if os.path.exists(index):
        try:
            with open(index) as f:
                weight_map = json.load(f)["weight_map"]
        except (OSError, json.JSONDecodeError, KeyError, TypeError) as e:
            raise ModelError(f"{index}: cannot read the weight_map: {e}")
        weights = {}
        for shard in sorted(set(weight_map.values())):
            part = read_safetensors(os.path.join(model_dir, shard))
            weights.update({k: v for k, v in part.items() if weight_map.get(k) == shard})
        missing = [k for k in weight_map if k not in weights]
        if missing:
            raise ModelError(f"{index}: tensors listed but not found in their shard: {missing[:5]}")
        return weights
    raise ModelError(f"{model_dir}: neither model.safetensors nor model.safetensors.index.json")


class T5:
    def __init__(self, model_dir):
        self.cfg = load_config(model_dir)
        self.w = load_weights(model_dir)
        self.dir = model_dir
        c = self.cfg
        if "shared.weight" in self.w:
            self.shared = self.w["shared.weight"]
        elif "encoder.embed_tokens.weight" in self.w:
            self.shared = self.w["encoder.embed_tokens.weight"]
        else:
            raise ModelError(f"{model_dir}: no shared.weight (nor encoder.embed_tokens.weight)")
        self._check("shared", self.shared, (c["vocab_size"], c["d_model"]))
        if c["tied"]:
            self.lm_head = self.shared
        else:
            if "lm_head.weight" not in self.w:
                raise ModelError(f"{model_dir}: tie_word_embeddings is false but lm_head.weight is absent")
            self.lm_head = self.w["lm_head.weight"]
            self._check("lm_head.weight", self.lm_head, (c["vocab_size"], c["d_model"]))

    def _check(self, name, arr, shape):
        if tuple(arr.shape) != tuple(shape):
            raise ModelError(f"{self.dir}: {name} has shape {list(arr.shape)}, expected {list(shape)}")

    def get(self, name, shape):
        if name not in self.w:
            raise ModelError(f"{self.dir}: tensor {name} is missing")
        self._check(name, self.w[name], shape)
        return self.w[name]

    # --- building blocks -----------------------------------------------------------------------
    def rms_norm(self, x, name):
        weight = self.get(name, (self.cfg["d_model"],))
        variance = np.mean(x * x, axis=-1, keepdims=True)
        return x / np.sqrt(variance + self.cfg["eps"]) * weight

    def attention(self, x, kv, prefix, bias):
        """x: [q, d_model] queries, kv: [k, d_model] keys/values source, bias: [heads, q, k]."""
        c = self.cfg
        inner = c["num_heads"] * c["d_kv"]
        wq = self.get(prefix + ".q.weight", (inner, c["d_model"]))
        wk = self.get(prefix + ".k.weight", (inner, c["d_model"]))
        wv = self.get(prefix + ".v.weight", (inner, c["d_model"]))
        wo = self.get(prefix + ".o.weight", (c["d_model"], inner))
        h, d = c["num_heads"], c["d_kv"]
        q = (x @ wq.T).reshape(len(x), h, d).transpose(1, 0, 2)    # [h, q, d]
        k = (kv @ wk.T).reshape(len(kv), h, d).transpose(1, 0, 2)  # [h, k, d]
        v = (kv @ wv.T).reshape(len(kv), h, d).transpose(1, 0, 2)
        scores = q @ k.transpose(0, 2, 1) + bias                    # no 1/sqrt(d_kv) in T5
        scores = scores - scores.max(axis=-1, keepdims=True)
        p = np.exp(scores)
        p /= p.sum(axis=-1, keepdims=True)
        ctx = (p @ v).transpose(1, 0, 2).reshape(len(x), inner)
        return ctx @ wo.T

    def feed_forward(self, x, prefix):
        c = self.cfg
        act = _ACTS[c["act"]]
        wo = self.get(prefix + ".wo.weight", (c["d_model"], c["d_ff"]))
        if c["gated"]:
            w0 = self.get(prefix + ".wi_0.weight", (c["d_ff"], c["d_model"]))
            w1 = self.get(prefix + ".wi_1.weight", (c["d_ff"], c["d_model"]))
            hidden = act(x @ w0.T) * (x @ w1.T)
        else:
            wi = self.get(prefix + ".wi.weight", (c["d_ff"], c["d_model"]))
            hidden = act(x @ wi.T)
        return hidden @ wo.T

    def position_bias(self, stack, q_len, k_len, bidirectional):
        c = self.cfg
        table = self.get(f"{stack}.block.0.layer.0.SelfAttention.relative_attention_bias.weight",
                         (c["num_buckets"], c["num_heads"]))
        rel = np.arange(k_len)[None, :] - np.arange(q_len)[:, None]  # key - query
        buckets = relative_position_bucket(rel, bidirectional, c["num_buckets"], c["max_distance"])
        return table[buckets].transpose(2, 0, 1)  # [heads, q, k]

    # --- the model ----------------------------------------------------------------------------
    def encode(self, ids, mask=None):
        c = self.cfg
        x = self.shared[ids]
        n = len(ids)
        bias = self.position_bias("encoder", n, n, True)
        if mask is not None:
            bias = bias + np.where(np.asarray(mask)[None, None, :] > 0, 0.0, NEG)
        for i in range(c["num_layers"]):
            p = f"encoder.block.{i}"
            hn = self.rms_norm(x, p + ".layer.0.layer_norm.weight")
            x = x + self.attention(hn, hn, p + ".layer.0.SelfAttention", bias)
            hn = self.rms_norm(x, p + ".layer.1.layer_norm.weight")
            x = x + self.feed_forward(hn, p + ".layer.1.DenseReluDense")
        return self.rms_norm(x, "encoder.final_layer_norm.weight")

    def decode(self, ids, enc, enc_mask=None):
        c = self.cfg
        x = self.shared[ids]
        n = len(ids)
        causal = np.where(np.arange(n)[None, :] <= np.arange(n)[:, None], 0.0, NEG)
        self_bias = self.position_bias("decoder", n, n, False) + causal[None]
        cross_bias = np.zeros((c["num_heads"], n, len(enc)))
        if enc_mask is not None:
            cross_bias = cross_bias + np.where(np.asarray(enc_mask)[None, None, :] > 0, 0.0, NEG)
        for i in range(c["num_decoder_layers"]):
            p = f"decoder.block.{i}"
            hn = self.rms_norm(x, p + ".layer.0.layer_norm.weight")
            x = x + self.attention(hn, hn, p + ".layer.0.SelfAttention", self_bias)
            hn = self.rms_norm(x, p + ".layer.1.layer_norm.weight")
            x = x + self.attention(hn, enc, p + ".layer.1.EncDecAttention", cross_bias)
            hn = self.rms_norm(x, p + ".layer.2.layer_norm.weight")
            x = x + self.feed_forward(hn, p + ".layer.2.DenseReluDense")
        x = self.rms_norm(x, "decoder.final_layer_norm.weight")
        if c["tied"]:
            x = x * c["d_model"] ** -0.5
        return x @ self.lm_head.T

    def forward(self, enc_ids, dec_ids, enc_mask=None):
        V = self.cfg["vocab_size"]
        for name, ids in (("encoder", enc_ids), ("decoder", dec_ids)):
            if len(ids) == 0:
                raise ModelError(f"{name} ids are empty")
            bad = [i for i in ids if not 0 <= i < V]
            if bad:
                raise ModelError(f"{name} id {bad[0]} outside the vocabulary of {V}")
        if enc_mask is not None and len(enc_mask) != len(enc_ids):
            raise ModelError(f"encoder mask has {len(enc_mask)} entries for {len(enc_ids)} ids")
        enc = self.encode(np.asarray(enc_ids), enc_mask)
        return self.decode(np.asarray(dec_ids), enc, enc_mask)


NEG = -1e30  # additive mask; exp() of it underflows to exactly 0 after the max shift


def _gelu_tanh(x):
    return 0.5 * x * (1.0 + np.tanh(math.sqrt(2.0 / math.pi) * (x + 0.044715 * x ** 3)))


_erf = np.vectorize(math.erf, otypes=[np.float64])
_ACTS = {
    "relu": lambda x: np.maximum(x, 0.0),
    "gelu_new": _gelu_tanh,
    "gelu_pytorch_tanh": _gelu_tanh,
    "gelu": lambda x: 0.5 * x * (1.0 + _erf(x / math.sqrt(2.0))),
    "silu": lambda x: x / (1.0 + np.exp(-x)),
}


def relative_position_bucket(rel, bidirectional, num_buckets, max_distance):
    """T5's bucketing of relative positions (key - query). The logarithmic part is computed in
    float32, as transformers does with torch, then truncated toward zero."""
    rel = np.asarray(rel, dtype=np.int64)
    buckets = np.zeros_like(rel)
    if bidirectional:
        num_buckets //= 2
        buckets += (rel > 0).astype(np.int64) * num_buckets
        n = np.abs(rel)
    else:
        n = -np.minimum(rel, 0)
    max_exact = num_buckets // 2
    with np.errstate(divide="ignore"):
        ratio = np.log(n.astype(np.float32) / np.float32(max_exact))
        large = ratio / np.float32(math.log(max_distance / max_exact)) * np.float32(num_buckets - max_exact)
    large = np.where(n < max_exact, 0, large)  # keep -inf (n = 0) out of the integer cast
    large = max_exact + large.astype(np.int64)
    large = np.minimum(large, num_buckets - 1)
    return buckets + np.where(n < max_exact, n, large)


# ---------------------------------------------------------------------------------------------
# random model folders

def make_model(out, seed, vocab=64, d_model=32, d_kv=8, d_ff=48, layers=2, decoder_layers=2, heads=4,
               buckets=32, max_distance=128, ff="gated-gelu", tied=True, shards=1, dtype="F32",
               embed_copies=False):
    rng = np.random.default_rng(seed)
    inner = heads * d_kv
    gated = ff.startswith("gated-")
    tensors = []

    def normal(shape, std):
        return (rng.standard_normal(shape) * std).astype(np.float32)

    def norm_weight():
        return (1.0 + 0.2 * rng.standard_normal(d_model)).astype(np.float32)

    shared = normal((vocab, d_model), 1.0)
    tensors.append(("shared.weight", shared))
    if embed_copies:
        tensors.append(("encoder.embed_tokens.weight", shared))
        tensors.append(("decoder.embed_tokens.weight", shared))
    qk_std = d_model ** -0.5 * d_kv ** -0.25  # q.k over d_kv terms then has unit scale

    def attention(prefix, relative):
        tensors.append((prefix + ".q.weight", normal((inner, d_model), qk_std)))
        tensors.append((prefix + ".k.weight", normal((inner, d_model), qk_std)))
        tensors.append((prefix + ".v.weight", normal((inner, d_model), d_model ** -0.5)))
        tensors.append((prefix + ".o.weight", normal((d_model, inner), inner ** -0.5)))
        if relative:
            tensors.append((prefix + ".relative_attention_bias.weight", normal((buckets, heads), 0.5)))

    def feed_forward(prefix):
        if gated:
            tensors.append((prefix + ".wi_0.weight", normal((d_ff, d_model), d_model ** -0.5)))
            tensors.append((prefix + ".wi_1.weight", normal((d_ff, d_model), d_model ** -0.5)))
        else:
            tensors.append((prefix + ".wi.weight", normal((d_ff, d_model), d_model ** -0.5)))
        tensors.append((prefix + ".wo.weight", normal((d_model, d_ff), d_ff ** -0.5)))

    for i in range(layers):
        p = f"encoder.block.{i}"
        attention(p + ".layer.0.SelfAttention", i == 0)
        tensors.append((p + ".layer.0.layer_norm.weight", norm_weight()))
        feed_forward(p + ".layer.1.DenseReluDense")
        tensors.append((p + ".layer.1.layer_norm.weight", norm_weight()))
    tensors.append(("encoder.final_layer_norm.weight", norm_weight()))
    for i in range(decoder_layers):
        p = f"decoder.block.{i}"
        attention(p + ".layer.0.SelfAttention", i == 0)
        tensors.append((p + ".layer.0.layer_norm.weight", norm_weight()))
        attention(p + ".layer.1.EncDecAttention", False)
        tensors.append((p + ".layer.1.layer_norm.weight", norm_weight()))
        feed_forward(p + ".layer.2.DenseReluDense")
        tensors.append((p + ".layer.2.layer_norm.weight", norm_weight()))
    tensors.append(("decoder.final_layer_norm.weight", norm_weight()))
    if not tied:
        tensors.append(("lm_head.weight", normal((vocab, d_model), d_model ** -0.5)))

    act = ff.split("-")[-1]
    if ff == "gated-gelu":
        act = "gelu_new"
    config = {
        "architectures": ["T5ForConditionalGeneration"],
        "d_ff": d_ff, "d_kv": d_kv, "d_model": d_model,
        "decoder_start_token_id": 0, "dense_act_fn": act, "dropout_rate": 0.1, "eos_token_id": 1,
        "feed_forward_proj": ff, "initializer_factor": 1.0, "is_encoder_decoder": True,
        "is_gated_act": gated, "layer_norm_epsilon": 1e-6, "model_type": "t5",
        "num_decoder_layers": decoder_layers, "num_heads": heads, "num_layers": layers,
        "pad_token_id": 0, "relative_attention_max_distance": max_distance,
        "relative_attention_num_buckets": buckets, "tie_word_embeddings": bool(tied),
        "torch_dtype": {"F32": "float32", "F16": "float16", "BF16": "bfloat16"}[dtype],
        "use_cache": True, "vocab_size": vocab,
    }
    os.makedirs(out, exist_ok=True)
    with open(os.path.join(out, "config.json"), "w") as f:
        json.dump(config, f, indent=2, sort_keys=True)
        f.write("\n")
    meta = {"format": "pt"}
    if shards == 1:
        write_safetensors(os.path.join(out, "model.safetensors"), tensors, dtype, meta)
    else:
        per = -(-len(tensors) // shards)
        weight_map, total = {}, 0
        for s in range(shards):
            name = f"model-{s + 1:05d}-of-{shards:05d}.safetensors"
            part = tensors[s * per:(s + 1) * per]
            total += write_safetensors(os.path.join(out, name), part, dtype, meta)
            weight_map.update({k: name for k, _ in part})
        with open(os.path.join(out, "model.safetensors.index.json"), "w") as f:
            json.dump({"metadata": {"total_size": total}, "weight_map": weight_map}, f, indent=2, sort_keys=True)
            f.write("\n")


# ---------------------------------------------------------------------------------------------
# self-test (no other program needed)

def selftest():
    fails = []

    def check(ok, what):
        print(("ok   " if ok else "FAIL ") + what)
        if not ok:
            fails.append(what)

    # buckets worked out by hand from the formula (see README.md)
    bi = {0: 0, -1: 1, 1: 17, -7: 7, 7: 23, -8: 8, 8: 24, -11: 8, -12: 9, -16: 10, -22: 10, -23: 11,
          -32: 12, -45: 12, -46: 13, -64: 14, -90: 14, -91: 15, -128: 15, -1000: 15, 39: 28, 1000: 31}
    got = relative_position_bucket(list(bi), True, 32, 128)
    check(list(got) == list(bi.values()), f"bidirectional buckets (32, 128): {dict(zip(bi, got.tolist()))}")
    uni = {5: 0, 0: 0, -1: 1, -15: 15, -16: 16, -19: 17, -20: 17, -21: 18, -127: 31, -128: 31, -500: 31}
    got = relative_position_bucket(list(uni), False, 32, 128)
    check(list(got) == list(uni.values()), f"unidirectional buckets (32, 128): {dict(zip(uni, got.tolist()))}")
    # float32 (as torch) and float64 bucketing agree on every distance up to 2000 for common settings
    agree = True
    for nb, md in ((32, 128), (32, 64), (16, 32), (64, 256), (8, 20)):
        for bidir in (True, False):
            rel = np.arange(-2000, 2001)
            a = relative_position_bucket(rel, bidir, nb, md)
            b = _bucket_float64(rel, bidir, nb, md)
            agree &= bool(np.array_equal(a, b))
    check(agree, "float32 and float64 bucket formulas agree for |rel| <= 2000")

    with tempfile.TemporaryDirectory() as tmp:
        enc = [3, 7, 1, 60, 12, 5, 9, 22, 40, 41] * 4
        dec = [0, 5, 9, 13, 2, 8, 33, 63, 17, 4, 21, 11, 6, 19, 25, 30, 44, 50, 58, 1]
        # tied and untied folders
        for tied in (True, False):
            d = os.path.join(tmp, f"tied{int(tied)}")
            make_model(d, 1, tied=tied, ff="relu" if tied else "gated-gelu")
            m = T5(d)
            w = read_safetensors(os.path.join(d, "model.safetensors"))
            check(("lm_head.weight" in w) == (not tied), f"tied={tied}: lm_head.weight present iff untied")
            logits = m.forward(enc, dec)
            check(logits.shape == (len(dec), 64), f"tied={tied}: logits shape {logits.shape}")
            s = float(np.std(logits))
            check(0.3 < s < 10, f"tied={tied}: logits std {s:.3f} is O(1)")
            # tied: logits == (normed decoder output * d^-0.5) @ shared^T; check by switching the flag
            cfg_path = os.path.join(d, "config.json")
            cfg = json.load(open(cfg_path))
            if tied:
                # untie: lm_head absent -> error; with an lm_head equal to shared*d^-0.5 logits match
                cfg["tie_word_embeddings"] = False
                json.dump(cfg, open(cfg_path, "w"))
                try:
                    T5(d)
                    check(False, "untied config without lm_head.weight is rejected")
                except ModelError as e:
                    check("lm_head" in str(e), f"untied config without lm_head.weight is rejected ({e})")
                w2 = dict(w)
                w2["lm_head.weight"] = w["shared.weight"] * 32 ** -0.5
                write_safetensors(os.path.join(d, "model.safetensors"),
                                  [(k, v.astype(np.float32)) for k, v in w2.items()], "F32")
                diff = np.max(np.abs(T5(d).forward(enc, dec) - logits))
                check(diff < 1e-5, f"tied == untied with lm_head = shared * d^-0.5 (max diff {diff:.2e})")
            # decoder causality: logits of position t depend on decoder ids <= t only
            m = T5(d)
            base = m.forward(enc, dec)
            worst = 0.0
            for t in (0, 5, 12):
                dec2 = dec[:t + 1] + [(x * 7 + 3) % 64 for x in dec[t + 1:]]
                other = m.forward(enc, dec2)
                worst = max(worst, float(np.max(np.abs(other[:t + 1] - base[:t + 1]))))
                changed = float(np.max(np.abs(other[t + 1:] - base[t + 1:])))
                check(changed > 1e-3, f"tied={tied}: changing decoder ids after {t} changes later logits ({changed:.3f})")
            check(worst == 0.0, f"tied={tied}: decoder causality, max change of earlier logits {worst}")
            # the encoder is bidirectional: changing the last encoder id changes every decoder position
            enc2 = enc[:-1] + [(enc[-1] + 1) % 64]
            delta = np.max(np.abs(m.forward(enc2, dec) - base), axis=1)
            check(bool(np.all(delta > 0)), "encoder change reaches every decoder position")
            # padding mask: a masked tail equals dropping the tail
            masked = m.forward(enc + [4, 4, 4], dec, [1] * len(enc) + [0, 0, 0])
            diff = float(np.max(np.abs(masked - base)))
            check(diff < 1e-12, f"tied={tied}: masked encoder tail == no tail (max diff {diff:.1e})")
        # shards and bf16 read back the same model
        a = os.path.join(tmp, "one")
        b = os.path.join(tmp, "two")
        c = os.path.join(tmp, "bf16")
        make_model(a, 5)
        make_model(b, 5, shards=2)
        make_model(c, 5, dtype="BF16")
        la = T5(a).forward(enc, dec)
        diff = float(np.max(np.abs(T5(b).forward(enc, dec) - la)))
        check(diff == 0.0, f"2 shards == 1 file (max diff {diff})")
        wa = read_safetensors(os.path.join(a, "model.safetensors"))
        wc = read_safetensors(os.path.join(c, "model.safetensors"))
        rel = max(float(np.max(np.abs(wc[k] - wa[k]) / (np.abs(wa[k]) + 1e-30))) for k in wa)
        check(rel <= 2 ** -8, f"BF16 weights within bf16 rounding of F32 (max relative {rel:.2e})")
        exact = all(np.array_equal(float32_to_bf16_bits(wc[k].astype(np.float32)).astype(np.uint32) << 16,
                                   wc[k].astype(np.float32).view(np.uint32)) for k in wc)
        check(exact, "BF16 values read back are exactly representable in bf16")
        # a known bf16 value: 1.0 = 0x3F80, -2.5 = 0xC020, rounding 1+2^-8 (tie) to even -> 1.0
        bits = float32_to_bf16_bits(np.array([1.0, -2.5, 1 + 2 ** -8, 1 + 3 * 2 ** -8], np.float32))
        check(bits.tolist() == [0x3F80, 0xC020, 0x3F80, 0x3F82], f"bf16 rounding {[hex(x) for x in bits]}")
        # errors name the file
        bad = os.path.join(tmp, "bad")
        make_model(bad, 2)
        st = os.path.join(bad, "model.safetensors")
        size = os.path.getsize(st)
        with open(st, "r+b") as f:
            f.truncate(size // 2)
        try:
            T5(bad)
            check(False, "truncated safetensors rejected")
        except ModelError as e:
            check("model.safetensors" in str(e), f"truncated safetensors rejected: {e}")
    print(f"selftest: {len(fails)} failure(s)")
    return 1 if fails else 0


def _bucket_float64(rel, bidirectional, num_buckets, max_distance):
    out = []
    for r in np.asarray(rel).tolist():
        nb, b = num_buckets, 0
        if bidirectional:
            nb //= 2
            b = nb if r > 0 else 0
            n = abs(r)
        else:
            n = -min(r, 0)
        me = nb // 2
        if n < me:
            b += n
        else:
            b += min(nb - 1, me + int(math.log(n / me) / math.log(max_distance / me) * (nb - me)))
        out.append(b)
    return np.array(out)


# ---------------------------------------------------------------------------------------------

def _ids(text):
    text = text.strip()
    if not text:
        return []
    try:
        return [int(t) for t in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a comma-separated list of integers: {text!r}")


def main(argv=None):
    ap = argparse.ArgumentParser(description="NumPy reference of the T5 forward pass")
    sub = ap.add_subparsers(dest="cmd", required=True)
    f = sub.add_parser("forward", help="decoder logits of a model folder")
    f.add_argument("--model", required=True)
    f.add_argument("--encoder-ids", required=True, type=_ids)
    f.add_argument("--decoder-ids", required=True, type=_ids)
    f.add_argument("--encoder-mask", type=_ids, default=None, help="1 = attend, 0 = padding")
    m = sub.add_parser("make", help="write a random model folder in the Hugging Face layout")
    m.add_argument("--out", required=True)
    m.add_argument("--seed", type=int, required=True)
    m.add_argument("--vocab", type=int, default=64)
    m.add_argument("--d-model", type=int, default=32)
    m.add_argument("--d-kv", type=int, default=8)
    m.add_argument("--d-ff", type=int, default=48)
    m.add_argument("--layers", type=int, default=2)
    m.add_argument("--decoder-layers", type=int, default=2)
    m.add_argument("--heads", type=int, default=4)
    m.add_argument("--buckets", type=int, default=32)
    m.add_argument("--max-distance", type=int, default=128)
    m.add_argument("--ff", default="gated-gelu", choices=["gated-gelu", "relu", "gelu", "gated-relu", "gated-silu"])
    m.add_argument("--tied", type=int, default=1, choices=[0, 1])
    m.add_argument("--shards", type=int, default=1)
    m.add_argument("--dtype", default="F32", choices=["F32", "F16", "BF16"])
    m.add_argument("--embed-copies", type=int, default=0, choices=[0, 1],
                   help="also write encoder/decoder.embed_tokens.weight (copies of shared.weight)")
    b = sub.add_parser("buckets", help="relative-position buckets of relative positions (key - query)")
    b.add_argument("--bidirectional", type=int, default=1, choices=[0, 1])
    b.add_argument("--buckets", type=int, default=32)
    b.add_argument("--max-distance", type=int, default=128)
    b.add_argument("--positions", required=True, type=_ids)
    sub.add_parser("selftest", help="checks of the reference itself")
    args = ap.parse_args(argv)
    try:
        if args.cmd == "forward":
            logits = T5(args.model).forward(args.encoder_ids, args.decoder_ids, args.encoder_mask)
            json.dump({"shape": list(logits.shape), "logits": logits.tolist()}, sys.stdout)
            sys.stdout.write("\n")
        elif args.cmd == "make":
            if args.shards < 1:
                raise ModelError("--shards must be at least 1")
            make_model(args.out, args.seed, args.vocab, args.d_model, args.d_kv, args.d_ff, args.layers,
                       args.decoder_layers, args.heads, args.buckets, args.max_distance, args.ff,
                       bool(args.tied), args.shards, args.dtype, bool(args.embed_copies))
        elif args.cmd == "buckets":
            got = relative_position_bucket(args.positions, bool(args.bidirectional), args.buckets, args.max_distance)
            print(json.dumps(dict(zip(map(str, args.positions), got.tolist()))))
        else:
            return selftest()
    except ModelError as e:
        print(f"t5_numpy: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
