#!/usr/bin/python3
# A PyTorch-eager T5 with a KV cache, for the decoding ratio of `hoigpt lm bench` (docs/benchmarks.md,
# "Against PyTorch eager"): the same Hugging Face folder, the same work (an encoder input of
# --input-tokens random ids, then --tokens greedy steps at batch --batch, end-of-sequence never
# chosen), timed the same way. The model is written here in torch on the weights that
# tests/reference/t5_numpy.py reads; --check compares its logits with that NumPy reference.
#   /usr/bin/python3 bench/t5_torch_decode.py --model DIR [--tokens 200] [--batch 1] [--threads 1] [--check]
# Needs Debian's python3-torch (apt-get install python3-torch); the project itself never does.
import argparse, json, math, os, sys, time

import torch_threads

torch_threads.size_blas_pool(sys.argv[1:])
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests", "reference"))
import numpy as np
import t5_numpy as ref

try:
    import torch
except ImportError:
    sys.exit("t5_torch_decode: PyTorch is missing; install Debian's python3-torch (apt-get install python3-torch)")


class TorchT5:
    """Inference-only T5 (encoder, cached decoder) on float32 torch tensors."""

    def __init__(self, model_dir):
        self.cfg = c = ref.load_config(model_dir)
        w = ref.load_weights(model_dir)
        self.w = {k: torch.from_numpy(np.ascontiguousarray(v, dtype=np.float32)) for k, v in w.items()}
        self.shared = self.w.get("shared.weight", self.w.get("encoder.embed_tokens.weight"))
        if self.shared is None:
            sys.exit(f"t5_torch_decode: {model_dir} has no shared.weight")
        self.lm_head = self.shared if c["tied"] else self.w["lm_head.weight"]
        self.act = {"relu": torch.relu, "gelu_new": lambda x: torch.nn.functional.gelu(x, approximate="tanh"),
                    "gelu_pytorch_tanh": lambda x: torch.nn.functional.gelu(x, approximate="tanh"),
                    "gelu": torch.nn.functional.gelu}[c["act"]]
        # Decoder self-attention bias for every (query, key) pair up to this many positions.
        self.max_positions = 0

    def norm(self, x, name):
        return x * torch.rsqrt(x.pow(2).mean(-1, keepdim=True) + self.cfg["eps"]) * self.w[name]

    def heads(self, x):  # [B, n, inner] -> [B, h, n, d]
        B, n, _ = x.shape
        return x.view(B, n, self.cfg["num_heads"], self.cfg["d_kv"]).transpose(1, 2)

    def attend(self, q, k, v, bias):
        scores = torch.matmul(q, k.transpose(-1, -2))  # T5: no 1/sqrt(d_kv)
        if bias is not None:
            scores = scores + bias
        p = torch.softmax(scores, -1)
        ctx = torch.matmul(p, v).transpose(1, 2)
        return ctx.reshape(ctx.shape[0], ctx.shape[1], -1)

    def ff(self, x, p):
        w = self.w
        if self.cfg["gated"]:
            h = self.act(x @ w[p + ".wi_0.weight"].T) * (x @ w[p + ".wi_1.weight"].T)
        else:
            h = self.act(x @ w[p + ".wi.weight"].T)
        return h @ w[p + ".wo.weight"].T

    def bias(self, stack, q_pos, k_len, bidirectional):
        c = self.cfg
        rel = np.arange(k_len)[None, :] - np.asarray(q_pos)[:, None]
        buckets = ref.relative_position_bucket(rel, bidirectional, c["num_buckets"], c["max_distance"])
        table = self.w[f"{stack}.block.0.layer.0.SelfAttention.relative_attention_bias.weight"]
        return table[torch.from_numpy(buckets)].permute(2, 0, 1).unsqueeze(0)  # [1, h, q, k]

    def encode(self, ids):
        c, w = self.cfg, self.w
        x = self.shared[ids]
        bias = self.bias("encoder", range(ids.shape[1]), ids.shape[1], True)
        for i in range(c["num_layers"]):
            p = f"encoder.block.{i}.layer"
            h = self.norm(x, p + ".0.layer_norm.weight")
            a = p + ".0.SelfAttention"
            q, k, v = (self.heads(h @ w[f"{a}.{n}.weight"].T) for n in "qkv")
            x = x + self.attend(q, k, v, bias) @ w[a + ".o.weight"].T
            x = x + self.ff(self.norm(x, p + ".1.layer_norm.weight"), p + ".1.DenseReluDense")
        return self.norm(x, "encoder.final_layer_norm.weight")

    def start(self, enc):
        """The cache: cross-attention keys and values once, empty self-attention ones."""
        c, w = self.cfg, self.w
        cache = []
        for i in range(c["num_decoder_layers"]):
            a = f"decoder.block.{i}.layer.1.EncDecAttention"
            cache.append({"k": None, "v": None,
                          "ck": self.heads(enc @ w[a + ".k.weight"].T), "cv": self.heads(enc @ w[a + ".v.weight"].T)})
        return cache

    def step(self, ids, pos, cache):
        """One decoder step for ids [B, 1] at position pos; returns logits [B, vocab]."""
        c, w = self.cfg, self.w
        x = self.shared[ids]
        bias = self.bias("decoder", [pos], pos + 1, False)  # keys 0..pos: nothing to mask
        for i in range(c["num_decoder_layers"]):
            p = f"decoder.block.{i}.layer"
            h = self.norm(x, p + ".0.layer_norm.weight")
            a = p + ".0.SelfAttention"
            q, k, v = (self.heads(h @ w[f"{a}.{n}.weight"].T) for n in "qkv")
            l = cache[i]
            l["k"] = k if l["k"] is None else torch.cat([l["k"], k], 2)
            l["v"] = v if l["v"] is None else torch.cat([l["v"], v], 2)
            x = x + self.attend(q, l["k"], l["v"], bias) @ w[a + ".o.weight"].T
            h = self.norm(x, p + ".1.layer_norm.weight")
            a = p + ".1.EncDecAttention"
            q = self.heads(h @ w[a + ".q.weight"].T)
            x = x + self.attend(q, l["ck"], l["cv"], None) @ w[a + ".o.weight"].T
            x = x + self.ff(self.norm(x, p + ".2.layer_norm.weight"), p + ".2.DenseReluDense")
        x = self.norm(x, "decoder.final_layer_norm.weight")[:, -1]
        if c["tied"]:
            x = x * c["d_model"] ** -0.5
        return x @ self.lm_head.T

    def greedy(self, enc_ids, tokens):
        enc = self.encode(enc_ids)
        cache = self.start(enc)
        B = enc_ids.shape[0]
        ids = torch.full((B, 1), self.cfg.get("decoder_start_token_id", 0), dtype=torch.long)
        out = []
        for pos in range(tokens):
            logits = self.step(ids, pos, cache)
            logits[:, self.cfg.get("eos_token_id", 1)] = -math.inf  # the full length, as min_new_tokens
            ids = logits.argmax(-1, keepdim=True)
            out.append(ids)
        return torch.cat(out, 1)


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--model", required=True, help="Hugging Face T5 folder (e.g. from hoigpt lm init)")
    ap.add_argument("--tokens", type=int, default=200)
    ap.add_argument("--batch", type=int, default=1)
    ap.add_argument("--input-tokens", type=int, default=32)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--repeats", type=int, default=3, help="timed runs after one warm-up; the best is kept")
    ap.add_argument("--check", action="store_true", help="compare the cached logits with tests/reference/t5_numpy.py")
    a = ap.parse_args()
    if a.tokens < 1 or a.batch < 1 or a.input_tokens < 1 or a.threads < 1 or a.repeats < 1:
        sys.exit("t5_torch_decode: --tokens, --batch, --input-tokens, --threads and --repeats must be positive")
    torch.set_num_threads(1)
    try:
        m = TorchT5(a.model)
    except ref.ModelError as e:
        sys.exit(f"t5_torch_decode: {e}")
    V = m.cfg["vocab_size"]
    g = torch.Generator().manual_seed(0)
    enc_ids = torch.randint(2, V, (a.batch, a.input_tokens), generator=g)
    with torch.inference_mode():
        if a.check:
            out = m.greedy(enc_ids[:1], 4)
            dec = [m.cfg.get("decoder_start_token_id", 0)] + out[0, :3].tolist()
            want = ref.T5(a.model).forward(enc_ids[0].tolist(), dec)
            enc = m.encode(enc_ids[:1]); cache = m.start(enc); got = []
            for pos, t in enumerate(dec):
                got.append(m.step(torch.tensor([[t]]), pos, cache)[0].numpy())
            diff = float(np.abs(np.stack(got) - want).max())
            print(json.dumps({"check_max_abs_diff": diff}))
            if diff > 1e-3:
                sys.exit(f"t5_torch_decode: cached logits differ from the NumPy reference by {diff}")
        m.greedy(enc_ids, min(a.tokens, 8))  # warm-up
        best = math.inf
        for _ in range(a.repeats):
            t = time.perf_counter()
            m.greedy(enc_ids, a.tokens)
            best = min(best, time.perf_counter() - t)
    print(json.dumps({"model": a.model, "torch": torch.__version__, "threads": a.threads, "batch": a.batch,
                      "tokens": a.tokens, "seconds": best, "tokens_per_s": a.batch * a.tokens / best}))


if __name__ == "__main__":
    main()
