#!/usr/bin/env bash
# What a kill, a full disk or a NaN leaves of a training run, for each trainer (tokenizer,
# evaluator, language model), against an uninterrupted run of the same command (one thread, so
# runs are bitwise repeatable):
#  - SIGKILL the moment each file of every checkpoint has been written but not yet renamed into
#    place (HOIGPT_FAULT=kill@write#N, every N the run reaches), and at random moments: the folder
#    still loads, and --resume (or, before the first checkpoint, the first command again) ends with
#    the weights of the uninterrupted run;
#  - a file-size limit below the checkpoint's size (ulimit -f): status 1, a message naming the file
#    and the cause, the previous checkpoint untouched, and --resume afterwards ends where the
#    uninterrupted run does;
#  - a NaN loss term (HOIGPT_FAULT=nan@TERM#STEP): status 1, a message naming the term and the
#    step, the checkpoint before it kept.
#   tests/fault_test.sh BUILD/hoigpt
set -uo pipefail
BIN="$1"
source "$(dirname "$0")/shell_support.sh"

"$BIN" data synth --objects mug,box --train 6 --test 2 --seed 3 --out "$OUT/data" >/dev/null 2>&1 || { echo "FAIL: data synth"; exit 1; }
TOKBASE="$OUT/tokbase"
"$BIN" --threads 1 tokenizer train --preset tiny --data "$OUT/data" --out "$TOKBASE" --steps 2 >/dev/null 2>&1 || { echo "FAIL: tokenizer for the LM"; exit 1; }

# Each trainer: the command for run folder $1 (6 steps, checkpoints every 2), the weights file to compare, and the
# loss term to poison.
tok_cmd() { "$BIN" --threads 1 tokenizer train --preset tiny --data "$OUT/data" --out "$1" --steps 6 --save-every 2 --log-every 1 "${@:2}"; }
ev_cmd() { "$BIN" --threads 1 eval train-evaluator --data "$OUT/data" --out "$1" --steps 6 --batch 4 --save-every 2 --log-every 1 "${@:2}"; }
lm_cmd() {
  "$BIN" --threads 1 train --data "$OUT/data" --tokenizer "$TOKBASE" --corpus "$OUT/corpus" --out "$1" --stage instruct \
    --lm tiny --spm-vocab 120 --steps 6 --batch 4 --save-every 2 --log-every 1 --val-every 100 --val-examples 2 \
    --val-rprecision 0 "${@:2}"
}
weights_of() {  # trainer folder
  case "$1" in lm) echo "$2/lm/model.safetensors" ;; *) echo "$2/model.safetensors" ;; esac
}

# Continues folder $2 of trainer $1 after an interruption: --resume when a checkpoint exists, else the first command.
continue_run() {
  if [ -f "$2/train_state.safetensors" ]; then "${1}_cmd" "$2" --resume; else "${1}_cmd" "$2"; fi
}

check_trainer() {  # trainer term
  local t="$1" term="$2" ref="$OUT/$1-ref" ref4="$OUT/$1-ref4" rc
  "${t}_cmd" "$ref" >/dev/null 2>"$OUT/$t-ref.log" || { fail "$t: the uninterrupted run failed"; cat "$OUT/$t-ref.log"; return; }
  "${t}_cmd" "$ref4" --stop-after 4 >/dev/null 2>&1 || { fail "$t: the run to step 4 failed"; return; }
  local want; want="$(weights_of "$t" "$ref")"

  # SIGKILL after each written file, before it is renamed into place.
  local n=1 kills=0
  while [ "$n" -le 80 ]; do
    local f="$OUT/$t-kill$n"
    HOIGPT_FAULT="kill@write#$n" "${t}_cmd" "$f" >/dev/null 2>"$OUT/$t-kill.log"; rc=$?
    if [ "$rc" = 0 ]; then break; fi  # the run writes fewer than n files
    [ "$rc" = 137 ] || { fail "$t: kill@write#$n exited $rc, want 137 (SIGKILL)"; sed -n 1,5p "$OUT/$t-kill.log"; }
    kills=$((kills + 1))
    continue_run "$t" "$f" >/dev/null 2>"$OUT/$t-cont.log" || { fail "$t: after kill@write#$n the run did not continue"; sed -n 1,5p "$OUT/$t-cont.log"; }
    cmp -s "$(weights_of "$t" "$f")" "$want" || fail "$t: after kill@write#$n the continued run ended with other weights"
    rm -rf "$f"
    n=$((n + 1))
  done
  [ "$kills" -ge 4 ] || fail "$t: only $kills kill points inside its checkpoints"
  echo "$t: $kills kills inside file writes, each continued to the uninterrupted run's weights"

  # SIGKILL at random moments.
  local i
  for i in 1 2 3; do
    local f="$OUT/$t-rand$i"
    # Its own process group (job control on), so that the kill reaches hoigpt and not only the subshell.
    set -m
    "${t}_cmd" "$f" >/dev/null 2>&1 &
    local pid=$!
    set +m
    sleep "$(awk -v s="$RANDOM" 'BEGIN { srand(s); printf "%.2f", 0.3 + 2.5 * rand() }')"
    kill -9 -- "-$pid" 2>/dev/null
    wait "$pid" 2>/dev/null
    continue_run "$t" "$f" >/dev/null 2>"$OUT/$t-cont.log" || { fail "$t: after a random kill the run did not continue"; sed -n 1,5p "$OUT/$t-cont.log"; }
    cmp -s "$(weights_of "$t" "$f")" "$want" || fail "$t: after a random kill the continued run ended with other weights"
  done

  # A file-size limit below the checkpoint's size: a clear error, the step-4 checkpoint untouched.
  local d="$OUT/$t-disk"
  cp -r "$ref4" "$d"
  local before; before="$(md5sum "$d/train_state.safetensors" | cut -d' ' -f1)"
  local err; err="$( (ulimit -f 4; "${t}_cmd" "$d" --resume) 2>&1 >/dev/null)"; rc=$?
  [ "$rc" = 1 ] || fail "$t: under ulimit -f the run exited $rc, want 1"
  grep -q "File too large" <<<"$err" || fail "$t: under ulimit -f the message was '$(tail -1 <<<"$err")', want the cause"
  grep -q "writing '.*' failed" <<<"$err" || fail "$t: under ulimit -f the message names no file: '$(tail -1 <<<"$err")'"
  grep -qi "terminate\|Aborted\|Segmentation" <<<"$err" && fail "$t: under ulimit -f the process crashed"
  [ "$(md5sum "$d/train_state.safetensors" | cut -d' ' -f1)" = "$before" ] || fail "$t: the full disk changed the last checkpoint"
  ls "$d" | grep -q "\.tmp\." && fail "$t: the full disk left temporary files: $(ls "$d")"
  "${t}_cmd" "$d" --resume >/dev/null 2>&1 || fail "$t: --resume after the full disk failed"
  cmp -s "$(weights_of "$t" "$d")" "$want" || fail "$t: --resume after the full disk ended with other weights"

  # A NaN loss term at step 5: the error names it, the step-4 checkpoint is the one kept.
  local nf="$OUT/$t-nan"
  err="$(HOIGPT_FAULT="nan@$term#5" "${t}_cmd" "$nf" 2>&1 >/dev/null)"; rc=$?
  [ "$rc" = 1 ] || fail "$t: nan@$term#5 exited $rc, want 1"
  grep -q "loss term '$term' became NaN at step 5" <<<"$err" || fail "$t: nan@$term#5 said '$(tail -1 <<<"$err")'"
  cmp -s "$nf/train_state.safetensors" "$ref4/train_state.safetensors" || fail "$t: after the NaN the last checkpoint is not step 4's"
  "${t}_cmd" "$nf" --resume >/dev/null 2>&1 || fail "$t: --resume after the NaN failed"
  cmp -s "$(weights_of "$t" "$nf")" "$want" || fail "$t: --resume after the NaN ended with other weights"
  echo "$t: random kills, the full disk and the NaN checked"
}

check_trainer tok recon
check_trainer ev contrastive
check_trainer lm t2hoi

# A malformed fault spec is an error naming the variable.
err="$(HOIGPT_FAULT="boom" "$BIN" --threads 1 tokenizer train --preset tiny --data "$OUT/data" --out "$OUT/bad" --steps 2 2>&1 >/dev/null)"
grep -q "HOIGPT_FAULT: 'boom'" <<<"$err" || fail "a malformed HOIGPT_FAULT said '$err'"

finish faults
