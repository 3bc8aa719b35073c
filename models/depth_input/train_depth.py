"""Experiment (session 24): models/train.py with an optional second input
channel, the height over the floor (height.py). Without --depth it is
models/train.py draw for draw.

  PYTHONPATH=models:models/depth_input $PYTHON models/depth_input/train_depth.py \
      --data T T4 --out M.onnx --steps 6000 --crop 192 --batch 12 --hard-fraction 0.05 \
      [--depth [--truth-of T_STEREO T_TRUTH ...]]
"""

import argparse
import math
import random
import time

import cv2
import numpy as np
import torch
import torch.nn.functional as F

import data
import height as heightmod
import json, os
from export import INPUT_H, INPUT_W, export
from net import DILATIONS, PickNet

CROP = 128  # default square training crop (the net is fully convolutional)
RING = 12  # output cells around a face where its cast shadow falls


def hard_cells(face, touch):
    """Where crops are centred besides faces: 1 on face borders and where
    two faces meet (gaps, merges), 2 on the floor within RING cells of a
    face (cast shadows of a face's size, the largest share of the false
    detections on the floor)."""
    ring = cv2.dilate(face, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * RING + 1,) * 2))
    inner = cv2.erode(face, np.ones((3, 3), np.uint8))
    hard = np.where(ring > face, 2, 0).astype(np.uint8)
    hard[(face > inner) | (touch > 0)] = 1
    return hard


def names_of(directory):
    with open(os.path.join(directory, "annotations.json")) as f:
        coco = json.load(f)
    return [os.path.basename(i["file_name"]) for i in sorted(coco["images"], key=lambda i: i["id"])]


HEIGHTS = []


def load(directories, with_depth=False):
    images, faces, cores, touches = [], [], [], []
    for directory in directories:
        for name, (gray, crops, boxes) in zip(names_of(directory), data.load_fast(directory)):
            if with_depth:
                HEIGHTS.append(heightmod.channel(directory, name, INPUT_H, INPUT_W))
            images.append(data.to_input(gray, INPUT_H, INPUT_W))
            f, c, t = data.targets(crops, INPUT_H // 2, INPUT_W // 2, boxes, gray.shape)
            faces.append(f)
            cores.append(c)
            touches.append(t)
    if not images:
        raise SystemExit(f"no images in {directories}")
    hards = [hard_cells(f, t) for f, t in zip(faces, touches)]
    return np.stack(images), np.stack(faces), np.stack(cores), np.stack(touches), np.stack(hards)


def batch(rng, images, faces, cores, touches, hards, n, crop=CROP, centres=(0.5, 0.0, 0.0)):
    """Random crops with scale, flips, 90-degree turns, lighting and noise.
    `centres`: the shares of crops centred on a face cell, on a face border
    or touch cell, and on the floor near a face (`hard_cells`); the rest
    fall anywhere. Targets: face, core, then the touch map the loss weights
    with."""
    bounds = np.cumsum(centres)
    chans = 2 if HEIGHTS else 1
    xs = np.empty((n, chans, crop, crop), np.float32)
    ts = np.empty((n, 3, crop // 2, crop // 2), np.float32)
    for b in range(n):
        i = rng.integers(len(images))
        # Scale jitter of +-12 % stands for layer height and lens spread.
        s = math.exp(rng.uniform(-0.12, 0.12))
        c = int(crop / s) // 2 * 2
        # Crops centred on workpieces (the bin is mostly empty floor), on
        # the cells that decide merges and false detections, and anywhere,
        # so that walls and corners are seen as background.
        # An image without faces draws nothing here (no border or floor
        # near a face either): with the default shares this is draw for
        # draw the committed model's training.
        fy, fx = np.nonzero(faces[i])
        kind = int(np.searchsorted(bounds, rng.random(), side="right")) if len(fy) else len(centres)
        if 0 < kind < len(centres):
            fy, fx = np.nonzero(hards[i] == kind)
        elif kind == len(centres):
            fy = fx = ()
        if len(fy):
            k = rng.integers(len(fy))
            y = 2 * fy[k] - rng.integers(c // 8, c - c // 8)
            x = 2 * fx[k] - rng.integers(c // 8, c - c // 8)
        else:
            y, x = rng.integers(0, images.shape[1] - c + 1), rng.integers(0, images.shape[2] - c + 1)
        y = int(np.clip(y, 0, images.shape[1] - c)) // 2 * 2
        x = int(np.clip(x, 0, images.shape[2] - c)) // 2 * 2
        img = cv2.resize(images[i, y:y + c, x:x + c], (crop, crop),
                         interpolation=cv2.INTER_LINEAR).astype(np.float32) / 255.0
        tgt = np.stack([
            cv2.resize(t[i, y // 2:(y + c) // 2, x // 2:(x + c) // 2], (crop // 2, crop // 2),
                       interpolation=cv2.INTER_NEAREST) for t in (faces, cores, touches)])
        hgt = None
        if HEIGHTS:
            hgt = cv2.resize(HEIGHTS[i][y:y + c, x:x + c].astype(np.float32), (crop, crop),
                             interpolation=cv2.INTER_LINEAR)
        k = int(rng.integers(4))
        img, tgt = np.rot90(img, k), np.rot90(tgt, k, (1, 2))
        flip = rng.random() < 0.5
        if flip:
            img, tgt = img[:, ::-1], tgt[:, :, ::-1]
        if hgt is not None:
            hgt = np.rot90(hgt, k)
            if flip:
                hgt = hgt[:, ::-1]
            xs[b, 1] = hgt
        # Lighting: gain, offset, gamma, a linear gradient, blur, noise.
        gamma = math.exp(rng.uniform(-0.3, 0.3))
        ramp = np.linspace(-1, 1, crop, dtype=np.float32)
        img = (img ** gamma * rng.uniform(0.6, 1.4) + rng.uniform(-0.15, 0.15)
               + rng.uniform(-0.1, 0.1) * ramp[:, None] + rng.uniform(-0.1, 0.1) * ramp[None, :])
        if rng.random() < 0.3:
            img = cv2.GaussianBlur(img, (0, 0), rng.uniform(0.4, 1.0))
        img = img + rng.normal(0, rng.uniform(0.0, 0.03), img.shape)
        # Quantise to 8 bits as the camera does.
        xs[b, 0] = np.round(np.clip(img, 0, 1) * 255) / 255
        ts[b] = tgt
    return torch.from_numpy(xs), torch.from_numpy(ts)


def loss_fn(logits, targets, touch_weight, hard_fraction=0.0):
    # Cells where two faces meet decide whether they merge: weight them up.
    target = targets[:, :2]
    weight = 1 + touch_weight * targets[:, 2:3]
    cells = F.binary_cross_entropy_with_logits(logits, target, reduction="none") * weight
    bce = cells.mean()
    if hard_fraction > 0:
        # The hardest cells again (shadows, gaps, slivers are few but decide
        # precision and merges): mean over the top fraction of cell losses.
        k = max(1, int(hard_fraction * cells.numel()))
        bce = bce + torch.topk(cells.flatten(), k, sorted=False).values.mean()
    p = torch.sigmoid(logits)
    inter = (p * target).sum((0, 2, 3))
    dice = 1 - (2 * inter + 1) / (p.sum((0, 2, 3)) + target.sum((0, 2, 3)) + 1)
    return bce + dice.mean()


def save(model, args):
    if args.checkpoint:
        torch.save(model.state_dict(), args.checkpoint)
    model.eval()
    dummy = torch.zeros(1, 2 if args.depth else 1, INPUT_H, INPUT_W)
    torch.onnx.export(model, dummy, args.out, opset_version=17, input_names=["image"],
                      output_names=["logits"], dynamo=False)
    model.train()


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--data", required=True, nargs="+", help="COCO dataset directories")
    ap.add_argument("--out", required=True, help="ONNX file to write")
    ap.add_argument("--checkpoint", help="also save the torch state_dict here")
    ap.add_argument("--init", help="start from this state_dict (a --checkpoint) instead of random")
    ap.add_argument("--touch-weight", type=float, default=0.0,
                    help="extra loss weight on cells where two faces meet")
    ap.add_argument("--hard-fraction", type=float, default=0.0,
                    help="add the mean loss of this fraction of the hardest cells (0: off)")
    ap.add_argument("--centres", type=float, nargs=3, default=(0.5, 0.0, 0.0),
                    metavar=("FACE", "BORDER", "NEAR"),
                    help="shares of crops centred on a face, a face border or touch, the floor "
                         "near a face (the rest: anywhere)")
    ap.add_argument("--dilations", type=int, nargs="+", default=DILATIONS,
                    help="dilations of the 1/8 blocks after the stride-2 one (net.py)")
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--minutes", type=float, default=0,
                    help="also stop (and end the schedule) after this much training time (0: no limit)")
    ap.add_argument("--batch", type=int, default=16)
    ap.add_argument("--crop", type=int, default=CROP, help="training crop side, input px (even)")
    ap.add_argument("--save-every", type=int, default=0,
                    help="also write --out and --checkpoint every this many steps (0: only at the end)")
    ap.add_argument("--lr", type=float, default=3e-3)
    ap.add_argument("--threads", type=int, default=1,
                    help="torch threads (1 is fastest on a busy machine)")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--depth", action="store_true", help="experiment: a height channel from truth depth")
    ap.add_argument("--truth-of", nargs=2, action="append", default=[], metavar=("STEREO", "TRUTH"),
                    help="experiment 2: the floor of STEREO's height channel from TRUTH's depth")
    args = ap.parse_args()

    random.seed(args.seed)
    np.random.seed(args.seed)
    torch.manual_seed(args.seed)
    torch.set_num_threads(args.threads)
    rng = np.random.default_rng(args.seed)

    t0 = time.time()
    for st, tr in args.truth_of:
        heightmod.TRUTH[st] = tr
    images, faces, cores, touches, hards = load(args.data, args.depth)
    print(f"loaded {len(images)} images in {time.time() - t0:.0f} s", flush=True)

    model = PickNet(dilations=tuple(args.dilations))
    if args.depth:
        model.stem[0] = torch.nn.Conv2d(2, 16, 3, 2, 1)
    if args.init:
        model.load_state_dict(torch.load(args.init, map_location="cpu"))
    opt = torch.optim.AdamW(model.parameters(), lr=args.lr, weight_decay=1e-4)
    warm = max(1, args.steps // 20)
    t0 = time.time()

    def progress(step):
        # Warm-up then cosine over the steps, or over the time budget if
        # that runs out first (the log says how many steps were reached).
        done = step / args.steps
        if args.minutes:
            done = max(done, (time.time() - t0) / (60 * args.minutes))
        return min(done, 1.0)

    step, running = 0, 0.0
    for step in range(1, args.steps + 1):
        for group in opt.param_groups:
            group["lr"] = args.lr * min(1.0, step / warm) * 0.5 * (1 + math.cos(math.pi * progress(step)))
        x, t = batch(rng, images, faces, cores, touches, hards, args.batch, args.crop,
                     args.centres)
        loss = loss_fn(model(x), t, args.touch_weight, args.hard_fraction)
        opt.zero_grad()
        loss.backward()
        opt.step()
        running += loss.item()
        if step % 100 == 0:
            print(f"step {step} loss {running / 100:.4f} lr {opt.param_groups[0]['lr']:.2e} "
                  f"{time.time() - t0:.0f} s", flush=True)
            running = 0.0
        if progress(step) >= 1.0:
            break
        if args.save_every and step % args.save_every == 0:
            save(model, args)
            model.train()
    save(model, args)
    print(f"wrote {args.out} after {step} steps, {time.time() - t0:.0f} s")


if __name__ == "__main__":
    main()
