"""Experiment (session 24): score a face + core ONNX model on a dataset with
the Python growth (oracle.instances: nearest-cell masks, no merge of pieces;
`--min-score` as segment.rs), optionally with the height channel. Prints
recall over all faces, whole faces (>= 90 % visible), faces >= 25 % visible
and faces >= 1000 px, and precision.

  PYTHONPATH=models:models/depth_input $PYTHON models/depth_input/evald.py \
      --model M.onnx --dataset V [--depth [--truth-of V_TRUTH]] [--min-score 0.7]
"""
import argparse, collections, json, os
import cv2, numpy as np, onnxruntime as ort
import data, oracle, height as heightmod
from export import INPUT_H, INPUT_W

ap = argparse.ArgumentParser()
ap.add_argument("--model", required=True)
ap.add_argument("--dataset", required=True)
ap.add_argument("--depth", action="store_true")
ap.add_argument("--min-score", type=float, default=0.0)
ap.add_argument("--truth-of", help="experiment 2: the truth-depth dataset for the floor")
a = ap.parse_args()
if a.truth_of:
    heightmod.TRUTH[a.dataset] = a.truth_of
so = ort.SessionOptions(); so.intra_op_num_threads = 1
sess = ort.InferenceSession(a.model, so)
coco = json.load(open(os.path.join(a.dataset, "annotations.json")))
by = collections.defaultdict(list)
for ann in coco["annotations"]:
    by[ann["image_id"]].append(ann)
imgs = sorted(coco["images"], key=lambda i: i["id"])
c = collections.Counter()
for im, (gray, crops, boxes) in zip(imgs, data.load_fast(a.dataset)):
    name = os.path.basename(im["file_name"])
    x = data.to_input(gray, INPUT_H, INPUT_W).astype(np.float32)[None] / 255.0
    if a.depth:
        x = np.concatenate([x, heightmod.channel(a.dataset, name, INPUT_H, INPUT_W).astype(np.float32)[None]])
    out = sess.run(None, {"image": x[None]})[0][0]
    face, core = (out[0] > 0).astype(np.uint8), (out[1] > 0).astype(np.uint8)
    masks = oracle.instances(face, core, gray.shape)
    if a.min_score:
        prob = cv2.resize(1 / (1 + np.exp(-out[0])), gray.shape[::-1], interpolation=cv2.INTER_NEAREST)
        masks = [m for m in masks if prob[m].mean() >= a.min_score]
    c["det"] += len(masks)
    used = set()
    for ann, crop, (x0, y0, x1, y1) in zip(by[im["id"]], crops, boxes):
        share = ann["attributes"]["top_face_visible_fraction"]
        best, bk = 0.0, None
        for k, m in enumerate(masks):
            if k in used:
                continue
            inter = (m[y0:y1, x0:x1] & crop).sum()
            if inter:
                iou = inter / (m.sum() + crop.sum() - inter)
                if iou > best:
                    best, bk = iou, k
        ok = best >= 0.5
        if ok:
            used.add(bk)
        for key, cond in (("all", True), ("whole", share >= 0.9), ("vis25", share >= 0.25), ("big", crop.sum() >= 1000)):
            if cond:
                c[key] += 1
                c[key + "_f"] += ok
pct = lambda k: f"{100 * c[k + '_f'] / max(c[k], 1):.1f} % ({c[k + '_f']} / {c[k]})"
print(f"{a.model} on {a.dataset}: recall {pct('all')}; whole {pct('whole')}; >=25% {pct('vis25')}; >=1000px {pct('big')}; "
      f"precision {100 * c['all_f'] / max(c['det'], 1):.1f} % ({c['all_f']} / {c['det']})")
