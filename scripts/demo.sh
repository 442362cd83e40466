#!/usr/bin/env bash
# The main job for now: show the hand model and the object library, synthesise a small HOI
# dataset with the data engine, and draw one of its sequences.
set -euo pipefail
BUILD="${1:-build}"
BIN="$BUILD/hoigpt"
OUT="${HOIGPT_DEMO_OUT:-out/demo}"
mkdir -p "$OUT"

echo "== hoigpt hand info"
"$BIN" hand info
echo
echo "== hoigpt objects list"
"$BIN" objects list
echo
"$BIN" hand show --pose all --png "$OUT/hand_poses.png" --glb "$OUT/hand_poses.glb"
"$BIN" objects show all --png "$OUT/objects.png"
echo
echo "== hoigpt data synth (a small set; the full default set is 5600 + 500 sequences)"
"$BIN" data synth --out "$OUT/data" --train 54 --test 10 --seed 0 --force
echo
echo "== hoigpt data stats"
"$BIN" data stats "$OUT/data"
# A sequence with three or more actions, for the filmstrip.
LINE="$(grep -m 1 '"name".*"name".*"name"' "$OUT/data/manifest.jsonl" || head -n 1 "$OUT/data/manifest.jsonl")"
ID="$(sed 's/.*"id":"\([^"]*\)".*/\1/' <<<"$LINE")"
"$BIN" data show "$OUT/data" "$ID" --png "$OUT/sequence.png" --glb "$OUT/sequence.glb"
echo "demo: wrote $OUT/hand_poses.png, $OUT/hand_poses.glb, $OUT/objects.png, the dataset $OUT/data,"
echo "      and $OUT/sequence.png / $OUT/sequence.glb (sequence $ID)"
