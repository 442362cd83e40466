#!/usr/bin/env bash
# Runs every command of the CLI that shares work between threads (core/parallel.h's worker pool,
# the serve job queue) from a ThreadSanitizer build, on a small synthesised set, and fails on the
# first data race or lock-order report (make test-tsan; docs/reliability.md, "Threads").
#   scripts/tsan.sh BUILD      (make test-tsan: BUILD=build-tsan)
set -euo pipefail
build=${1:?usage: scripts/tsan.sh BUILD}
root=$(cd "$(dirname "$0")/.." && pwd)
bin="$build/hoigpt"
[ -x "$bin" ] || { echo "tsan: $bin is missing; build it with: make test-tsan" >&2; exit 1; }
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
# Encoding takes the nearest codes and decoding refines 3 steps: under TSan the shipped code search
# takes about a minute a sequence, and the workers share the same pool either way.
# LibTorch and OpenBLAS are Debian's uninstrumented builds: the suppressions name only their frames.
export TSAN_OPTIONS="halt_on_error=1:exitcode=66:second_deadlock_stack=1:suppressions=$root/scripts/tsan.supp${TSAN_OPTIONS:+:$TSAN_OPTIONS}"
export OMP_NUM_THREADS=1
evaluator="$root/models/evaluator-small"
tokenizer="$root/models/tokenizer-small"
passed=0
run() {
  local name=$1
  shift
  local t0=$SECONDS
  if "$bin" "$@" >"$work/$name.log" 2>&1; then
    passed=$((passed + 1))
    printf 'tsan: %-22s ok (%d s)\n' "$name" $((SECONDS - t0))
  else
    local rc=$?
    echo "tsan: $name failed with status $rc: hoigpt $*" >&2
    grep -m 60 -E 'ThreadSanitizer|^    #[0-9]|SUMMARY|Error|error' "$work/$name.log" >&2 || tail -40 "$work/$name.log" >&2
    exit 1
  fi
}
d="$work/data"
run synth --threads 2 data synth --objects mug,box --train 6 --test 4 --seed 1 --out "$d"
run stats --threads 2 data stats "$d"
run refine data refine "$d" --out "$work/refined" --steps 3 --workers 2
run embed eval embed --ckpt "$evaluator" --data "$d" --split test --out "$work/emb.safetensors" --workers 2
run baseline --threads 2 eval baseline --data "$d" --kind real --out "$work/real" --evaluator "$evaluator"
run motion --threads 2 eval motion --data "$d" --generated "$work/real" --evaluator "$evaluator" --batch 4 \
  --repeats 2 --iv-sequences 2 --iv-frames 2
run train-evaluator eval train-evaluator --data "$d" --out "$work/ev" --steps 2 --batch 4 --val-every 2 \
  --save-every 2 --log-every 1 --workers 2
run tok-encode tokenizer encode --ckpt "$tokenizer" --data "$d" --out "$work/tok" --workers 2 --search 0
run tok-decode tokenizer decode --ckpt "$tokenizer" --tokens "$work/tok" --out "$work/decoded" --workers 2 --refine 3
run tok-eval tokenizer eval --ckpt "$tokenizer" --data "$d" --split test --workers 2 --iv-frames 2 --search 0 --refine 0
run corpus corpus --data "$d" --tokenizer "$tokenizer" --out "$work/corpus" --workers 2
# The job queue and the HTTP server (eight connections at once), and the worker pool's own test.
for t in "test_serve:*" "test_io:Parallel.*"; do
  exe=${t%%:*}
  if [ -x "$build/$exe" ]; then
    name=$exe
    t0=$SECONDS
    if (cd "$build" && "./$exe" --gtest_filter="${t#*:}") >"$work/$name.log" 2>&1; then
      passed=$((passed + 1))
      printf 'tsan: %-22s ok (%d s)\n' "$name" $((SECONDS - t0))
    else
      echo "tsan: $name failed" >&2
      grep -m 60 -E 'ThreadSanitizer|^    #[0-9]|SUMMARY|FAILED' "$work/$name.log" >&2 || tail -40 "$work/$name.log" >&2
      exit 1
    fi
  fi
done
echo "tsan: $passed runs, no data race reported"
