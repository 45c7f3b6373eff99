#!/usr/bin/env bash
# The README's demo: synthetic drives -> info -> shards -> verify/stats -> MCAP + preview -> a short fit
# -> predictions over one whole drive and how early they anticipate its lane changes.
# Everything lands under demo/ (ignored by git). Rerunning starts from scratch.
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=demo
rm -rf "$OUT"
mkdir -p "$OUT"

step() { printf '\n==> %s\n' "$*"; }

step "lcprep synth: one record, two synthetic drives"
lcprep synth "$OUT/drives" --records 1 --drives 2 --frames 400 --seed 0

step "lcprep info"
lcprep info "$OUT/drives/RECORD1/DRIVE1"

step "lcprep build --roi x3 --tte 20"
lcprep build "$OUT/drives" --out "$OUT/shards" --roi x3 --tte 20 --horizon 20

step "lcprep verify and stats"
lcprep verify "$OUT/shards"
lcprep stats "$OUT/shards"

step "lcprep export-mcap (drive and samples) and preview"
lcprep export-mcap "$OUT/drives/RECORD1/DRIVE1" --out "$OUT/drive.mcap" --roi x3
lcprep export-mcap "$OUT/shards/roi-x3/tte-20" --out "$OUT/samples.mcap" --limit 20
KEY=$(python -c "import json,sys; print(next(json.loads(l)['key'] for l in open('$OUT/shards/roi-x3/tte-20/samples.jsonl') if json.loads(l)['status']=='written' and json.loads(l)['label']>0))")
lcprep preview "$OUT/shards/roi-x3/tte-20" "$KEY" --out "$OUT/preview.png"

step "lctrain fit (short, CPU, quarter-width nets) and its report"
# A few epochs on ~120 samples only shows the loop end to end: expect the report to sit at the
# majority-class baseline it prints beside the model. benchmarks/synthetic_study.py trains for real.
lctrain fit "$OUT/shards/roi-x3/tte-20" --model disjoint --horizon 20 --epochs 4 --width 0.25 \
    --class-weights auto --out "$OUT/runs/disjoint"

step "lctrain predict over one whole drive (every vehicle, every frame) and its anticipation summary"
# The short fit above sits at the majority baseline, so expect few anticipated events and few
# false alarms: the point is the pipeline (docs/predict.md), not the score.
lctrain predict "$OUT/runs/disjoint/best.pt" "$OUT/drives/RECORD1/DRIVE1" --out "$OUT/pred" --eval --quiet

cat <<MSG

Demo finished. Look at:
  $OUT/drives/             synthetic PREVENTION drives (web layout)
  $OUT/shards/             WebDataset shards + manifest.json per (ROI, TTE)
  $OUT/drive.mcap          a drive for Foxglove (camera + annotations + events)
  $OUT/samples.mcap        20 samples for Foxglove (ROI frames, flow, labels)
  $OUT/preview.png         contact sheet of one lane-change sample
  $OUT/runs/disjoint/      checkpoint, metrics.jsonl, report.json, plots
  $OUT/pred/               predictions.parquet, r1d1.mcap (drive + predictions for Foxglove),
                           anticipation/ (report.md, report.json, recall and false-alarm curves)
MSG
