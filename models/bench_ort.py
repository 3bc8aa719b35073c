"""Time a model in onnxruntime on one thread, on the same input as
`pickcell bench segment --image FILE`: the image scaled to the model's input
as segment.rs does (cv2 INTER_LINEAR, /255)."""

import argparse
import time

import cv2
import numpy as np
import onnxruntime as ort


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--model", required=True)
    ap.add_argument("--image", required=True)
    ap.add_argument("--runs", type=int, default=50)
    args = ap.parse_args()
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    so.inter_op_num_threads = 1
    so.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    sess = ort.InferenceSession(args.model, so, providers=["CPUExecutionProvider"])
    inp = sess.get_inputs()[0]
    _, _, h, w = inp.shape
    gray = cv2.imread(args.image, cv2.IMREAD_GRAYSCALE)
    if gray is None:
        raise SystemExit(f"cannot read image {args.image}")
    x = (cv2.resize(gray, (w, h), interpolation=cv2.INTER_LINEAR).astype(np.float32)
         / 255.0)[None, None]
    for _ in range(5):
        sess.run(None, {inp.name: x})
    times = []
    for _ in range(args.runs):
        t = time.perf_counter()
        sess.run(None, {inp.name: x})
        times.append((time.perf_counter() - t) * 1e3)
    times.sort()
    print(f"onnxruntime 1 thread {inp.shape}: median {times[len(times)//2]:.2f} ms, "
          f"min {times[0]:.2f} ms over {args.runs} runs")


if __name__ == "__main__":
    main()
