#!/usr/bin/env bash
# Table 3 of the paper on our data: five tokenizers trained on the same budget (steps, batch,
# schedule, seed, data) and evaluated on the same test split, then one Markdown table.
#   bash scripts/tokenizer_ablation.sh BIN DATA OUT [STEPS]
# Runs are resumable (re-running continues unfinished ones); two run side by side, one LibTorch
# thread each (faster than one run on two threads on a 2-core machine).
set -euo pipefail
BIN="${1:?hoigpt binary}"; DATA="${2:?dataset folder}"; OUT="${3:?output folder}"; STEPS="${4:-800}"
mkdir -p "$OUT"
train() {  # name flags...
  local name=$1; shift
  local resume=""; [ -f "$OUT/$name/train_state.safetensors" ] && resume=--resume
  "$BIN" --threads 1 tokenizer train --data "$DATA" --out "$OUT/$name" --steps "$STEPS" --lr 1e-3 \
    --val-every 400 --log-every 100 --save-every 400 $resume "$@" >"$OUT/$name.log" 2>&1
}
{ train decomposed --variant decomposed; train separate --variant separate; train no_contact --variant decomposed --no-contact --no-region; } &
{ train joint --variant joint; train no_penetration --variant decomposed --no-penetration; } &
wait
for name in decomposed joint separate no_penetration no_contact; do
  [ -s "$OUT/$name.json" ] || "$BIN" tokenizer eval --ckpt "$OUT/$name" --data "$DATA" --json >"$OUT/$name.json" 2>"$OUT/$name.eval.log"
done
python3 - "$OUT" <<'PY' | tee "$OUT/table.md"
import json, sys
out = sys.argv[1]
rows = [("VQ-VAE tokenizer (separate)", "separate"), ("w/o HOI-decomposed VQ (joint)", "joint"),
        ("w/o penetration loss", "no_penetration"), ("w/o contact losses", "no_contact"),
        ("HOI tokenizer (decomposed, ours)", "decomposed")]
print("| tokenizer | MPJPE mm | hand transl. mm | obj. transl. mm | obj. rot. deg | artic. deg | pen. depth mm | IV cm³ (truth) | contact agr. | codes used (hand / obj) |")
print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
for label, name in rows:
    j = json.load(open(f"{out}/{name}.json"))
    books = " / ".join(f"{b['usage']*100:.0f}%" for b in j["codebooks"])
    art = "-" if j["articulation_deg"] is None else f"{j['articulation_deg']:.1f}"
    iv = j["interpenetration_cm3"]
    print(f"| {label} | {j['hand_mpjpe_mm']:.1f} | {j['hand_translation_mm']:.1f} | {j['object_translation_mm']:.1f} | "
          f"{j['object_rotation_deg']:.1f} | {art} | {j['penetration_depth_mm']['recon']['mean']:.2f} | "
          f"{iv['recon']:.2f} ({iv['truth']:.2f}) | {j['contact_agreement']*100:.1f}% | {books} |")
PY
