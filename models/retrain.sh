#!/usr/bin/env bash
# Re-train the segmentation model from nothing: render the training and the
# held-out sets with the twin, train on the CPU, export models/segment.onnx,
# then measure it (tract quality and speed, onnxruntime speed).
#
#   models/retrain.sh            (PYTHON selects the interpreter; see
#                                 models/requirements.txt)
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}
WORK=${WORK:-target/segment-data}
BIN=target/release/pickcell

cargo build --release --workspace
# Until `pickcell twin dataset` exists, twin_scenes.py renders random scenes
# with `pickcell twin render` and writes the same COCO layout.
"$PYTHON" models/twin_scenes.py --count 240 --seed 1 --out "$WORK/train" --pickcell "$BIN"
"$PYTHON" models/twin_scenes.py --count 200 --seed 2 --out "$WORK/eval" --pickcell "$BIN"
"$PYTHON" models/train.py --data "$WORK/train" --out models/segment.onnx --steps 3000
"$BIN" bench segment --model models/segment.onnx --dataset "$WORK/eval" \
    --image tests/fixtures/segment/left.png
"$PYTHON" models/bench_ort.py --model models/segment.onnx --image tests/fixtures/segment/left.png
