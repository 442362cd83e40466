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
echo
echo "== hoigpt data synth --profile long (whole multi-action interactions, 10-40 s; a few of them)"
"$BIN" data synth --profile long --out "$OUT/long" --train 4 --test 2 --seed 0 --force
LONG_ID="$(sed -n 's/.*"id":"\([^"]*\)".*/\1/p' "$OUT/long/manifest.jsonl" | head -n 1)"
"$BIN" data show "$OUT/long" "$LONG_ID" --png "$OUT/long_sequence.png" --glb "$OUT/long_sequence.glb" --panels 10
echo
MODEL="${HOIGPT_TOKENIZER:-models/tokenizer-small}"
echo "== hoigpt tokenizer (the shipped small model, $MODEL)"
"$BIN" tokenizer eval --ckpt "$MODEL" --data "$OUT/data" --split test --iv-frames 60 --evaluator models/evaluator-small
"$BIN" tokenizer encode --ckpt "$MODEL" --data "$OUT/data" --split test --out "$OUT/tokens"
TID="$(sed -n 's/.*"id":"\(test_[^"]*\)".*/\1/p' "$OUT/tokens/tokens.jsonl" | head -n 1)"
echo "tokens of $TID: $(sed -n "s/.*\"id\":\"$TID\".*\"tokens\":\"\([^\"]*\)\".*/\1/p" "$OUT/tokens/tokens.jsonl" | cut -c1-120) ..."
"$BIN" tokenizer decode --ckpt "$MODEL" --tokens "$OUT/tokens" --out "$OUT/decoded"
"$BIN" data show "$OUT/data" "$TID" --png "$OUT/original.png"
"$BIN" data show "$OUT/decoded" "$TID" --png "$OUT/reconstruction.png" --glb "$OUT/reconstruction.glb"
echo
echo "== hoigpt eval (the shipped evaluator): the reconstructions read through the paper's protocol"
echo "   (R-Precision batches of 5 here: the demo's test split holds 10 sequences, the protocol uses 32)"
"$BIN" eval motion --data "$OUT/data" --generated "$OUT/decoded" --evaluator models/evaluator-small --batch 5 \
  --repeats 5 --iv-sequences 4 --name "tokenizer reconstruction"
echo
HOIGPT_MODEL="${HOIGPT_MODEL:-models/hoigpt-small}"
rm -rf "$OUT/generated" "$OUT/predicted"  # earlier demo runs
echo "== hoigpt generate (the shipped HOIGPT model, $HOIGPT_MODEL): text -> HOI"
echo "   (the second sentence is a test-split caption: an object/action combination no training sequence has)"
"$BIN" generate --model "$HOIGPT_MODEL" --seconds 4 --out "$OUT/generated" --png "$OUT/generated.png" --glb "$OUT/generated.glb" \
  "The right hand picks up the mug and drinks from it." \
  "The right hand picks the bowl up, and then turns it over."
echo
echo "== hoigpt caption / complete --predict (test sequence $TID of the small set)"
"$BIN" caption --model "$HOIGPT_MODEL" --data "$OUT/data" "$TID"
"$BIN" complete --model "$HOIGPT_MODEL" --data "$OUT/data" "$TID" --predict --out "$OUT/predicted" --png "$OUT/predicted.png"
echo "demo: wrote $OUT/hand_poses.png, $OUT/hand_poses.glb, $OUT/objects.png, the dataset $OUT/data,"
echo "      $OUT/sequence.png / $OUT/sequence.glb (sequence $ID), $OUT/long_sequence.png / .glb (long sequence $LONG_ID),"
echo "      the token corpus $OUT/tokens, $OUT/original.png next to $OUT/reconstruction.png (.glb) of $TID,"
echo "      and HOIGPT's $OUT/generated.png / .glb (two sentences) and $OUT/predicted.png ($TID predicted from its first fifth)"
