# Sourced by the shell tests (cli, faults, lm_reference): a scratch folder $OUT removed at exit,
# `fail REASON` to count a failed check, and `finish NAME` to end with the tally (status 1 when
# any check failed).
OUT="$(mktemp -d)"
trap 'rm -rf "$OUT"' EXIT
fails=0
fail() { echo "FAIL: $*"; fails=$((fails + 1)); }
finish() {
  if [ "$fails" -gt 0 ]; then
    echo "$1: $fails check(s) failed"
    exit 1
  fi
  echo "$1: all checks passed"
}
