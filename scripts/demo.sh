#!/usr/bin/env bash
# The main job for now: show the hand model and the object library, and draw them.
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
echo "demo: wrote $OUT/hand_poses.png, $OUT/hand_poses.glb and $OUT/objects.png"
