#!/usr/bin/env bash
# Runs every libFuzzer program of a HOIGPT_FUZZ build for a bounded time each and prints one line
# per reader: executions, rate, corpus size, crashes. Inputs grow in BUILD/fuzz-corpus/<reader>
# (seeded from tests/fuzz/<reader>); a crash is saved as BUILD/fuzz-crashes/<reader>-crash-<hash>,
# to be fixed and then committed under tests/fuzz/<reader>/ for the replay test.
#   scripts/fuzz.sh BUILD SECONDS [READER...]     (make fuzz: BUILD=build-asan, FUZZ_SECONDS=20)
# FUZZ_SEED=S (not 0) fixes libFuzzer's seed: from the same corpus, a shorter run then explores a prefix of
# what a longer one did, which is how CI's short run is known clean beforehand.
set -euo pipefail
build=${1:?usage: scripts/fuzz.sh BUILD SECONDS [READER...]}
seconds=${2:?usage: scripts/fuzz.sh BUILD SECONDS [READER...]}
shift 2
root=$(cd "$(dirname "$0")/.." && pwd)
readers=("$@")
if [ ${#readers[@]} -eq 0 ]; then
  for d in "$root"/tests/fuzz/*/; do readers+=("$(basename "$d")"); done
fi
mkdir -p "$build/fuzz-crashes" "$build/fuzz-logs"
# Leaks inside LibTorch's and the allocator's caches are not the readers'; every other report stops the run.
export ASAN_OPTIONS="${ASAN_OPTIONS:-detect_leaks=0:abort_on_error=1}"
export UBSAN_OPTIONS="${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}"
failed=0
printf '%-18s %12s %10s %8s %8s\n' reader executions "exec/s" corpus crashes
for r in "${readers[@]}"; do
  bin="$build/fuzz_$r"
  if [ ! -x "$bin" ]; then
    echo "fuzz: $bin is missing; build it with: cmake --build $build --target fuzz_all" >&2
    exit 1
  fi
  corpus="$build/fuzz-corpus/$r"
  mkdir -p "$corpus"
  log="$build/fuzz-logs/$r.log"
  set +e
  "$bin" -seed="${FUZZ_SEED:-0}" -max_total_time="$seconds" -max_len=262144 -timeout=10 -rss_limit_mb=4096 -print_final_stats=1 \
    -artifact_prefix="$build/fuzz-crashes/$r-" "$corpus" "$root/tests/fuzz/$r" > "$log" 2>&1
  rc=$?
  set -e
  execs=$(grep -o 'stat::number_of_executed_units: *[0-9]*' "$log" | grep -o '[0-9]*$' || echo 0)
  rate=$(grep -o 'stat::average_exec_per_sec: *[0-9]*' "$log" | grep -o '[0-9]*$' || echo 0)
  size=$(find "$corpus" -type f | wc -l)
  crashes=$(find "$build/fuzz-crashes" -name "$r-*" -type f | wc -l)
  printf '%-18s %12s %10s %8s %8s\n' "$r" "${execs:-0}" "${rate:-0}" "$size" "$crashes"
  if [ "$rc" -ne 0 ] || [ "$crashes" -gt 0 ]; then
    failed=1
    echo "fuzz: $r failed (status $rc); its log is $log:" >&2
    grep -m 20 -E 'ERROR|SUMMARY|terminate|what\(\)|#[0-9] ' "$log" >&2 || tail -20 "$log" >&2
  fi
done
if [ "$failed" -ne 0 ]; then
  echo "fuzz: crashes found; inputs in $build/fuzz-crashes" >&2
  exit 1
fi
