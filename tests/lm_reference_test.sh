#!/usr/bin/env bash
# Checks the C++ T5 (`hoigpt lm forward`) against the independent NumPy reference
# tests/reference/t5_numpy.py on the same model folders and ids:
#   a. a model written by `hoigpt lm init --preset tiny`
#   b. Hugging Face style folders written by `t5_numpy.py make` (gated-gelu untied, relu tied,
#      2 shards, BF16, extra embed_tokens copies, encoder and decoder of different depths)
#   c. corrupt folders: `lm forward` must fail with a message naming the file.
# Usage: bash tests/lm_reference_test.sh /path/to/hoigpt
set -uo pipefail
BIN="${1:?usage: lm_reference_test.sh /path/to/hoigpt}"
HERE="$(cd "$(dirname "$0")" && pwd)"
REF="$HERE/reference/t5_numpy.py"
TOL="${LM_REFERENCE_TOL:-1e-4}"

PY=""
for p in /usr/bin/python3 python3; do
  if command -v "$p" >/dev/null 2>&1 && "$p" -c "import numpy" >/dev/null 2>&1; then PY="$p"; break; fi
done
if [ -z "$PY" ]; then
  echo "FAIL: no python3 with numpy found (tried /usr/bin/python3, python3); run \`make setup\` (installs python3-numpy)"
  exit 1
fi

source "$(dirname "$0")/shell_support.sh"

# ids NAME VOCAB COUNT SEED: a comma-separated list of COUNT ids below VOCAB (deterministic)
ids() {
  "$PY" -c "import sys, random; r = random.Random(int(sys.argv[3])); v = int(sys.argv[1]); \
print(','.join(str(r.randrange(v)) for _ in range(int(sys.argv[2]))))" "$1" "$2" "$3"
}
vocab_of() { "$PY" -c "import json, sys; print(json.load(open(sys.argv[1]))['vocab_size'])" "$1/config.json"; }

# compare LABEL CPP_JSON REF_JSON: shapes equal and max |diff| <= TOL
compare() {
  "$PY" - "$1" "$2" "$3" "$TOL" <<'EOF'
import json, sys
import numpy as np
label, cpp_path, ref_path, tol = sys.argv[1], sys.argv[2], sys.argv[3], float(sys.argv[4])
try:
    cpp = json.load(open(cpp_path))
except (OSError, ValueError) as e:
    print(f"FAIL: {label}: C++ output is not JSON ({e}); first bytes: {open(cpp_path).read(200)!r}")
    sys.exit(1)
ref = json.load(open(ref_path))
a = np.asarray(cpp.get("logits"), dtype=np.float64)
b = np.asarray(ref["logits"], dtype=np.float64)
if list(cpp.get("shape", [])) != list(ref["shape"]) or a.shape != b.shape:
    print(f"FAIL: {label}: shape {cpp.get('shape')} (logits {a.shape}), reference {ref['shape']}")
    sys.exit(1)
if not np.all(np.isfinite(a)):
    print(f"FAIL: {label}: non-finite C++ logits")
    sys.exit(1)
d = np.abs(a - b)
pos, tok = np.unravel_index(int(np.argmax(d)), d.shape)
msg = (f"{label}: shape {list(a.shape)}, max |diff| {d.max():.3e} at decoder position {pos} token {tok} "
       f"(C++ {a[pos, tok]:.6f}, reference {b[pos, tok]:.6f}); logits std {b.std():.3f}")
if d.max() <= tol:
    print("ok   " + msg)
    sys.exit(0)
print("FAIL: " + msg)
per = d.max(axis=1)
print("      max |diff| per decoder position: " + " ".join(f"{i}:{x:.1e}" for i, x in enumerate(per)))
sys.exit(1)
EOF
}

# check LABEL MODEL_DIR ENC DEC: C++ vs reference
check() {
  local label="$1" model="$2" enc="$3" dec="$4" f="$OUT/$(echo "$1" | tr -c 'a-zA-Z0-9\n' '_')"
  if ! timeout 300 "$BIN" lm forward --model "$model" --encoder-ids "$enc" --decoder-ids "$dec" --json \
      >"$f.cpp.json" 2>"$f.cpp.err"; then
    fail "$label: hoigpt lm forward exited non-zero: $(head -c 400 "$f.cpp.err")"
    return
  fi
  if ! "$PY" "$REF" forward --model "$model" --encoder-ids "$enc" --decoder-ids "$dec" >"$f.ref.json" 2>"$f.ref.err"; then
    fail "$label: reference failed: $(head -c 400 "$f.ref.err")"
    return
  fi
  compare "$label" "$f.cpp.json" "$f.ref.json" || fails=$((fails + 1))
}

# the reference's own checks (bucket values, causality, tied/untied, shards, bf16)
if "$PY" "$REF" selftest >"$OUT/selftest.txt" 2>&1; then
  echo "ok   reference selftest"
else
  cat "$OUT/selftest.txt"
  fail "reference selftest"
fi

# a. the tiny preset written by the C++ code
if "$BIN" lm init --preset tiny --out "$OUT/tiny" >"$OUT/init.txt" 2>&1; then
  V=$(vocab_of "$OUT/tiny")
  check "tiny: 1 encoder id, decoder [0]" "$OUT/tiny" "$(ids "$V" 1 1)" "0"
  check "tiny: 7 encoder ids, 5 decoder ids" "$OUT/tiny" "$(ids "$V" 7 2)" "0,$(ids "$V" 4 3)"
  check "tiny: 40 encoder ids, 20 decoder ids" "$OUT/tiny" "$(ids "$V" 40 4)" "0,$(ids "$V" 19 5)"
  check "tiny: 140 encoder ids, 40 decoder ids" "$OUT/tiny" "$(ids "$V" 140 6)" "0,$(ids "$V" 39 7)"
else
  fail "hoigpt lm init --preset tiny: $(head -c 400 "$OUT/init.txt")"
fi

# b. folders in the Hugging Face layout written by the reference
make_ref() {  # NAME make-options...
  local name="$1"; shift
  "$PY" "$REF" make --out "$OUT/$name" "$@" || fail "t5_numpy.py make $name"
}
make_ref gelu_untied --seed 11 --ff gated-gelu --tied 0 --vocab 80 --d-model 24 --d-kv 8 --heads 4 --d-ff 40 \
  --layers 3 --decoder-layers 2
make_ref relu_tied --seed 12 --ff relu --tied 1 --buckets 16 --max-distance 20
make_ref shards --seed 13 --ff gated-gelu --tied 1 --shards 2
make_ref bf16 --seed 14 --ff gated-gelu --tied 0 --dtype BF16
make_ref embed_copies --seed 15 --ff gated-gelu --tied 0 --embed-copies 1
make_ref exact_gelu --seed 16 --ff gelu --tied 0  # plain "gelu" is the erf GELU, only gated-gelu is tanh
for name in gelu_untied relu_tied shards bf16 embed_copies exact_gelu; do
  [ -d "$OUT/$name" ] || continue
  V=$(vocab_of "$OUT/$name")
  check "$name: 40 encoder ids, 20 decoder ids" "$OUT/$name" "$(ids "$V" 40 21)" "0,$(ids "$V" 19 22)"
  check "$name: 3 encoder ids, 1 decoder id" "$OUT/$name" "$(ids "$V" 3 23)" "0"
done

# c. corrupt folders: non-zero exit and a message naming the file
expect_error() {  # LABEL FILE-NAME-IN-MESSAGE MODEL_DIR
  local err rc
  err="$(timeout 120 "$BIN" lm forward --model "$3" --encoder-ids 1,2,3 --decoder-ids 0 --json 2>&1 >/dev/null)"; rc=$?
  if [ "$rc" = 0 ]; then
    fail "$1: lm forward succeeded"
  elif ! grep -q "$2" <<<"$err"; then
    fail "$1: exit $rc but the message does not name $2: $err"
  else
    echo "ok   $1: exit $rc: $(head -c 300 <<<"$err")"
  fi
}
if [ -d "$OUT/relu_tied" ]; then
  cp -r "$OUT/relu_tied" "$OUT/truncated"
  st="$OUT/truncated/model.safetensors"
  truncate -s $(($(stat -c %s "$st") / 2)) "$st"
  expect_error "truncated model.safetensors" "model.safetensors" "$OUT/truncated"
  cp -r "$OUT/relu_tied" "$OUT/no_d_model"
  "$PY" -c "import json, sys; p = sys.argv[1]; c = json.load(open(p)); del c['d_model']; json.dump(c, open(p, 'w'))" \
    "$OUT/no_d_model/config.json"
  expect_error "config.json without d_model" "config.json" "$OUT/no_d_model"
fi

finish lm_reference
