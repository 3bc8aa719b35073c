"""TEMPORARY bridge until `pickcell twin dataset` exists: writes random scene
files (seeded heaps from the twin's generator, and flat layouts of touching
cubes with black lines, dents and chipped corners), renders each with
`pickcell twin render`, and collects left.png + masks.png into the COCO
layout train.py and `pickcell bench segment` read (uncompressed RLE).

  $PYTHON models/twin_scenes.py --count 200 --seed 1 --out DIR [--pickcell BIN]
"""

import argparse
import json
import math
import os
import shutil
import subprocess

import cv2
import numpy as np

COLOURS_10 = ["#d9d4c8", "#c8c2b0", "#e6e1d6", "#9fb4c8", "#b0b0b0"]
COLOURS_5 = ["#b8925f", "#bf9a66", "#b38c5c", "#a07850", "#c9a877"]
DEFECTS = ["black-line", "dent", "chipped-corner"]


def heap(rng, seed):
    edge = float(rng.choice([5.0, 10.0]))
    count = int(rng.integers(3, 16 if edge == 5 else 10))
    colour = str(rng.choice(COLOURS_5 if edge == 5 else COLOURS_10))
    err = 0.03 if edge == 5 else 0.0
    return (f"[generate]\ncount = {count}\nedge_mm = {edge}\nlayers = {int(rng.integers(1, 4))}\n"
            f"seed = {seed}\ncolour = \"{colour}\"\nsize_error = {err}\n")


def flat(rng):
    """Touching cubes on the stage in rows, many with defects."""
    cx, cy = 200.0 + rng.uniform(-30, 30), 50.0 + rng.uniform(-25, 25)
    out = []
    for _ in range(int(rng.integers(1, 4))):
        edge = float(rng.choice([5.0, 10.0]))
        yaw = rng.uniform(-45, 45)
        n = int(rng.integers(1, 6))
        gap = rng.uniform(0.05, 1.0)
        a = math.radians(yaw)
        x0, y0 = cx + rng.uniform(-25, 25), cy + rng.uniform(-20, 20)
        for k in range(n):
            d = k * (edge + gap)
            x, y = x0 + d * math.cos(a), y0 + d * math.sin(a)
            defects = [str(d) for d in DEFECTS if rng.random() < (0.35 if edge == 5 else 0.15)]
            colour = str(rng.choice(COLOURS_5 if edge == 5 else COLOURS_10))
            out.append((edge, x, y, yaw + rng.normal(0, 2), colour, defects))
    # Drop cubes that overlap an earlier one (rows may cross).
    kept = []
    for c in out:
        if all(math.hypot(c[1] - k[1], c[2] - k[2]) > 0.75 * (c[0] + k[0]) for k in kept):
            kept.append(c)
    text = ""
    for edge, x, y, yaw, colour, defects in kept:
        err = 0.03 if edge == 5 else 0.0
        text += (f"[[cube]]\nedge_mm = {edge}\ncentre_mm = [{x:.2f}, {y:.2f}, {edge / 2}]\n"
                 f"yaw_deg = {yaw:.1f}\ncolour = \"{colour}\"\nsize_error = {err}\n"
                 f"defects = {json.dumps(defects)}\n\n")
    return text, kept


def rle(mask):
    flat_ = mask.T.reshape(-1)
    bounds = np.concatenate([[0], np.flatnonzero(np.diff(flat_)) + 1, [flat_.size]])
    counts = np.diff(bounds).tolist()
    if flat_[0]:
        counts = [0] + counts
    return {"counts": counts, "size": [int(mask.shape[0]), int(mask.shape[1])]}


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--count", type=int, required=True)
    ap.add_argument("--seed", type=int, required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--pickcell", default="target/release/pickcell")
    args = ap.parse_args()
    os.makedirs(os.path.join(args.out, "images"), exist_ok=True)
    work = os.path.join(args.out, "render")
    coco = {"images": [], "annotations": [],
            "categories": [{"id": 1, "name": "cube_5mm"}, {"id": 2, "name": "cube_10mm"}]}
    ann_id = 1
    for i in range(args.count):
        rng = np.random.default_rng([args.seed, i])
        scene = os.path.join(work, "scene.toml")
        os.makedirs(work, exist_ok=True)
        if rng.random() < 0.5:
            text = heap(rng, args.seed * 100000 + i)
        else:
            text, kept = flat(rng)
            if not kept:
                text = heap(rng, args.seed * 100000 + i)
        with open(scene, "w") as f:
            f.write(text)
        subprocess.run([args.pickcell, "twin", "render", "--scene", scene, "--out", work,
                        "--seed", str(args.seed * 100000 + i)], check=True,
                       stdout=subprocess.DEVNULL)
        name = f"images/{i:05d}.png"
        shutil.copy(os.path.join(work, "left.png"), os.path.join(args.out, name))
        masks = cv2.imread(os.path.join(work, "masks.png"), cv2.IMREAD_UNCHANGED)
        with open(os.path.join(work, "truth.json")) as f:
            truth = json.load(f)
        h, w = masks.shape
        coco["images"].append({"id": i + 1, "file_name": name, "width": w, "height": h})
        for cube in truth["cubes"]:
            m = masks == cube["id"]
            area = int(m.sum())
            # A cube less than a quarter visible is not a pick candidate.
            if area == 0 or cube["visible_fraction"] < 0.25:
                continue
            ys, xs = np.nonzero(m)
            coco["annotations"].append({
                "id": ann_id, "image_id": i + 1, "category_id": 1 if cube["edge_mm"] < 7.5 else 2,
                "segmentation": rle(m.astype(np.uint8)), "area": area, "iscrowd": 0,
                "bbox": [int(xs.min()), int(ys.min()), int(xs.max() - xs.min() + 1),
                         int(ys.max() - ys.min() + 1)],
                "defects": cube["defects"], "layer": cube["layer"],
            })
            ann_id += 1
        if i % 20 == 0:
            print(f"{i}/{args.count}", flush=True)
    shutil.rmtree(work)
    with open(os.path.join(args.out, "annotations.json"), "w") as f:
        json.dump(coco, f)
    print(f"wrote {args.count} images, {ann_id - 1} instances to {args.out}")


if __name__ == "__main__":
    main()
