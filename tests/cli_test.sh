#!/usr/bin/env bash
# End-to-end checks of the hoigpt CLI: facts the issue promises, pictures written, and bad input
# answered with a message and exit status 1.
set -uo pipefail
BIN="$1"
source "$(dirname "$0")/shell_support.sh"

# hand info --json: 16 joints, 21 keypoints, 1360 vertices per hand, wrist-middle tip 0.15-0.22 m
info="$("$BIN" hand info --json)" || fail "hand info exited non-zero"
[ "$(grep -c '"joints": 16' <<<"$info")" = 2 ] || fail "hand info: 16 joints for both hands"
[ "$(grep -c '"keypoints": 21' <<<"$info")" = 2 ] || fail "hand info: 21 keypoints for both hands"
[ "$(grep -c '"vertices": 1360' <<<"$info")" = 2 ] || fail "hand info: 1360 vertices for both hands"
for d in $(grep -o '"wrist_to_middle_tip_m": [0-9.]*' <<<"$info" | awk '{print $2}'); do
  awk -v d="$d" 'BEGIN { exit !(d >= 0.15 && d <= 0.22) }' || fail "wrist to middle tip $d m outside 0.15-0.22"
done

# objects list --json: >= 17 objects, >= 5 articulated, each with a size
list="$("$BIN" objects list --json)" || fail "objects list exited non-zero"
n=$(grep -c '"category":' <<<"$list")
na=$(grep -c '"category": "articulated"' <<<"$list")
ns=$(grep -c '"size_m":' <<<"$list")
[ "$n" -ge 17 ] || fail "objects list: $n objects, want >= 17"
[ "$na" -ge 5 ] || fail "objects list: $na articulated, want >= 5"
[ "$ns" = "$n" ] || fail "objects list: $ns sizes for $n objects"

# pictures
"$BIN" hand show --pose fist --side right --png "$OUT/fist.png" --glb "$OUT/fist.glb" >/dev/null || fail "hand show"
[ "$(head -c 8 "$OUT/fist.png" | od -An -tx1 | tr -d ' ')" = "89504e470d0a1a0a" ] || fail "hand show: not a PNG"
[ "$(head -c 4 "$OUT/fist.glb")" = "glTF" ] || fail "hand show: not a glb"
"$BIN" objects show laptop --png "$OUT/laptop.png" >/dev/null || fail "objects show laptop"
[ -s "$OUT/laptop.png" ] || fail "objects show: no picture"

# bad input: message naming the thing, exit status 1
expect_error() {  # expected-substring command...
  local want="$1"; shift
  local err rc
  err="$("$@" 2>&1 >/dev/null)"; rc=$?
  [ "$rc" = 1 ] || fail "'$*' exited $rc, want 1"
  grep -q -- "$want" <<<"$err" || fail "'$*' said '$err', want '$want'"
}
# unknown commands name themselves and list the valid ones; parse errors exit 1 with the help to see
expect_error "'hoigpt foo' is no command; the commands of 'hoigpt' are: data, eval" "$BIN" foo
expect_error "'hoigpt data foo' is no command; the commands of 'hoigpt data' are: validate, stats" "$BIN" data foo
expect_error "'hoigpt foo' is no command" "$BIN" foo --help
expect_error "'hoigpt data' needs a command" "$BIN" data
expect_error "not expected: .*--bogus (see hoigpt data stats --help)" "$BIN" data stats --bogus 3 "$OUT"
"$BIN" data stats --help >/dev/null || fail "data stats --help exited non-zero"
expect_error "unknown object 'spaceship'" "$BIN" objects show spaceship --png "$OUT/x.png"
expect_error "unknown hand pose 'wave'" "$BIN" hand show --pose wave --png "$OUT/x.png"
expect_error "does not exist" "$BIN" data validate "$OUT/none"
expect_error "outside box's articulation range" "$BIN" objects show box --angle 5 --png "$OUT/x.png"
mkdir -p "$OUT/ds" && echo '{"id": "a"' > "$OUT/ds/manifest.jsonl"
expect_error "manifest.jsonl:1: not valid JSON" "$BIN" data validate "$OUT/ds"

# data stats / data show: a missing folder, an unknown sequence id (the manifest alone is read)
expect_error "does not exist" "$BIN" data stats "$OUT/none"
mkdir -p "$OUT/ds1" && echo '{"id": "train_a", "split": "train", "object": "cube", "n_frames": 4, "fps": 20, "captions": ["A cube."], "actions": [], "contact": {"left": false, "right": false}}' > "$OUT/ds1/manifest.jsonl"
expect_error "no sequence 'nope'" "$BIN" data show "$OUT/ds1" nope --png "$OUT/x.png"
expect_error "it holds 1: 'train_a'" "$BIN" data show "$OUT/ds1" nope --png "$OUT/x.png"

# data synth: a small set, valid, byte-identical for the same seed, different for another
syn() { "$BIN" data synth --objects mug,box --train 6 --test 2 --out "$@" >/dev/null 2>"$OUT/synth.log"; }
syn "$OUT/synA" --seed 3 || { fail "data synth exited non-zero"; cat "$OUT/synth.log"; }
syn "$OUT/synB" --seed 3 || fail "data synth (second run) exited non-zero"
syn "$OUT/synC" --seed 4 || fail "data synth (other seed) exited non-zero"
diff -r "$OUT/synA" "$OUT/synB" >/dev/null || fail "data synth: same seed gave different files"
cmp -s "$OUT/synA/manifest.jsonl" "$OUT/synC/manifest.jsonl" && fail "data synth: another seed gave the same manifest"
[ "$(wc -l <"$OUT/synA/manifest.jsonl")" = 8 ] || fail "data synth: want 8 manifest lines"
[ "$(grep -c '"split":"test"' "$OUT/synA/manifest.jsonl")" = 2 ] || fail "data synth: want 2 test sequences"
"$BIN" data validate "$OUT/synA" >/dev/null || fail "data validate of a synthesised set"
grep -q "progress\|sequences" "$OUT/synth.log" || fail "data synth: no progress on stderr"
expect_error "already holds a dataset" "$BIN" data synth --objects mug --train 2 --test 1 --out "$OUT/synA"
expect_error "unknown object 'spaceship'" "$BIN" data synth --objects spaceship --train 2 --test 1 --out "$OUT/synD"
expect_error "unknown --profile 'huge'" "$BIN" data synth --profile huge --objects mug --train 2 --test 1 --out "$OUT/synE"
# the long profile: whole multi-action interactions, longer than the default's 196 frames
"$BIN" data synth --profile long --objects mug --train 3 --test 1 --seed 1 --out "$OUT/synL" >/dev/null 2>&1 || fail "data synth --profile long exited non-zero"
[ "$(wc -l <"$OUT/synL/manifest.jsonl")" = 4 ] || fail "data synth --profile long: want 4 manifest lines"
"$BIN" data stats "$OUT/synL" --json >"$OUT/synL.json" 2>/dev/null || fail "data stats of the long set exited non-zero"
grep -q '"hand_peak_speed_median_mps"' "$OUT/synL.json" || fail "data stats: no motion group in the JSON"
"$BIN" data stats "$OUT/synA" 2>/dev/null | grep -q "hand speed median" || fail "data stats: no motion table in the text output"
# data refine: a valid set with the same sequences; never over its input or another set
"$BIN" data refine "$OUT/synA" --out "$OUT/synR" --steps 3 2>/dev/null | grep -q "8 sequences" || fail "data refine exited non-zero"
"$BIN" data validate "$OUT/synR" >/dev/null || fail "data validate of a refined set"
cmp -s <(grep -o '"id":"[^"]*"' "$OUT/synA/manifest.jsonl") <(grep -o '"id":"[^"]*"' "$OUT/synR/manifest.jsonl") || fail "data refine: other sequences"
expect_error "already holds a dataset" "$BIN" data refine "$OUT/synA" --out "$OUT/synR"
expect_error "not the input" "$BIN" data refine "$OUT/synA" --out "$OUT/synA"
# tokenizer: a tiny model trains with checkpoints, resumes, refuses to overwrite, encodes a
# corpus with the <hoi> text form, decodes it to a valid dataset and evaluates it
TOK="$OUT/tok"
"$BIN" tokenizer train --preset tiny --data "$OUT/synA" --out "$TOK" --steps 6 --save-every 3 --log-every 1 --stop-after 3 >/dev/null 2>"$OUT/tok.log" || { fail "tokenizer train exited non-zero"; cat "$OUT/tok.log"; }
for f in config.json model.safetensors train_state.safetensors log.jsonl loss.png; do [ -s "$TOK/$f" ] || fail "tokenizer train: no $f"; done
grep -q "steps" "$OUT/tok.log" || fail "tokenizer train: no progress on stderr"
"$BIN" tokenizer train --preset tiny --data "$OUT/synA" --out "$TOK" --steps 6 --resume 2>"$OUT/tok2.log" | grep -q "6 steps" || fail "tokenizer train --resume did not reach step 6"
grep -q "resuming at step 3" "$OUT/tok2.log" || fail "tokenizer train --resume did not start at step 3"
expect_error "pass --resume" "$BIN" tokenizer train --preset tiny --data "$OUT/synA" --out "$TOK" --steps 6
"$BIN" tokenizer encode --ckpt "$TOK" --data "$OUT/synA" --out "$OUT/tokens" >/dev/null 2>&1 || fail "tokenizer encode exited non-zero"
[ "$(grep -c '"tokens":"<hoi> <hand_[0-9]*> <hand_[0-9]*> <obj_[0-9]*>.* </hoi>"' "$OUT/tokens/tokens.jsonl")" = 8 ] || fail "tokenizer encode: want 8 lines with the <hoi> text form"
"$BIN" tokenizer decode --ckpt "$TOK" --tokens "$OUT/tokens" --out "$OUT/decoded" >/dev/null 2>&1 || fail "tokenizer decode exited non-zero"
"$BIN" data validate "$OUT/decoded" >/dev/null || fail "tokenizer decode: the decoded dataset does not validate"
ev="$("$BIN" tokenizer eval --ckpt "$TOK" --data "$OUT/synA" --max-sequences 2 --iv-frames 4 --json 2>/dev/null)" || fail "tokenizer eval exited non-zero"
grep -q '"hand_mpjpe_mm"' <<<"$ev" || fail "tokenizer eval: no hand_mpjpe_mm"
grep -q '"perplexity"' <<<"$ev" || fail "tokenizer eval: no codebook perplexity"
expect_error "not a model folder" "$BIN" tokenizer eval --ckpt "$OUT/none" --data "$OUT/synA"
evr="$("$BIN" tokenizer eval --ckpt "$TOK" --data "$OUT/synA" --max-sequences 2 --iv-frames 4 --refine 3 --json 2>/dev/null)" || fail "tokenizer eval --refine exited non-zero"
grep -q '"refine_steps": 3' <<<"$evr" || fail "tokenizer eval --refine: refine_steps not reported"
"$BIN" tokenizer decode --ckpt "$TOK" --tokens "$OUT/tokens" --out "$OUT/decoded_refined" --refine 3 >/dev/null 2>&1 || fail "tokenizer decode --refine exited non-zero"
"$BIN" data validate "$OUT/decoded_refined" >/dev/null || fail "tokenizer decode --refine: the decoded dataset does not validate"
# A model folder's decode.refine_steps is the default; --refine overrides it.
cp -r "$TOK" "$OUT/tokref" && sed -i 's/"refine_steps": 0/"refine_steps": 2/' "$OUT/tokref/config.json"
grep -q '"refine_steps": 2' "$OUT/tokref/config.json" || fail "tokenizer config.json has no decode.refine_steps to set"
evd="$("$BIN" tokenizer eval --ckpt "$OUT/tokref" --data "$OUT/synA" --max-sequences 2 --iv-frames 4 --json 2>/dev/null)" || fail "tokenizer eval (folder refinement) exited non-zero"
grep -q '"refine_steps": 2' <<<"$evd" || fail "tokenizer eval: the model folder's decode.refine_steps was not used"
evo="$("$BIN" tokenizer eval --ckpt "$OUT/tokref" --data "$OUT/synA" --max-sequences 2 --iv-frames 4 --refine 0 --json 2>/dev/null)" || fail "tokenizer eval --refine 0 exited non-zero"
grep -q '"refine_steps": 0' <<<"$evo" || fail "tokenizer eval --refine 0 did not turn the folder's refinement off"
# Code search: --search N on eval and encode; a model folder's encode.search_sweeps is the default.
evs="$("$BIN" tokenizer eval --ckpt "$TOK" --data "$OUT/synA" --max-sequences 2 --iv-frames 4 --search 1 --json 2>/dev/null)" || fail "tokenizer eval --search exited non-zero"
grep -q '"search_sweeps": 1' <<<"$evs" || fail "tokenizer eval --search: search_sweeps not reported"
"$BIN" tokenizer encode --ckpt "$TOK" --data "$OUT/synA" --split test --out "$OUT/tokens_searched" --search 1 >/dev/null 2>&1 || fail "tokenizer encode --search exited non-zero"
[ "$(grep -c '"tokens":"<hoi> <hand_[0-9]*> <hand_[0-9]*> <obj_[0-9]*>.* </hoi>"' "$OUT/tokens_searched/tokens.jsonl")" = 2 ] || fail "tokenizer encode --search: want 2 test lines with the <hoi> text form"
sed -i 's/"search_sweeps": 0/"search_sweeps": 1/; s/"search_penetration": 0.0/"search_penetration": 2.0/' "$OUT/tokref/config.json"
evf="$("$BIN" tokenizer eval --ckpt "$OUT/tokref" --data "$OUT/synA" --max-sequences 1 --iv-frames 4 --refine 0 --json 2>/dev/null)" || fail "tokenizer eval (folder search) exited non-zero"
grep -q '"search_sweeps": 1' <<<"$evf" || fail "tokenizer eval: the model folder's encode.search_sweeps was not used"
grep -q '"search_penetration": 2.0' <<<"$evf" || fail "tokenizer eval: the model folder's encode.search_penetration was not used"
evt="$("$BIN" tokenizer eval --ckpt "$OUT/tokref" --data "$OUT/synA" --max-sequences 1 --iv-frames 4 --refine 0 2>/dev/null)" || fail "tokenizer eval (text) exited non-zero"
grep -q 'with penetration weight 2[^.0-9]' <<<"$evt" || fail "tokenizer eval: the text header should print the weight as 2, got: $(head -1 <<<"$evt")"
grep -q 'hand MPJPE  *[0-9.]* mm' <<<"$evt" || fail "tokenizer eval: the text form has no hand MPJPE line"
expect_error "search takes a number of sweeps" "$BIN" tokenizer eval --ckpt "$TOK" --data "$OUT/synA" --search -1
tb="$("$BIN" --threads 1 tokenizer bench --data "$OUT/synA" --ckpt "$OUT/tokref" --presets tiny --steps 1 --sequences 2 2>/dev/null)" || fail "tokenizer bench exited non-zero"
for k in codec codec_searched codec_refined; do grep -q "\"$k\"" <<<"$tb" || fail "tokenizer bench: no $k for a folder that searches and refines"; done
# tokenizer bench --same-work: the official tokenizer's graph; at width 32 its parameter count is
# the official PyTorch model's at the same sizes (171693, printed by bench/hoi_tokenizer_torch.py)
sw="$("$BIN" --threads 1 tokenizer bench --same-work --widths 32,16 --batch 2 --window 16 --steps 1 --forward-batch 4 2>/dev/null)" || fail "tokenizer bench --same-work exited non-zero"
grep -q '"parameters":171693,' <<<"$sw" || fail "tokenizer bench --same-work: width 32 should have the official model's 171693 parameters: $sw"
grep -q '"forward_frames_per_s"' <<<"$sw" || fail "tokenizer bench --same-work: no encode+decode speed: $sw"
expect_error "a positive multiple of 4 frames" "$BIN" tokenizer bench --same-work --window 6
expect_error "only --same-work runs without one" "$BIN" tokenizer bench --steps 1
# scaling: the tokenizer and LM stages at two sizes each, a table row per size and a plot
sc="$("$BIN" --threads 1 scaling --data "$OUT/synA" --tokenizer-preset tiny --windows 8,16 --tokenizer-batch 2 \
  --lm-preset tiny --lengths 8,16 --lm-batch 1 --steps 1 --png "$OUT/scaling.png" 2>/dev/null)" || fail "scaling exited non-zero"
[ "$(grep -c ' frames | \| tokens | ' <<<"$sc")" = 4 ] || fail "scaling: want 4 table rows, got: $sc"
[ -s "$OUT/scaling.png" ] || fail "scaling: no plot written"
expect_error "does not exist; create it first" "$BIN" scaling --data "$OUT/synA" --png "$OUT/none/s.png"
# --init: a fine-tune from a model folder; not together with --resume.
"$BIN" tokenizer train --preset tiny --data "$OUT/synA" --out "$OUT/tokft" --init "$TOK" --steps 2 >/dev/null 2>"$OUT/tokft.log" || { fail "tokenizer train --init exited non-zero"; cat "$OUT/tokft.log"; }
grep -q "starting from the weights of" "$OUT/tokft.log" || fail "tokenizer train --init did not say where it started"
expect_error "pass one of them" "$BIN" tokenizer train --preset tiny --data "$OUT/synA" --out "$OUT/tokft" --init "$TOK" --resume
expect_error "refine takes a number of steps" "$BIN" tokenizer decode --ckpt "$TOK" --tokens "$OUT/tokens" --out "$OUT/dec3" --refine -1
expect_error "needs tokens.safetensors" "$BIN" tokenizer decode --ckpt "$TOK" --tokens "$OUT/none" --out "$OUT/dec2"
head -c 100 "$TOK/model.safetensors" > "$OUT/trunc.safetensors" && mkdir -p "$OUT/tokbad" && cp "$TOK/config.json" "$OUT/tokbad/" && mv "$OUT/trunc.safetensors" "$OUT/tokbad/model.safetensors"
expect_error "model.safetensors" "$BIN" tokenizer encode --ckpt "$OUT/tokbad" --data "$OUT/synA" --out "$OUT/tokens2"


# lm text tokenizer: a unigram vocabulary trained on caption lines (T5's ids), HOI tokens and
# extra ids as single ids, text and ids round trips, bad input answered clearly
hands=("The left hand" "The right hand" "Both hands" "A person")
verbs=("picks up" "puts down" "rotates" "opens" "closes" "lifts" "pours from" "passes" "shakes" "grabs")
objs=(mug box bottle laptop bowl knife phone cup teapot jar)
for i in $(seq 0 299); do
  echo "${hands[i % 4]} ${verbs[(i / 4) % 10]} the ${objs[(i * 7 + i / 40) % 10]}, then ${verbs[(i * 3 + 1) % 10]} it $((i % 10)) times."
done >"$OUT/captions.txt"
TXT="$OUT/text_tok"
"$BIN" lm train-spm --input "$OUT/captions.txt" --vocab 60 --out "$TXT" >"$OUT/spm.log" 2>&1 || { fail "lm train-spm exited non-zero"; cat "$OUT/spm.log"; }
grep -q "60 SentencePiece pieces + 100 extra ids = 160 tokens" "$OUT/spm.log" || fail "lm train-spm: no summary line"
for f in spiece.model tokenizer_config.json special_tokens_map.json added_tokens.json; do [ -s "$TXT/$f" ] || fail "lm train-spm: no $f"; done
grep -q '"tokenizer_class": "T5Tokenizer"' "$TXT/tokenizer_config.json" || fail "lm train-spm: tokenizer_config.json is not T5Tokenizer's"
hoi="<hoi> <hand_12> <hand_507> <obj_3> </hoi>"
tok="$("$BIN" lm tokenize --model "$TXT" --hoi-codes 512,512 --text "$hoi")" || fail "lm tokenize exited non-zero"
grep -qx "ids: 160,175,670,678,161,1" <<<"$tok" || fail "lm tokenize: HOI tokens are not single ids (want 160,175,670,678,161,1): $tok"
grep -qx "pieces: $hoi </s>" <<<"$tok" || fail "lm tokenize: pieces line: $tok"
[ "$("$BIN" lm detokenize --model "$TXT" --hoi-codes 512,512 --ids 160,175,670,678,161,1)" = "$hoi" ] || fail "lm detokenize: the HOI tokens do not round-trip"
text="Both hands open the box, then lift it 3 times."
ids="$("$BIN" lm tokenize --model "$TXT" --text "$text" | sed -n 's/^ids: //p')"
[ "$("$BIN" lm detokenize --model "$TXT" --ids "$ids")" = "$text" ] || fail "lm tokenize/detokenize: '$text' does not round-trip (ids $ids)"
"$BIN" lm tokenize --model "$TXT" --text "$text" --json | grep -q '"pieces"' || fail "lm tokenize --json: no pieces"
[ "$("$BIN" lm detokenize --model "$TXT" --ids 3,159,1,0)" = "" ] || fail "lm detokenize: <extra_id_0>, eos and pad should be dropped"
[ "$("$BIN" lm detokenize --model "$TXT" --ids 159,1,0 --keep-special)" = "<extra_id_0>" ] || fail "lm detokenize --keep-special: want <extra_id_0>"
expect_error "outside this tokenizer's vocabulary" "$BIN" lm detokenize --model "$TXT" --ids 9999
expect_error "is not a non-negative integer" "$BIN" lm detokenize --model "$TXT" --ids 1,x
expect_error "already holds a text tokenizer" "$BIN" lm train-spm --input "$OUT/captions.txt" --vocab 60 --out "$TXT"
expect_error "Choose a --vocab" "$BIN" lm train-spm --input "$OUT/captions.txt" --vocab 5000 --out "$OUT/tok_big"
expect_error "does not exist" "$BIN" lm train-spm --input "$OUT/none.txt" --vocab 60 --out "$OUT/tok_none"
expect_error "does not exist" "$BIN" lm tokenize --model "$OUT/none" --text hi
mkdir -p "$OUT/text_bad" && head -c 1000 "$TXT/spiece.model" >"$OUT/text_bad/spiece.model"
expect_error "spiece.model is not a valid SentencePiece model" "$BIN" lm tokenize --model "$OUT/text_bad" --text hi

# lm model: init in the Hugging Face layout, forward logits, generate (cached = uncached, beams,
# sampling), a model with the text tokenizer and HOI tokens under the grammar, bench, bad input
LM="$OUT/lm_tiny"
"$BIN" lm init --preset tiny --out "$LM" | grep -q "tiny (57984 parameters, vocabulary 128)" || fail "lm init: no summary line"
for f in config.json model.safetensors; do [ -s "$LM/$f" ] || fail "lm init: no $f"; done
grep -q '"model_type": "t5"' "$LM/config.json" || fail "lm init: config.json is not a T5 config"
fw="$("$BIN" lm forward --model "$LM" --encoder-ids 5,6,7 --decoder-ids 0,9 --json)" || fail "lm forward exited non-zero"
grep -q '"shape":\[2,128\]' <<<"$fw" || fail "lm forward --json: want shape [2,128]: ${fw:0:80}"
g1="$("$BIN" lm generate --model "$LM" --input-ids 5,6,7 --input-ids 8,9 --max-new-tokens 12 --min-new-tokens 12)" || fail "lm generate exited non-zero"
g2="$("$BIN" lm generate --model "$LM" --input-ids 5,6,7 --input-ids 8,9 --max-new-tokens 12 --min-new-tokens 12 --no-cache)"
[ -n "$g1" ] && [ "$g1" = "$g2" ] || fail "lm generate: cached and uncached decoding differ: $g1 / $g2"
[ "$(grep -c '^\[[01]\] ' <<<"$g1")" = 2 ] || fail "lm generate: want one line per input: $g1"
beams="$("$BIN" lm generate --model "$LM" --input-ids 5,6,7 --num-beams 4 --num-return-sequences 3 --max-new-tokens 8 --json)" || fail "lm generate --num-beams exited non-zero"
[ "$(grep -c '"rank"' <<<"$beams")" = 3 ] || fail "lm generate --num-beams 4 --num-return-sequences 3: want 3 outputs"
s1="$("$BIN" --seed 3 lm generate --model "$LM" --input-ids 5,6 --sample --temperature 2 --max-new-tokens 10 --min-new-tokens 10)"
s2="$("$BIN" --seed 3 lm generate --model "$LM" --input-ids 5,6 --sample --temperature 2 --max-new-tokens 10 --min-new-tokens 10)"
[ "$s1" = "$s2" ] || fail "lm generate --sample: the same seed gave different tokens"
LMH="$OUT/lm_hoi"
"$BIN" lm init --preset tiny --tokenizer "$TXT" --hoi-codes 8,8 --out "$LMH" | grep -q "vocabulary 179" || fail "lm init --tokenizer --hoi-codes 8,8: want vocabulary 160 + 19 = 179"
[ -s "$LMH/spiece.model" ] || fail "lm init --tokenizer: the tokenizer was not copied in"
gh="$("$BIN" lm generate --model "$LMH" --input "pick up the mug" --grammar hoi --max-new-tokens 14 --json)" || fail "lm generate --grammar hoi exited non-zero"
grep -Eq '"text": "<hoi>( <hand_[0-7]> <hand_[0-7]> <obj_[0-7]>)+ </hoi>"' <<<"$gh" || fail "lm generate --grammar hoi: not one whole HOI stream: $gh"
bench="$("$BIN" --threads 1 lm bench --presets tiny --batches 1,2 --tokens 6 --train-batch 2 --train-steps 1 --gemm 128 2>/dev/null)" || fail "lm bench exited non-zero"
for k in gemm_gflops cached_tokens_per_s uncached_tokens_per_s speedup roofline_fraction; do grep -q "\"$k\"" <<<"$bench" || fail "lm bench: no $k"; done
LMP="$OUT/lm_plain_tok" && LMA="$OUT/lm_added"
"$BIN" lm init --preset tiny --tokenizer "$TXT" --out "$LMP" >/dev/null || fail "lm init --tokenizer"
"$BIN" lm add-hoi-tokens --model "$LMP" --hoi-codes 8,8 --out "$LMA" | grep -q "19 tokens added (tokenizer 179), vocabulary 160 -> 179" || fail "lm add-hoi-tokens: want 19 tokens, 160 -> 179"
before="$("$BIN" lm forward --model "$LMP" --encoder-ids 5,6 --decoder-ids 0 --top 3)"
after="$("$BIN" lm forward --model "$LMA" --encoder-ids 5,6 --decoder-ids 0 --top 3)"
[ "$(awk '{print $4, $6, $8}' <<<"$before")" = "$(awk '{print $4, $6, $8}' <<<"$after")" ] || fail "lm add-hoi-tokens: the old tokens' best logits changed: $before / $after"
expect_error "is empty; give a prompt" "$BIN" lm generate --model "$LMH" --input "  "
expect_error "outside the model's vocabulary" "$BIN" lm generate --model "$LM" --input-ids 5,999
expect_error "has no spiece.model" "$BIN" lm generate --model "$LM" --input "hello"
expect_error "is not a non-negative integer" "$BIN" lm forward --model "$LM" --encoder-ids 5,x --decoder-ids 0
expect_error "config.json is missing" "$BIN" lm forward --model "$OUT/none" --encoder-ids 5 --decoder-ids 0
expect_error "needs the HOI tokens" "$BIN" lm generate --model "$LM" --input-ids 5 --grammar hoi
expect_error "--num-return-sequences" "$BIN" lm generate --model "$LM" --input-ids 5 --num-return-sequences 2


# eval: the text-HOI evaluator trained a few steps (stop, --resume), a split's embeddings from it and
# from the shipped evaluator, bad input
EV="$OUT/evaluator"
"$BIN" --threads 1 eval train-evaluator --data "$OUT/synA" --out "$EV" --steps 4 --batch 4 --log-every 1 --stop-after 2 >/dev/null 2>"$OUT/ev1.log" || { fail "eval train-evaluator exited non-zero"; cat "$OUT/ev1.log"; }
grep -q "stopped after 2 steps at step 2" "$OUT/ev1.log" || fail "eval train-evaluator --stop-after 2: no stop line"
for f in config.json model.safetensors train_state.safetensors log.jsonl; do [ -s "$EV/$f" ] || fail "eval train-evaluator: no $f"; done
grep -q '"format": "hoigpt-evaluator-1"' "$EV/config.json" || fail "eval train-evaluator: config.json has no format tag"
ev2="$("$BIN" --threads 1 eval train-evaluator --data "$OUT/synA" --out "$EV" --steps 4 --batch 4 --resume 2>"$OUT/ev2.log")" || fail "eval train-evaluator --resume exited non-zero"
grep -q "resuming at step 2 of 4" "$OUT/ev2.log" || fail "eval train-evaluator --resume: no resume line"
grep -q "^eval train-evaluator: 4 steps, last loss .*not scored (fewer than 32 sequences)" <<<"$ev2" || fail "eval train-evaluator: summary line: $ev2"
# launch: the evaluator trained by two processes of batch 2 (the job's batch of 4); rank 0 alone
# writes and prints; a rank's error names the rank and ends the job with status 1
EVD="$OUT/evaluator_dist"
ev3="$("$BIN" launch --nproc 2 -- hoigpt --threads 1 eval train-evaluator --data "$OUT/synA" --out "$EVD" --steps 2 --batch 2 --log-every 1 2>"$OUT/ev3.log")" || { fail "launch --nproc 2 eval train-evaluator exited non-zero"; cat "$OUT/ev3.log"; }
[ "$(grep -c '^eval train-evaluator: 2 steps' <<<"$ev3")" = 1 ] || fail "launch: one summary line (rank 0's), got: $ev3"
grep -q '"batch": 4' "$EVD/config.json" || fail "launch: config.json should record the job's batch of 4"
grep -q "rendezvous at 127.0.0.1:" "$OUT/ev3.log" || fail "launch: no rendezvous line"
expect_error " of 2): " "$BIN" launch --nproc 2 -- hoigpt eval train-evaluator --data "$OUT/nowhere" --out "$OUT/evd2"
expect_error "give the command" "$BIN" launch --nproc 2 --
emb="$("$BIN" eval embed --ckpt "$EV" --data "$OUT/synA" --out "$OUT/emb.safetensors")" || fail "eval embed exited non-zero"
grep -Eq "^eval embed: 2 motions and [0-9]+ captions of 'test' embedded in 512 dimensions" <<<"$emb" || fail "eval embed: summary line: $emb"
head -c 4000 "$OUT/emb.safetensors" | grep -aq '"text_offsets"' || fail "eval embed: no text_offsets tensor"
head -c 4000 "$OUT/emb.safetensors" | grep -aq 'hoigpt-embeddings-1' || fail "eval embed: no format tag"
EVS="$(cd "$(dirname "$0")/.." && pwd)/models/evaluator-small"
"$BIN" eval embed --ckpt "$EVS" --data "$OUT/synA" --split train --out "$OUT/emb_small.safetensors" | grep -q "^eval embed: 6 motions" || fail "eval embed with the shipped models/evaluator-small"
evj="$("$BIN" tokenizer eval --ckpt "$TOK" --data "$OUT/synA" --split train --max-sequences 4 --iv-frames 4 --evaluator "$EVS" --json 2>/dev/null)" || fail "tokenizer eval --evaluator exited non-zero"
grep -q '"fid"' <<<"$evj" && grep -q '"diversity_recon"' <<<"$evj" || fail "tokenizer eval --evaluator: no fid / diversity_recon"
expect_error "already holds a training run" "$BIN" eval train-evaluator --data "$OUT/synA" --out "$EV" --steps 4 --batch 4
expect_error "holds no train_state.safetensors" "$BIN" eval train-evaluator --data "$OUT/synA" --out "$OUT/ev_none" --resume
expect_error "batch 64 needs between 2 and 6" "$BIN" eval train-evaluator --data "$OUT/synA" --out "$OUT/ev_big"
expect_error "is not a model folder" "$BIN" eval embed --ckpt "$OUT/none" --data "$OUT/synA" --out "$OUT/e.safetensors"
expect_error "has no 'val' sequences" "$BIN" eval embed --ckpt "$EV" --data "$OUT/synA" --split val --out "$OUT/e.safetensors"
mkdir -p "$OUT/ev_bad" && cp "$EV/config.json" "$OUT/ev_bad/" && head -c 3000 "$EV/model.safetensors" >"$OUT/ev_bad/model.safetensors"
expect_error "ev_bad/model.safetensors" "$BIN" eval embed --ckpt "$OUT/ev_bad" --data "$OUT/synA" --out "$OUT/e.safetensors"

# eval protocol on the small set's training split (6 sequences, batches of 3): the Real row has FID 0
# and beats heavy noise; text and motion errors are clear
"$BIN" eval baseline --data "$OUT/synA" --kind real --split train --out "$OUT/gen_real" >/dev/null || fail "eval baseline --kind real"
"$BIN" --seed 1 eval baseline --data "$OUT/synA" --kind noise --sigma 2 --split train --out "$OUT/gen_noise" >/dev/null || fail "eval baseline --kind noise"
"$BIN" eval baseline --data "$OUT/synA" --kind random --split train --out "$OUT/gen_rand" >/dev/null || fail "eval baseline --kind random"
pr="$("$BIN" eval motion --data "$OUT/synA" --generated "$OUT/gen_real" --evaluator "$EVS" --split train --batch 3 --repeats 3 --iv-sequences 1 --iv-frames 2 --json)" || fail "eval motion exited non-zero"
grep -q '"fid": {' <<<"$pr" && grep -q '"r_precision_top3"' <<<"$pr" && grep -q '"iv_cm3"' <<<"$pr" || fail "eval motion --json: missing metrics"
fid_real="$(sed -n '/"fid"/,/}/p' <<<"$pr" | grep '"mean"' | grep -o '[-0-9.e]*$')"
pn="$("$BIN" eval motion --data "$OUT/synA" --generated "$OUT/gen_noise" --evaluator "$EVS" --split train --batch 3 --repeats 3 --iv-sequences 0 --json)" || fail "eval motion (noise) exited non-zero"
fid_noise="$(sed -n '/"fid"/,/}/p' <<<"$pn" | grep '"mean"' | grep -o '[-0-9.e]*$')"
awk -v a="$fid_real" -v b="$fid_noise" 'BEGIN { exit !(a < 1e-9 && b > a) }' || fail "eval motion: want FID 0 for Real and larger for noise, got $fid_real / $fid_noise"
"$BIN" eval motion --data "$OUT/synA" --generated "$OUT/gen_rand" --evaluator "$EVS" --split train --batch 3 --repeats 2 --iv-sequences 0 --name Random --markdown "$OUT/t1.md" >/dev/null || fail "eval motion --markdown"
grep -q "^| Random |" "$OUT/t1.md" && grep -q "FID" "$OUT/t1.md" || fail "eval motion --markdown: no table row"
mkdir -p "$OUT/gen_mm/seq" && : >"$OUT/gen_mm/manifest.jsonl"
for k in 0 1; do  # two generations per text: <id>__0 from the real copy, <id>__1 from the noisy one
  src="$OUT/gen_real"; [ "$k" = 1 ] && src="$OUT/gen_noise"
  sed -E "s/\"id\":\"([^\"]*)\"/\"id\":\"\1__$k\"/" "$src/manifest.jsonl" >>"$OUT/gen_mm/manifest.jsonl"
  for f in "$src"/seq/*.safetensors; do cp "$f" "$OUT/gen_mm/seq/$(basename "$f" .safetensors)__$k.safetensors"; done
done
pm="$("$BIN" eval motion --data "$OUT/synA" --generated "$OUT/gen_mm" --evaluator "$EVS" --split train --batch 3 --repeats 2 --iv-sequences 0 --json)" || fail "eval motion with two generations per text exited non-zero"
sed -n '/"multimodality"/,/}/p' <<<"$pm" | grep -q '"mean"' || fail "eval motion: no MultiModality with two generations per text"
"$BIN" eval baseline --data "$OUT/synA" --kind real --text --split train --out "$OUT/caps.jsonl" >/dev/null || fail "eval baseline --text"
"$BIN" eval text --data "$OUT/synA" --generated "$OUT/caps.jsonl" --evaluator "$EVS" --split train --batch 3 --repeats 2 | grep -q "^| generated |" || fail "eval text: no table row"
expect_error "is not a test sequence" "$BIN" eval motion --data "$OUT/synA" --generated "$OUT/gen_real" --evaluator "$EVS" --batch 3
echo '{"id": 3}' >"$OUT/bad.jsonl"
expect_error "bad.jsonl:1" "$BIN" eval text --data "$OUT/synA" --generated "$OUT/bad.jsonl" --evaluator "$EVS" --split train --batch 3
expect_error "use real, random, retrieval, noise or mean" "$BIN" eval baseline --data "$OUT/synA" --kind nope --out "$OUT/gen_nope"

# completions (Table 2) on the small set's training split: a baseline gets a row, the truth scores 0,
# a baseline of the wrong task is a clear error
"$BIN" eval baseline --data "$OUT/synA" --task predict --kind hold --split train --out "$OUT/gen_hold" >/dev/null || fail "eval baseline --task predict --kind hold"
"$BIN" eval complete --data "$OUT/synA" --generated "$OUT/gen_hold" --task predict --split train | grep -q "^| generated |" || fail "eval complete: no table row"
pz="$("$BIN" eval complete --data "$OUT/synA" --generated "$OUT/gen_real" --task interpolate --split train --json)" || fail "eval complete (truth) exited non-zero"
ade_real="$(sed -n '/"ade_mm"/,/}/p' <<<"$pz" | grep '"mean"' | grep -o '[-0-9.e]*$')"
awk -v a="$ade_real" 'BEGIN { exit !(a < 1e-6) }' || fail "eval complete: want ADE 0 for the truth, got $ade_real"
expect_error "does not answer interpolate" "$BIN" eval baseline --data "$OUT/synA" --task interpolate --kind hold --split train --out "$OUT/gen_bad"

# HOIGPT on the small set with the tiny tokenizer and a tiny LM: both stages, --resume, every task
# command, eval generate, and bad requests answered with a message
"$BIN" corpus --data "$OUT/synA" --tokenizer "$TOK" --out "$OUT/corpus" >"$OUT/corpus.txt" 2>"$OUT/corpus.log" || { fail "corpus exited non-zero"; cat "$OUT/corpus.log"; }
grep -q "train 6 sequences" "$OUT/corpus.txt" || fail "corpus: want 6 training sequences, got: $(cat "$OUT/corpus.txt")"
lmt() { "$BIN" train --data "$OUT/synA" --tokenizer "$TOK" --corpus "$OUT/corpus" --batch 4 --log-every 1 --val-every 2 --save-every 2 --val-examples 2 --val-rprecision 0 --spm-vocab 120 "$@"; }
lmt --out "$OUT/pre" --stage pretrain --lm tiny --steps 4 >/dev/null 2>"$OUT/pre.log" || { fail "train --stage pretrain exited non-zero"; cat "$OUT/pre.log"; }
lmt --out "$OUT/hg" --stage instruct --init "$OUT/pre" --steps 4 --stop-after 2 >/dev/null 2>"$OUT/hg.log" || { fail "train --stage instruct exited non-zero"; cat "$OUT/hg.log"; }
lmt --out "$OUT/hg" --stage instruct --steps 4 --resume 2>/dev/null | grep -q "reached step 4" || fail "train --resume did not reach step 4"
for f in config.json templates.json tokenizer/model.safetensors lm/config.json lm/spiece.model log.jsonl loss.png; do [ -s "$OUT/hg/$f" ] || fail "train: no $f"; done
expect_error "already holds a model" lmt --out "$OUT/hg" --stage instruct --init "$OUT/pre" --steps 4
"$BIN" generate --model "$OUT/hg" "The right hand picks up the mug." --seconds 2 --out "$OUT/gen1" --png "$OUT/gen1.png" --glb "$OUT/gen1.glb" >/dev/null 2>&1 || fail "generate exited non-zero"
"$BIN" data validate "$OUT/gen1" >/dev/null || fail "generate: the output is not a valid dataset"
grep -q '"object":"mug"' "$OUT/gen1/manifest.jsonl" && grep -q '"n_frames":40' "$OUT/gen1/manifest.jsonl" || fail "generate: want a 40-frame mug sequence"
[ "$(head -c 4 "$OUT/gen1.glb")" = "glTF" ] && [ -s "$OUT/gen1.png" ] || fail "generate: no picture or glb"
"$BIN" generate --model "$OUT/hg" "Grab it with your left hand." --object box --samples 2 --out "$OUT/gen2" >/dev/null 2>&1 || fail "generate --object --samples 2"
[ "$(wc -l <"$OUT/gen2/manifest.jsonl")" = 2 ] || fail "generate --samples 2: want 2 sequences"
# Motion is sampled by default, seeded: the same seed gives the same sequence; --greedy is deterministic too
for k in a b; do "$BIN" --seed 5 generate --model "$OUT/hg" "Lift the box." --seconds 1 --out "$OUT/seed_$k" >/dev/null 2>&1 || fail "generate (seed 5) exited non-zero"; done
cmp -s "$OUT/seed_a/seq/$(ls "$OUT/seed_a/seq" | head -1)" "$OUT/seed_b/seq/$(ls "$OUT/seed_b/seq" | head -1)" || fail "generate: the same seed gave different sequences"
"$BIN" generate --model "$OUT/hg" "Lift the box." --seconds 1 --greedy --out "$OUT/greedy" >/dev/null 2>&1 || fail "generate --greedy exited non-zero"
err="$("$BIN" eval generate --model "$OUT/hg" --data "$OUT/synA" --task t2hoi --sample --greedy --out "$OUT/x7" 2>&1 >/dev/null)" && fail "eval generate --sample --greedy: want an error"
grep -q "excludes" <<<"$err" || fail "eval generate --sample --greedy said '$err', want 'excludes'"
test_id="$(grep -o '"id":"test_[^"]*"' "$OUT/synA/manifest.jsonl" | head -1 | cut -d'"' -f4)"
"$BIN" caption --model "$OUT/hg" --data "$OUT/synA" "$test_id" >/dev/null 2>&1 || fail "caption exited non-zero"
"$BIN" complete --model "$OUT/hg" --data "$OUT/synA" "$test_id" --predict --out "$OUT/pred" >/dev/null 2>&1 || fail "complete --predict exited non-zero"
"$BIN" complete --model "$OUT/hg" --data "$OUT/synA" "$test_id" --interpolate --out "$OUT/interp" >/dev/null 2>&1 || fail "complete --interpolate exited non-zero"
"$BIN" handgen --model "$OUT/hg" --data "$OUT/synA" "$test_id" --out "$OUT/hands" --png "$OUT/hands.png" >/dev/null 2>&1 || fail "handgen exited non-zero"

# serve: the page in headless Chromium through Playwright with the tiny model: browse, open, scrub,
# generate, errors. Screenshots stay in build/serve_screenshots for a person to look at.
ASSETS_DIR="${HOIGPT_ASSETS:-$HOME/.cache/hoigpt/assets}"
if command -v chromium >/dev/null 2>&1 && command -v node >/dev/null 2>&1 && [ -d "$ASSETS_DIR/node/playwright-core" ]; then
  "$BIN" --threads 1 serve --data "$OUT/synA" --model "$OUT/hg" --port 0 --quiet >"$OUT/serve.out" 2>"$OUT/serve.err" &
  serve_pid=$!
  for _ in $(seq 1 100); do grep -q "^serve: http://" "$OUT/serve.out" 2>/dev/null && break; sleep 0.2; done
  url="$(grep -o 'http://[0-9.]*:[0-9]*' "$OUT/serve.out" | head -1)"
  if [ -z "$url" ]; then
    fail "serve did not start: $(cat "$OUT/serve.err")"
  else
    HOIGPT_PLAYWRIGHT="$ASSETS_DIR/node/playwright-core" timeout 600 node "$(dirname "$0")/browser/serve_page.mjs" "$url" \
      "$(dirname "$BIN")/serve_screenshots" >"$OUT/browser.log" 2>&1 || { fail "the page in Chromium"; cat "$OUT/browser.log"; }
  fi
  kill "$serve_pid" 2>/dev/null; wait "$serve_pid" 2>/dev/null
  expect_error "cannot listen on 203.0.113.7" "$BIN" serve --data "$OUT/synA" --host 203.0.113.7 --port 0
else
  echo "cli: skipping the browser test (needs chromium, node and make setup's playwright-core)"
fi
"$BIN" eval generate --model "$OUT/hg" --data "$OUT/synA" --task t2hoi --samples 2 --out "$OUT/eg" 2>/dev/null | grep -q '"length_within_one_window":1' || fail "eval generate t2hoi: want every length within one window"
[ "$(wc -l <"$OUT/eg/manifest.jsonl")" = 4 ] || fail "eval generate --samples 2: want 2 x 2 test sequences"
"$BIN" eval generate --model "$OUT/hg" --data "$OUT/synA" --task hoi2t --out "$OUT/eg.jsonl" >/dev/null 2>&1 || fail "eval generate hoi2t exited non-zero"
[ "$(wc -l <"$OUT/eg.jsonl")" = 2 ] || fail "eval generate hoi2t: want 2 captions"
expect_error "names no known object" "$BIN" generate --model "$OUT/hg" "Wave hello." --out "$OUT/x1"
expect_error "the prompt is empty" "$BIN" generate --model "$OUT/hg" "  " --out "$OUT/x2"
expect_error "shorter than the shortest" "$BIN" generate --model "$OUT/hg" "Lift the mug." --seconds 0.2 --out "$OUT/x3"
expect_error "--seconds must lie in" "$BIN" generate --model "$OUT/hg" "Lift the mug." --seconds 900 --out "$OUT/x4"
expect_error "not a hoigpt model" "$BIN" generate --model "$TOK" "Lift the mug." --out "$OUT/x5"
expect_error "unknown task" "$BIN" eval generate --model "$OUT/hg" --data "$OUT/synA" --task dance --out "$OUT/x6"

# objects import: a rigid object from a millimetre .obj, seen by list and show through --objects-dir
printf 'v 0 0 0\nv 60 0 0\nv 0 40 0\nv 60 40 0\nv 0 0 20\nv 60 0 20\nv 0 40 20\nv 60 40 20\nf 1 5 7 3\nf 2 4 8 6\nf 1 2 6 5\nf 3 7 8 4\nf 1 3 4 2\nf 5 6 8 7\n' >"$OUT/brick.obj"
imp="$("$BIN" objects import --name clibrick --mesh "$OUT/brick.obj" --units mm --out "$OUT/uobj" 2>&1)"
if grep -q "libassimp-dev" <<<"$imp"; then
  echo "skipped objects import: this build reads no mesh files"
else
  grep -q "0.060 x 0.040 x 0.020 m" <<<"$imp" || fail "objects import said '$imp', want a 0.060 x 0.040 x 0.020 m object"
  "$BIN" objects list --json --objects-dir "$OUT/uobj" | grep -q '"name": "clibrick"' || fail "objects list --objects-dir: no clibrick"
  "$BIN" objects show clibrick --objects-dir "$OUT/uobj" --png "$OUT/brick.png" >/dev/null || fail "objects show clibrick"
  expect_error "is a built-in object" "$BIN" objects import --name mug --mesh "$OUT/brick.obj" --out "$OUT/uobj"
  expect_error "exists; give --force" "$BIN" objects import --name clibrick --mesh "$OUT/brick.obj" --out "$OUT/uobj"
  expect_error "nothere.ply' does not exist" "$BIN" objects import --name x --mesh "$OUT/nothere.ply" --out "$OUT/uobj"

  # data export arctic, then data import arctic: the synthesised set through ARCTIC's layout
  "$BIN" data export arctic --data "$OUT/synA" --out "$OUT/arctic" --up y >/dev/null 2>&1 || fail "data export arctic"
  ls "$OUT/arctic/raw_seqs/s01/"*.mano.npy >/dev/null 2>&1 || fail "data export arctic: no .mano.npy files"
  imp="$("$BIN" data import arctic --root "$OUT/arctic" --out "$OUT/arcimp" \
    --split-file "$OUT/arctic/splits_json/protocol_hoigpt.json" 2>&1)" || fail "data import arctic: $imp"
  grep -q "imported 8 sequences" <<<"$imp" || fail "data import arctic said '$imp', want 8 sequences"
  grep -q "up axis y" <<<"$imp" || fail "data import arctic said '$imp', want the up axis y estimated"
  "$BIN" data validate "$OUT/arcimp" >/dev/null || fail "data validate of an imported set"
  "$BIN" data stats "$OUT/arcimp" >/dev/null 2>&1 || fail "data stats of an imported set"
  "$BIN" tokenizer eval --ckpt "$TOK" --data "$OUT/arcimp" --max-sequences 2 --iv-frames 4 >/dev/null 2>&1 || fail "tokenizer eval of an imported set"
  "$BIN" corpus --data "$OUT/arcimp" --tokenizer "$TOK" --out "$OUT/arccorpus" >/dev/null 2>&1 || fail "the LM corpus of an imported set"
  expect_error "already holds a dataset" "$BIN" data import arctic --root "$OUT/arctic" --out "$OUT/arcimp"
  expect_error "holds no raw_seqs/" "$BIN" data import arctic --root "$OUT/none" --out "$OUT/arcimp2"
  expect_error "no grab/ folder" "$BIN" data import grab --root "$OUT/none" --out "$OUT/grabimp"
fi

finish cli
