#!/usr/bin/env bash
# Re-train the segmentation model from nothing: render the training, the
# validation, the held-out and the defect sets with the twin, train on the
# CPU, export models/segment.onnx, then measure it (tract quality and speed,
# onnxruntime speed). About 75 minutes on one busy core.
#
#   models/retrain.sh     (PYTHON picks the interpreter; models/requirements.txt)
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}
WORK=${WORK:-target/segment-data}
BIN=target/release/pickcell

cargo build --release --workspace --bins
"$BIN" twin dataset --count 300 --seed 1 --out "$WORK/train"
"$BIN" twin dataset --count 1500 --seed 4 --out "$WORK/train4"
"$BIN" twin dataset --count 200 --seed 2 --out "$WORK/eval"
"$PYTHON" models/defect_scenes.py --count 60 --seed 3 --out "$WORK/defect" --pickcell "$BIN"
"$PYTHON" models/train.py --data "$WORK/train" "$WORK/train4" --out models/segment.onnx \
    --steps 17310 --crop 192 --batch 12 --hard-fraction 0.05
"$BIN" bench segment --model models/segment.onnx --dataset "$WORK/eval" \
    --image tests/fixtures/segment/left.png
"$BIN" bench segment --model models/segment.onnx --dataset "$WORK/defect" --whole-cube-truth
"$PYTHON" models/bench_ort.py --model models/segment.onnx --image tests/fixtures/segment/left.png
