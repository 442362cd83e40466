#!/usr/bin/env bash
# The ground-truth rows and baselines of the evaluation protocol (issue 6, docs/benchmarks.md):
# Real, random training sequences, caption retrieval and the noise ladder for motion (Table 1's
# columns), Real and random captions for text (Table 4's). Usage: scripts/eval_baselines.sh BIN DATA OUT [EVALUATOR]
set -euo pipefail
BIN="$1"; DATA="$2"; OUT="$3"; EV="${4:-models/evaluator-small}"
mkdir -p "$OUT"
rm -f "$OUT/motion.md" "$OUT/text.md"
motion() {  # NAME KIND [SIGMA]
  local dir="$OUT/$1"
  [ -f "$dir/manifest.jsonl" ] || "$BIN" eval baseline --data "$DATA" --kind "$2" --sigma "${3:-0}" --out "$dir" >/dev/null
  "$BIN" eval motion --data "$DATA" --generated "$dir" --evaluator "$EV" --name "$1" --markdown "$OUT/motion.md" >/dev/null
}
motion Real real
motion "Random training sequence" random
motion "Retrieval (nearest caption)" retrieval
for s in 0.05 0.1 0.2 0.5 1.0; do motion "Real + noise σ=$s" noise "$s"; done
"$BIN" eval baseline --data "$DATA" --kind real --text --out "$OUT/real.jsonl" >/dev/null
"$BIN" eval baseline --data "$DATA" --kind random --text --out "$OUT/random.jsonl" >/dev/null
"$BIN" eval text --data "$DATA" --generated "$OUT/real.jsonl" --evaluator "$EV" --name "Real captions" --markdown "$OUT/text.md" >/dev/null
"$BIN" eval text --data "$DATA" --generated "$OUT/random.jsonl" --evaluator "$EV" --name "Random training captions" --markdown "$OUT/text.md" >/dev/null
cat "$OUT/motion.md"; echo; cat "$OUT/text.md"
