"""The defect set: the case the reference system missed. Writes scene files
of hand-made 5 mm cubes on the stage, every one with a black line or a dent
(some with both, some with a chipped corner too), in rows of touching cubes
and alone; renders each with `pickcell twin render`; and collects left.png
and masks.png (whole visible cubes) with each cube's defects into COCO for
`pickcell bench segment --whole-cube-truth` (the annotations of
`pickcell twin dataset` carry no defects, so this set is made separately).

  $PYTHON models/defect_scenes.py --count 60 --seed 3 --out DIR [--pickcell BIN]
"""

import argparse
import json
import math
import os
import shutil
import subprocess

import cv2
import numpy as np

COLOURS_5 = ["#b8925f", "#bf9a66", "#b38c5c", "#a07850", "#c9a877"]
MISSED = ["black-line", "dent"]  # what the reference system missed


def flat(rng):
    """Rows of touching 5 mm cubes on the stage, each with a line or dent."""
    cx, cy = 200.0 + rng.uniform(-30, 30), 50.0 + rng.uniform(-25, 25)
    out = []
    for _ in range(int(rng.integers(1, 4))):
        edge = 5.0
        yaw = rng.uniform(-45, 45)
        n = int(rng.integers(1, 6))
        gap = rng.uniform(0.05, 1.0)
        a = math.radians(yaw)
        x0, y0 = cx + rng.uniform(-25, 25), cy + rng.uniform(-20, 20)
        for k in range(n):
            d = k * (edge + gap)
            x, y = x0 + d * math.cos(a), y0 + d * math.sin(a)
            defects = [str(rng.choice(MISSED))]
            if rng.random() < 0.3:
                defects = list(MISSED)
            if rng.random() < 0.2:
                defects.append("chipped-corner")
            colour = str(rng.choice(COLOURS_5))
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
        text, _ = flat(rng)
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
