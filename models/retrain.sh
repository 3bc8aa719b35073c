#!/usr/bin/env bash
# Re-train the segmentation model from nothing: render the training and the
# held-out sets with the twin, train on the CPU, export models/segment.onnx,
# then measure it (tract quality and speed, onnxruntime speed).
#
#   models/retrain.sh     (PYTHON picks the interpreter; models/requirements.txt)
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}
WORK=${WORK:-target/segment-data}
BIN=target/release/pickcell

cargo build --release --workspace
"$BIN" twin dataset --count 300 --seed 1 --out "$WORK/train"
"$BIN" twin dataset --count 200 --seed 2 --out "$WORK/eval"
"$PYTHON" models/train.py --data "$WORK/train" --out models/segment.onnx --steps 6000
"$BIN" bench segment --model models/segment.onnx --dataset "$WORK/eval" \
    --image tests/fixtures/segment/left.png
"$PYTHON" models/bench_ort.py --model models/segment.onnx --image tests/fixtures/segment/left.png
