#!/usr/bin/python3
"""The bad-input matrix: every command of the CLI, each of its options (read from its --help) and
positional arguments given a value of the wrong type, out of range, a missing or unreadable file,
an empty value, an empty file, a truncated file, a file of another format or a folder of the wrong kind, the rest
of the command valid. Each run must end with status 0 (the value is acceptable) or 1 with a
message; never a signal, an abort, a LibTorch stack trace, an uncaught exception or a hang.
A new command gets a line in BASE; one missing from it fails the test.

    tests/bad_input_test.py BUILD/hoigpt [COMMAND ...]     (some commands only, e.g. "lm bench")
"""
import concurrent.futures
import os
import re
import shutil
import subprocess
import sys
import tempfile

BIN = os.path.abspath(sys.argv[1])
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# Seconds a case may run (more under the sanitizers, which run the commands 10-30x slower), and a
# regular expression over "COMMAND CASE" that selects the cases to run (all by default).
TIMEOUT = int(os.environ.get("HOIGPT_BAD_INPUT_TIMEOUT", "60"))
ONLY = re.compile(os.environ.get("HOIGPT_BAD_INPUT_ONLY", ""))

# Each leaf command with a valid, cheap invocation: @D a small dataset, @ARC it in ARCTIC's layout, @TOK a tiny
# tokenizer, @EV a tiny evaluator, @M a tiny model folder, @TOKS a token corpus, @CAP generated captions, @LM the
# model's lm/ folder, @NEW a fresh path per case. Each must parse (its own run may still fail, e.g. on a missing
# release).
BASE = {
    "data validate": ["@D"],
    "data stats": ["@D"],
    "data show": ["@D", "test_000000", "--png", "@NEW.png", "--panels", "2"],
    "data refine": ["@D", "--out", "@NEW", "--steps", "2", "--workers", "1"],
    "data synth": ["--out", "@NEW", "--objects", "mug", "--train", "1", "--test", "1"],
    "data import arctic": ["--root", "@ARC", "--out", "@NEW"],
    "data import grab": ["--root", "@NEW", "--out", "@NEW.data"],
    "data export arctic": ["--data", "@D", "--out", "@NEW"],
    "hand info": [],
    "hand show": ["--pose", "fist", "--png", "@NEW.png"],
    "hand convert-mano": ["--in", f"{ROOT}/tests/fuzz/mano_pickle/valid_tiny.pkl", "--out", "@NEW"],
    "objects list": [],
    "objects show": ["mug", "--png", "@NEW.png"],
    "objects import": ["--name", "thing", "--mesh", f"{ROOT}/tests/fuzz/mesh_obj/valid_tetrahedron.obj", "--out", "@NEW"],
    "tokenizer train": ["--preset", "tiny", "--data", "@D", "--out", "@NEW", "--steps", "1"],
    "tokenizer encode": ["--ckpt", "@TOK", "--data", "@D", "--out", "@NEW", "--split", "test", "--search", "0"],
    "tokenizer decode": ["--ckpt", "@TOK", "--tokens", "@TOKS", "--out", "@NEW", "--refine", "0"],
    "tokenizer eval": ["--ckpt", "@TOK", "--data", "@D", "--max-sequences", "1", "--refine", "0", "--search", "0"],
    "tokenizer bench": ["--data", "@D", "--ckpt", "@TOK", "--presets", "tiny", "--steps", "1", "--sequences", "2"],
    "lm init": ["--preset", "tiny", "--out", "@NEW"],
    "lm add-hoi-tokens": ["--model", "@LM", "--out", "@NEW"],
    "lm forward": ["--model", "@LM", "--encoder-ids", "5,6,1", "--decoder-ids", "0,5"],
    "lm generate": ["--model", "@LM", "--input", "pick up the mug", "--max-new-tokens", "4"],
    "lm bench": ["--model", "@LM", "--batches", "1", "--tokens", "4", "--base-tokens", "2", "--input-tokens", "4",
                 "--train-batch", "1", "--train-steps", "1", "--gemm", "64"],
    "lm train-spm": ["--input", "@TXT", "--vocab", "60", "--out", "@NEW"],
    "lm tokenize": ["--model", "@LM", "--text", "pick up the mug"],
    "lm detokenize": ["--model", "@LM", "--ids", "5,6,1"],
    "eval train-evaluator": ["--data", "@D", "--out", "@NEW", "--steps", "1", "--batch", "2"],
    "eval embed": ["--ckpt", "@EV", "--data", "@D", "--out", "@NEW"],
    "eval motion": ["--data", "@D", "--generated", "@D", "--evaluator", "@EV", "--batch", "2", "--repeats", "1"],
    "eval text": ["--data", "@D", "--generated", "@CAP", "--evaluator", "@EV", "--batch", "2", "--repeats", "1"],
    "eval generate": ["--model", "@M", "--data", "@D", "--out", "@NEW", "--max-sequences", "1", "--batch", "1"],
    "eval complete": ["--data", "@D", "--generated", "@D"],
    "eval baseline": ["--data", "@D", "--out", "@NEW", "--evaluator", "@EV"],
    "corpus": ["--data", "@D", "--tokenizer", "@TOK", "--out", "@NEW"],
    "train": ["--data", "@D", "--tokenizer", "@TOK", "--out", "@NEW", "--lm", "tiny", "--spm-vocab", "120", "--steps", "1",
              "--batch", "2", "--val-examples", "1", "--val-rprecision", "0", "--corpus", "@CORPUS"],
    "export": ["--model", "@M", "--out", "@NEW"],
    "generate": ["pick up the mug", "--model", "@M", "--out", "@NEW", "--seconds", "1"],
    "caption": ["--model", "@M", "--data", "@D", "test_000000"],
    "complete": ["--model", "@M", "--data", "@D", "test_000000", "--out", "@NEW", "--predict"],
    "handgen": ["--model", "@M", "--data", "@D", "test_000000", "--out", "@NEW"],
    "scaling": ["--data", "@D", "--tokenizer-preset", "tiny", "--windows", "8,16", "--tokenizer-batch", "2",
                "--lm-preset", "tiny", "--lengths", "8,16", "--lm-batch", "1", "--steps", "1", "--model", "@M",
                "--seconds", "1,2", "--png", "@NEW.png"],
    "launch": ["--nproc", "1", "--", BIN, "hand", "info"],
    "serve": ["--data", "@D", "--port", "1"],
}
# Commands that run until stopped when their input is fine: a timeout there means accepted.
SERVES = {"serve"}

CRASH = re.compile(r"terminate called|Aborted|Segmentation fault|Exception raised from|what\(\):|core dumped|"
                   r"AddressSanitizer|runtime error:|std::|c10::|basic_string")


# Every case runs in this empty folder; a command that writes beside it (an empty --out naming the
# working folder, a temporary left behind) leaves something there, which the matrix reports.
CWD = None


def run(args, timeout=TIMEOUT):
    try:
        p = subprocess.run([BIN, "--threads", "1"] + args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                           timeout=timeout, text=True, errors="replace", cwd=CWD)
        return p.returncode, p.stderr
    except subprocess.TimeoutExpired as e:
        return 124, (e.stderr or b"").decode(errors="replace") if isinstance(e.stderr, bytes) else (e.stderr or "")


def must(args, what):
    rc, err = run(args, 600)
    if rc != 0:
        sys.exit(f"FAIL: setting up {what}: hoigpt {' '.join(args)} exited {rc}: {err[-2000:]}")


def leaf_commands():
    """Every leaf command, from the help pages."""
    def subs(words):
        p = subprocess.run([BIN] + words + ["--help"], capture_output=True, text=True)
        text = p.stdout
        if "Subcommands:" not in text:
            return []
        return [l.split()[0] for l in text.split("Subcommands:")[1].splitlines() if l.startswith("  ") and l.split()]
    out, todo = [], [[]]
    while todo:
        w = todo.pop(0)
        s = subs(w)
        if not s and w:
            out.append(" ".join(w))
        todo += [w + [x] for x in s]
    return out


def options_of(cmd):
    """(flag, type) of every option taking a value."""
    text = subprocess.run([BIN] + cmd.split() + ["--help"], capture_output=True, text=True).stdout
    opts = []
    for line in text.splitlines():
        m = re.match(r"^\s+(?:-\w,)?(--[a-z][a-z0-9-]*)(?:,--[a-z-]+)?(?:\{[^}]*\})?\s+([A-Z]+)(?:[:\[{=]|\s|$)", line)
        if m and m.group(1) != "--help":
            opts.append((m.group(1), m.group(2)))
    return opts


def main():
    global CWD
    tmp = tempfile.mkdtemp(prefix="hoigpt-bad-input-")
    try:
        CWD = os.path.join(tmp, "cwd")
        os.makedirs(CWD)
        fx = {}
        fx["@D"] = os.path.join(tmp, "data")
        must(["data", "synth", "--objects", "mug,box", "--train", "4", "--test", "2", "--seed", "2", "--out", fx["@D"]],
             "a dataset")
        fx["@ARC"] = os.path.join(tmp, "arctic")
        must(["data", "export", "arctic", "--data", fx["@D"], "--out", fx["@ARC"]], "the dataset in ARCTIC's layout")
        fx["@TOK"] = os.path.join(tmp, "tok")
        must(["tokenizer", "train", "--preset", "tiny", "--data", fx["@D"], "--out", fx["@TOK"], "--steps", "2"], "a tokenizer")
        fx["@TOKS"] = os.path.join(tmp, "tokens")
        must(["tokenizer", "encode", "--ckpt", fx["@TOK"], "--data", fx["@D"], "--out", fx["@TOKS"], "--search", "0"],
             "a token corpus")
        fx["@EV"] = os.path.join(tmp, "ev")
        must(["eval", "train-evaluator", "--data", fx["@D"], "--out", fx["@EV"], "--steps", "2", "--batch", "2"], "an evaluator")
        fx["@M"] = os.path.join(tmp, "model")
        fx["@CORPUS"] = os.path.join(tmp, "corpus")
        must(["train", "--data", fx["@D"], "--tokenizer", fx["@TOK"], "--out", fx["@M"], "--lm", "tiny", "--spm-vocab", "120",
              "--steps", "2", "--batch", "2", "--val-examples", "1", "--val-rprecision", "0", "--corpus", fx["@CORPUS"]],
             "a model")
        fx["@LM"] = os.path.join(fx["@M"], "lm")
        fx["@CAP"] = os.path.join(tmp, "captions.jsonl")
        with open(fx["@CAP"], "w") as f:
            for i in range(2):
                f.write('{"id": "test_%06d", "text": "The right hand grasps the mug."}\n' % i)
        fx["@TXT"] = os.path.join(tmp, "lines.txt")
        with open(fx["@TXT"], "w") as f:
            f.write("".join(f"the hand number {i} picks up the mug and puts it down\n" for i in range(200)))

        # The bad values.
        bad = os.path.join(tmp, "bad")
        os.makedirs(bad)
        open(os.path.join(bad, "empty"), "w").close()
        with open(os.path.join(fx["@TOK"], "model.safetensors"), "rb") as f:
            head = f.read(300)
        with open(os.path.join(bad, "truncated.safetensors"), "wb") as f:
            f.write(head)
        shutil.copy(os.path.join(ROOT, "docs", "images", "serve.png"), os.path.join(bad, "picture.png"))
        # Empty, missing, an empty file, truncated, of another format, a folder of the wrong kind.
        text_values = ["", os.path.join(bad, "missing"), os.path.join(bad, "empty"),
                       os.path.join(bad, "truncated.safetensors"), os.path.join(bad, "picture.png"), fx["@TOKS"]]
        values = {"INT": ["abc", "-7", "99999999999999999999"], "UINT": ["abc", "-7", "99999999999999999999"],
                  "FLOAT": ["abc", "nan", "1e999"], "TEXT": text_values}

        commands = leaf_commands()
        if len(sys.argv) > 2:
            commands = [c for c in commands if c in sys.argv[2:]]
        missing = [c for c in commands if c not in BASE]
        failures = [f"'{c}' has no line in BASE of tests/bad_input_test.py" for c in missing]
        cases = []
        n = 0
        for cmd in commands:
            if cmd not in BASE:
                continue
            opts = options_of(cmd)
            base = BASE[cmd]
            flags = {o for o, _ in opts}
            # Positionals: the leading base words that are not options or option values.
            pos_index = []
            i = 0
            while i < len(base):
                if base[i] == "--":
                    break
                if base[i].startswith("--"):
                    i += 2 if base[i] in flags else 1
                    continue
                pos_index.append(i)
                i += 1
            for flag, kind in opts:
                for v in values.get(kind, text_values):
                    args = list(base)
                    if flag in args:
                        args[args.index(flag) + 1] = v
                    else:
                        args[len(args) if "--" not in args else args.index("--"):0] = [flag, v]
                    cases.append((cmd, f"{flag} {v!r}", args))
            cases.append((cmd, "its BASE line", list(base)))
            for pi in pos_index:
                for v in text_values:
                    args = list(base)
                    args[pi] = v
                    cases.append((cmd, f"positional {pi} {v!r}", args))

        cases = [c for c in cases if ONLY.search(f"{c[0]} {c[1]}")]

        def fill(args, k):
            out = []
            for a in args:
                a = a.replace("@NEW", os.path.join(tmp, "new", str(k)))
                for key, val in fx.items():
                    a = a.replace(key, val) if a.startswith(key) else a
                out.append(a)
            return out

        os.makedirs(os.path.join(tmp, "new"))

        def check(k, case):
            cmd, what, args = case
            rc, err = run(cmd.split() + fill(args, k), 8 if cmd in SERVES else TIMEOUT)
            if cmd in SERVES and rc == 124:
                return None
            last = err.strip().splitlines()[-1] if err.strip() else ""
            if rc not in (0, 1):
                return f"{cmd} {what}: exit status {rc}: {last}"
            if CRASH.search(err):
                return f"{cmd} {what}: crash text in the output: {CRASH.search(err).group(0)!r}: {last}"
            if rc == 1 and "error" not in err:
                return f"{cmd} {what}: status 1 without an error message: {last!r}"
            if what == "its BASE line" and "--help)" in err:
                return f"{cmd}: its BASE line in tests/bad_input_test.py does not parse: {last}"
            return None

        with concurrent.futures.ThreadPoolExecutor(max_workers=os.cpu_count() or 2) as pool:
            for r in pool.map(lambda kc: check(*kc), enumerate(cases)):
                if r:
                    failures.append(r)
        stray = sorted(os.listdir(CWD))
        if stray:
            failures.append(f"the cases left {stray} in their working folder: a command wrote where no option named")
        print(f"bad-input matrix: {len(cases)} cases over {len(commands) - len(missing)} commands, "
              f"{len(failures)} failures")
        for f in failures:
            print("FAIL:", f)
        return 1 if failures else 0
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
