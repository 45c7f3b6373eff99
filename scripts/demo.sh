#!/usr/bin/env bash
# The README's demo: synthetic drives -> info -> shards -> verify/stats -> MCAP + preview -> two short
# fits (the kinematic baseline and the two-stream net) -> predictions over one whole drive and how
# early they anticipate its lane changes -> a summary of what the numbers mean.
# Everything lands under demo/ (ignored by git). Rerunning starts from scratch.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=demo
DS="$OUT/shards/roi-x3/tte-20"
rm -rf "$OUT"
mkdir -p "$OUT"

N=8
i=0
step() { i=$((i + 1)); printf '\n==> [%d/%d] %s\n' "$i" "$N" "$*"; }

step "lcprep synth: one record, two synthetic drives in PREVENTION's file formats"
lcprep synth "$OUT/drives" --records 1 --drives 2 --frames 400 --seed 0

step "lcprep info: what one drive holds"
lcprep info "$OUT/drives/RECORD1/DRIVE1"

step "lcprep build: ROI clips (x3), optical flow and labels 2 s before each lane change (TTE 20)"
lcprep build "$OUT/drives" --out "$OUT/shards" --roi x3 --tte 20 --horizon 20

step "lcprep verify and stats: every shard against its manifest"
lcprep verify "$OUT/shards"
lcprep stats "$OUT/shards"

step "lcprep export-mcap (drive and samples, for Foxglove) and preview (PNG of one sample)"
lcprep export-mcap "$OUT/drives/RECORD1/DRIVE1" --out "$OUT/drive.mcap" --roi x3
lcprep export-mcap "$DS" --out "$OUT/samples.mcap" --limit 20
KEY=$(python -c "import json; print(next(r['key'] for r in map(json.loads, open('$DS/samples.jsonl')) if r['status'] == 'written' and r['label'] > 0))")
lcprep preview "$DS" "$KEY" --out "$OUT/preview.png"

step "lctrain fit: the kinematic baseline (an MLP on the vehicle's box trajectory), 15 epochs"
lctrain fit "$DS" --model trajectory --horizon 20 --epochs 15 --class-weights auto --out "$OUT/runs/trajectory"

step "lctrain fit: the paper's disjoint two-stream net (quarter-width, 4 epochs on the CPU)"
lctrain fit "$DS" --model disjoint --horizon 20 --epochs 4 --width 0.25 --class-weights auto \
    --out "$OUT/runs/disjoint"

step "lctrain predict: the baseline over one whole drive (every vehicle, every frame), then anticipation"
lctrain predict "$OUT/runs/trajectory/best.pt" "$OUT/drives/RECORD1/DRIVE1" --out "$OUT/pred" --eval

python scripts/demo_summary.py "$OUT"
