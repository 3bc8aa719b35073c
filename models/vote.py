"""Experiment (session 23): face + centre offsets instead of face + core.

Each face cell also says where the centre of its face's visible pixels lies
(an offset in cells, all pieces of one face together). Instances are the
peaks of the votes; every face cell joins the peak its vote lands nearest.
No eroded core is needed, so a sliver a few cells wide gets its own
instance, and the pieces of a face cut by a cube lying across it vote for
one centre.

  $PYTHON models/vote.py oracle --dataset V            # the representation's bound
  $PYTHON models/vote.py train --data T1 T2 --out M.onnx --steps N
  $PYTHON models/vote.py eval --dataset V --model M.onnx
"""

import argparse
import math
import random
import time

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

import data
import train
from export import INPUT_H, INPUT_W, export
from net import PickNet
import oracle
from oracle import MIN_AREA_PX

OFFSET_SCALE = 8.0  # cells per unit of the offset outputs
PEAK_MIN = 4.0  # smoothed votes a peak needs
JOIN_RADIUS = 3.0  # cells between a vote and its peak
CLUSTERS = 0.0  # if > 0: components of the smoothed votes above this instead of peaks


def id_grid(crops, boxes, out_h, out_w, image_size):
    """Per output cell, 1 + the index of the face covering most of it
    (over half), 0 for none."""
    ids = np.zeros((out_h, out_w), np.uint16)
    h, w = image_size
    wy, wx = data.area_weights(h, out_h), data.area_weights(w, out_w)
    for k, (m, box) in enumerate(zip(crops, boxes)):
        ids[data.shrink(m, box, wy, wx) > 0.5] = k + 1
    return ids


def offsets_of(ids):
    """Target offsets (2, h, w) in cells from each cell to the centroid of
    its id's cells; 0 off the faces."""
    h, w = ids.shape
    off = np.zeros((2, h, w), np.float32)
    for k in np.unique(ids):
        if k == 0:
            continue
        ys, xs = np.nonzero(ids == k)
        off[0, ys, xs] = xs.mean() - xs
        off[1, ys, xs] = ys.mean() - ys
    return off


def group(face, off, prob=None, min_score=0.0):
    """Instance label grid (0: none) from a face map (bool) and offsets in
    cells (2, h, w); with `prob` (face probabilities), instances whose mean
    is under `min_score` are dropped (segment.rs min_score)."""
    h, w = face.shape
    ys, xs = np.nonzero(face)
    label = np.zeros((h, w), np.int32)
    if not len(ys):
        return label
    vx = xs + off[0, ys, xs]
    vy = ys + off[1, ys, xs]
    votes = np.zeros((h, w), np.float32)
    np.add.at(votes, (np.clip(np.round(vy), 0, h - 1).astype(int),
                      np.clip(np.round(vx), 0, w - 1).astype(int)), 1.0)
    smooth = cv2.GaussianBlur(votes, (0, 0), 1.0) * 2 * math.pi
    if CLUSTERS:
        # Components of the vote map above a level: one face's votes spread
        # but stay joined.
        n, comp = cv2.connectedComponents((smooth >= CLUSTERS).astype(np.uint8), connectivity=8)
        at = comp[np.clip(np.round(vy), 0, h - 1).astype(int), np.clip(np.round(vx), 0, w - 1).astype(int)]
        label[ys, xs] = at
        py = range(n - 1)
    else:
        peak = (smooth >= PEAK_MIN) & (smooth == cv2.dilate(smooth, np.ones((5, 5), np.uint8)))
        py, px = np.nonzero(peak)
        if not len(py):
            return label
        d2 = (vx[:, None] - px[None, :]) ** 2 + (vy[:, None] - py[None, :]) ** 2
        near = d2.argmin(1)
        ok = d2[np.arange(len(near)), near] <= JOIN_RADIUS ** 2
        label[ys[ok], xs[ok]] = near[ok] + 1
    if prob is not None:
        for k in range(1, len(py) + 1):
            cells = label == k
            if cells.any() and prob[cells].mean() < min_score:
                label[cells] = 0
    return label


def masks_of(label, shape, min_area=MIN_AREA_PX):
    full = cv2.resize(label.astype(np.float32), shape[::-1], interpolation=cv2.INTER_NEAREST)
    out = []
    for k in range(1, label.max() + 1):
        m = full == k
        if m.sum() >= min_area:
            out.append(m)
    return out


def score(dataset, instances_of, min_area=MIN_AREA_PX):
    """Recall and precision at mask IoU >= 0.5 (as `pickcell bench segment`)."""
    found = total = detections = 0
    big_found = big = 0
    for gray, crops, boxes in data.load_fast(dataset):
        masks = [m for m in instances_of(gray, crops, boxes) if m.sum() >= min_area]
        detections += len(masks)
        used = set()
        for crop, (x0, y0, x1, y1) in zip(crops, boxes):
            total += 1
            best, best_k = 0.0, None
            for k, m in enumerate(masks):
                if k in used:
                    continue
                inter = (m[y0:y1, x0:x1] & crop).sum()
                if not inter:
                    continue
                iou = inter / (m.sum() + crop.sum() - inter)
                if iou > best:
                    best, best_k = iou, k
            large = crop.sum() >= 1000
            big += large
            if best >= 0.5:
                found += 1
                big_found += large
                used.add(best_k)
    print(f"  recall    {100 * found / total:.1f} % ({found} / {total}); "
          f"faces >= 1000 px {100 * big_found / max(big, 1):.1f} % ({big_found} / {big})")
    print(f"  precision {100 * found / max(detections, 1):.1f} % ({found} / {detections})")


def bound(args):
    out_h, out_w = INPUT_H // 2, INPUT_W // 2

    def perfect(gray, crops, boxes):
        ids = id_grid(crops, boxes, out_h, out_w, gray.shape)
        return masks_of(group(ids > 0, offsets_of(ids)), gray.shape, args.min_area)

    print(f"{args.dataset}: oracle, face + centre offsets, min area {args.min_area} px")
    score(args.dataset, perfect, args.min_area)


class VoteNet(PickNet):
    """PickNet with a face logit and two offsets (in OFFSET_SCALE cells)."""

    def __init__(self):
        super().__init__()
        self.head = nn.Conv2d(16, 3, 1)


def loss_fn(out, t, hard_fraction):
    face_t, ids = t[:, 0:1], t[:, 1]
    cells = F.binary_cross_entropy_with_logits(out[:, 0:1], face_t, reduction="none")
    bce = cells.mean()
    if hard_fraction > 0:
        k = max(1, int(hard_fraction * cells.numel()))
        bce = bce + torch.topk(cells.flatten(), k, sorted=False).values.mean()
    p = torch.sigmoid(out[:, 0:1])
    dice = 1 - (2 * (p * face_t).sum() + 1) / (p.sum() + face_t.sum() + 1)
    target = torch.from_numpy(np.stack([offsets_of(i.numpy().astype(np.uint16)) for i in ids]))
    on = face_t
    # In OFFSET_SCALE units: offsets in cells (up to about 8) would
    # outweigh the face loss and starve the face head.
    l1 = (F.smooth_l1_loss(out[:, 1:], target / OFFSET_SCALE, reduction="none") * on).sum()
    return bce + dice + l1 / (on.sum() * 2 + 1)


def train_vote(args):
    random.seed(args.seed)
    np.random.seed(args.seed)
    torch.manual_seed(args.seed)
    torch.set_num_threads(1)
    rng = np.random.default_rng(args.seed)
    images, faces, ids, touches = [], [], [], []
    for directory in args.data:
        for gray, crops, boxes in data.load_fast(directory):
            images.append(data.to_input(gray, INPUT_H, INPUT_W))
            f, _, t = data.targets(crops, INPUT_H // 2, INPUT_W // 2, boxes, gray.shape)
            faces.append(f)
            touches.append(t)
            ids.append(id_grid(crops, boxes, INPUT_H // 2, INPUT_W // 2, gray.shape))
    hards = np.stack([train.hard_cells(f, t) for f, t in zip(faces, touches)])
    images, faces, ids, touches = map(np.stack, (images, faces, ids, touches))
    print(f"loaded {len(images)} images", flush=True)
    model = VoteNet()
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3, weight_decay=1e-4)
    warm = max(1, args.steps // 20)
    t0, running = time.time(), 0.0
    for step in range(1, args.steps + 1):
        for g in opt.param_groups:
            g["lr"] = 3e-3 * min(1.0, step / warm) * 0.5 * (1 + math.cos(math.pi * step / args.steps))
        # `batch` carries the id grid where it carries cores: nearest-cell
        # resizing, turns and flips keep ids ids.
        x, t = train.batch(rng, images, faces, ids, touches, hards, args.batch, args.crop)
        loss = loss_fn(model(x), t, args.hard_fraction)
        opt.zero_grad()
        loss.backward()
        opt.step()
        running += loss.item()
        if step % 100 == 0:
            print(f"step {step} loss {running / 100:.4f} {time.time() - t0:.0f} s", flush=True)
            running = 0.0
        if step % 2000 == 0:
            export(model, args.out)
            model.train()
    export(model, args.out)
    print(f"wrote {args.out}")


def evaluate(args):
    import onnxruntime as ort
    so = ort.SessionOptions()
    so.intra_op_num_threads = 1
    sess = ort.InferenceSession(args.model, so)

    def run(gray, crops, boxes):
        x = data.to_input(gray, INPUT_H, INPUT_W).astype(np.float32)[None, None] / 255.0
        out = sess.run(None, {"image": x})[0][0]
        face = out[0] > 0
        if args.core:
            # The committed representation, through oracle.py's copy of the
            # growth (nearest-cell masks, as here).
            return oracle.instances(face.astype(np.uint8), (out[1] > 0).astype(np.uint8),
                                    gray.shape, args.min_area)
        prob = 1 / (1 + np.exp(-out[0]))
        return masks_of(group(face, out[1:] * OFFSET_SCALE, prob, args.min_score), gray.shape,
                        args.min_area)

    print(f"{args.dataset}: {args.model}")
    score(args.dataset, run, args.min_area)


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    sub = ap.add_subparsers(dest="cmd", required=True)
    o = sub.add_parser("oracle")
    o.add_argument("--dataset", required=True)
    o.add_argument("--min-area", type=int, default=MIN_AREA_PX)
    t = sub.add_parser("train")
    t.add_argument("--data", nargs="+", required=True)
    t.add_argument("--out", required=True)
    t.add_argument("--steps", type=int, default=17310)
    t.add_argument("--batch", type=int, default=12)
    t.add_argument("--crop", type=int, default=192)
    t.add_argument("--hard-fraction", type=float, default=0.05)
    t.add_argument("--seed", type=int, default=1)
    e = sub.add_parser("eval")
    e.add_argument("--dataset", required=True)
    e.add_argument("--model", required=True)
    e.add_argument("--min-area", type=int, default=MIN_AREA_PX)
    e.add_argument("--core", action="store_true", help="a face + core model (segment.onnx)")
    e.add_argument("--min-score", type=float, default=0.7)
    args = ap.parse_args()
    {"oracle": bound, "train": train_vote, "eval": evaluate}[args.cmd](args)


if __name__ == "__main__":
    main()
