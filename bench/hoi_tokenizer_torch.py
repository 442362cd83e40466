#!/usr/bin/python3
# The PyTorch side of `hoigpt tokenizer bench --same-work` (docs/benchmarks.md, "Against PyTorch
# eager: the tokenizer"): the official HOIGPT tokenizer (its hoitokenizer/ folder: the dual-codebook
# VQVae with T2M-GPT's encoder and decoder, and its quantize_cnn.py) with T2M-GPT's Resnet1D
# (models/resnet.py), PointNet off, imported from the user's own checkouts of the two repositories;
# nothing of them is copied here. The same work as the C++ side: random features [batch, window,
# 208], a training step of smooth-L1 reconstruction + commit x the commitment with AdamW (0.9,
# 0.99), and encode (nearest codes) + decode at --forward-batch, timed after one warm-up each.
#   /usr/bin/python3 bench/hoi_tokenizer_torch.py --official HOIGPT/hoitokenizer --t2m T2M-GPT \
#       [--widths 512,256] [--batch 32] [--window 64] [--steps 3] [--forward-batch 256] [--threads 1]
#       [--intra-op 1] [--profile]
# Needs Debian's python3-torch (apt-get install python3-torch); the project itself never does.
import argparse, atexit, json, os, shutil, sys, tempfile, time

import torch_threads

torch_threads.size_blas_pool(sys.argv[1:])
try:
    import torch
    import torch.nn.functional as F
except ImportError:
    sys.exit("hoi_tokenizer_torch: PyTorch is missing; install Debian's python3-torch (apt-get install python3-torch)")


def official_vqvae(official, t2m):
    """The official VQVae class, its relative imports satisfied by a package of links in a temp folder."""
    need = {"hoi_tokenizer.py": os.path.join(official, "hoi_tokenizer.py"),
            "quantize_cnn.py": os.path.join(official, "quantize_cnn.py"),
            "resnet.py": os.path.join(t2m, "models", "resnet.py")}
    for name, path in need.items():
        if not os.path.isfile(path):
            sys.exit(f"hoi_tokenizer_torch: {path} is missing; --official is the HOIGPT repository's hoitokenizer/ "
                     f"folder and --t2m a T2M-GPT checkout (its models/resnet.py)")
    root = tempfile.mkdtemp(prefix="hoi-tokenizer-torch-")
    atexit.register(shutil.rmtree, root, True)
    pkg = os.path.join(root, "hoitok")
    os.makedirs(os.path.join(pkg, "tools"))
    os.makedirs(os.path.join(root, "lib", "utils"))
    for d in (pkg, os.path.join(pkg, "tools"), os.path.join(root, "lib"), os.path.join(root, "lib", "utils")):
        open(os.path.join(d, "__init__.py"), "w").close()
    os.symlink(need["hoi_tokenizer.py"], os.path.join(pkg, "hoi_tokenizer.py"))
    os.symlink(need["quantize_cnn.py"], os.path.join(pkg, "tools", "quantize_cnn.py"))
    os.symlink(need["resnet.py"], os.path.join(pkg, "tools", "resnet.py"))
    with open(os.path.join(root, "lib", "utils", "model_utils.py"), "w") as f:
        f.write("def build_pointnetfeat():\n    raise RuntimeError('PointNet is off in this benchmark')\n")
    sys.path.insert(0, root)
    from hoitok.hoi_tokenizer import VQVae
    return VQVae


def time_width(VQVae, a, width):
    torch.manual_seed(a.seed)
    net = VQVae(208, quantizer="ema_reset", code_num=a.codes, code_dim=width, output_emb_width=width, down_t=a.down_t,
                stride_t=2, width=width, depth=a.depth, dilation_growth_rate=a.growth, activation="relu", norm=None,
                pointnet=False, dual_codebook=True)
    params = sum(p.numel() for p in net.parameters())
    opt = torch.optim.AdamW(net.parameters(), lr=2e-4, betas=(0.9, 0.99), weight_decay=0.0)
    x = torch.randn(a.batch, a.window, 208)
    net.train()

    def train_step():
        out, commit, _ = net(x, None)
        loss = F.smooth_l1_loss(out, x) + 0.02 * commit
        opt.zero_grad()
        loss.backward()
        opt.step()

    total = 0.0
    for s in range(a.steps + 1):  # step 0 warms up (and initialises the codebooks)
        t = time.perf_counter()
        train_step()
        if s > 0:
            total += time.perf_counter() - t
    step = total / a.steps
    if a.profile:
        from torch.profiler import profile, ProfilerActivity
        with profile(activities=[ProfilerActivity.CPU]) as prof:
            for _ in range(a.steps):
                train_step()
        print(f"width {width}, {a.steps} training steps:", file=sys.stderr)
        print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=12), file=sys.stderr)
    net.eval()
    xf = torch.randn(a.forward_batch, a.window, 208)
    forward = 0.0
    with torch.no_grad():
        for s in range(a.forward_repeats + 1):
            t = time.perf_counter()
            codes, _ = net.encode(xf, None)
            net.decode(codes, None)
            if s > 0:
                forward += time.perf_counter() - t
    fps = a.forward_batch * a.window * a.forward_repeats / forward
    print(f"hoi_tokenizer_torch: width {width} ({params} parameters): training step {step:.4f} s at batch {a.batch} x "
          f"{a.window}, encode + decode {fps:.0f} frames/s at batch {a.forward_batch}", file=sys.stderr)
    return {"width": width, "parameters": params, "seconds_per_step": step,
            "step_frames_per_s": a.batch * a.window / step, "forward_frames_per_s": fps}


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--official", required=True, help="the HOIGPT repository's hoitokenizer/ folder")
    ap.add_argument("--t2m", required=True, help="a T2M-GPT checkout (for models/resnet.py)")
    ap.add_argument("--widths", default="512,256")
    ap.add_argument("--codes", type=int, default=512)
    ap.add_argument("--depth", type=int, default=3)
    ap.add_argument("--down-t", type=int, default=2)
    ap.add_argument("--growth", type=int, default=3)
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--window", type=int, default=64)
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--forward-batch", type=int, default=256)
    ap.add_argument("--forward-repeats", type=int, default=2)
    ap.add_argument("--threads", type=int, default=1, help="OpenBLAS threads (as hoigpt --threads)")
    ap.add_argument("--intra-op", type=int, default=1, help="torch's intra-op threads (hoigpt keeps one)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--profile", action="store_true", help="print torch.profiler's table of the training steps")
    a = ap.parse_args()
    widths = [int(w) for w in a.widths.split(",") if w]
    if not widths or min(widths) < 1 or min(a.batch, a.window, a.steps, a.forward_batch, a.forward_repeats,
                                            a.threads, a.intra_op) < 1:
        sys.exit("hoi_tokenizer_torch: widths, --batch, --window, --steps, --forward-batch, --forward-repeats, "
                 "--threads and --intra-op must be positive")
    if a.window % (1 << a.down_t):
        sys.exit(f"hoi_tokenizer_torch: --window must be a multiple of {1 << a.down_t} frames")
    torch.set_num_threads(a.intra_op)
    VQVae = official_vqvae(os.path.abspath(a.official), os.path.abspath(a.t2m))
    models = [time_width(VQVae, a, w) for w in widths]
    print(json.dumps({"torch": torch.__version__, "threads": a.threads, "intra_op": a.intra_op, "batch": a.batch,
                      "window": a.window, "forward_batch": a.forward_batch, "codes": a.codes, "depth": a.depth,
                      "down_t": a.down_t, "models": models}))


if __name__ == "__main__":
    main()
