"""TEMPORARY stand-in for `pickcell twin dataset`: draws simple top views of
5 mm and 10 mm cubes (perspective sides, layers, touching neighbours, black
lines, dents, chipped corners, lighting changes) and writes the same COCO
layout (images/*.png + annotations.json, uncompressed RLE top-face masks).
Only for exercising the pipeline until the twin's renderer is available.

  $PYTHON models/synth.py --count 300 --seed 1 --out DIR
"""

import argparse
import json
import math
import os

import cv2
import numpy as np

W, H = 1280, 1024
F_PX = 1350.0  # focal length, px: a 10 mm face at 300 mm is 45 px
CAM_H = 300.0  # camera above the stage, mm


def project(pts, z):
    """Cell mm (x, y at height z) to image px; camera above (0, 0)."""
    s = F_PX / (CAM_H - z)
    return np.stack([W / 2 + pts[:, 0] * s, H / 2 + pts[:, 1] * s], 1)


def square(cx, cy, edge, yaw, rng, irregular):
    c, s = math.cos(yaw), math.sin(yaw)
    half = edge / 2
    corners = np.array([[-half, -half], [half, -half], [half, half], [-half, half]])
    if irregular:
        corners = corners * (1 + rng.uniform(-0.06, 0.06, corners.shape))
    rot = np.array([[c, -s], [s, c]])
    return corners @ rot.T + [cx, cy]


def rle(mask):
    flat = mask.T.reshape(-1)
    change = np.flatnonzero(np.diff(flat)) + 1
    bounds = np.concatenate([[0], change, [flat.size]])
    counts = np.diff(bounds).tolist()
    if flat[0]:
        counts = [0] + counts
    return {"counts": counts, "size": [int(mask.shape[0]), int(mask.shape[1])]}


def place_cubes(rng):
    """Cubes as (x, y, z_bottom, edge, yaw, defects) in mm, touching often."""
    edge = 10.0 if rng.random() < 0.5 else 5.0
    mixed = rng.random() < 0.3
    cubes = []
    occupied = []  # (polygon, z_bottom)
    n = int(rng.integers(4, 30 if edge == 5 else 16))
    span = 90.0
    for _ in range(n * 4):
        if len(cubes) >= n:
            break
        e = (10.0 if rng.random() < 0.5 else 5.0) if mixed else edge
        if cubes and rng.random() < 0.6:
            # Touch a previous cube: same yaw, one edge apart plus a tiny gap.
            bx, by, bz, be, byaw, _ = cubes[int(rng.integers(len(cubes)))]
            ang = byaw + rng.integers(4) * math.pi / 2
            d = (be + e) / 2 + rng.uniform(0.0, 0.6)
            x, y, yaw = bx + d * math.cos(ang), by + d * math.sin(ang), byaw + rng.normal(0, 0.03)
            z = bz
        else:
            x, y = rng.uniform(-span, span), rng.uniform(-span * 0.8, span * 0.8)
            yaw, z = rng.uniform(0, math.pi / 2), 0.0
        poly = square(x, y, e * 1.02, yaw, rng, False)
        # Stack on what is below, or reject an overlap on the same level.
        below = [oz + oe for (op, oz, oe) in occupied if overlap(poly, op)]
        if below:
            if rng.random() < 0.5:
                continue
            z = max(below)
            if z > 25:
                continue
        cubes.append((x, y, z, e, yaw, defects(rng, e)))
        occupied.append((poly, z, e))
    return cubes


def overlap(a, b):
    ra = cv2.boundingRect(np.round(a * 4).astype(np.int32))
    rb = cv2.boundingRect(np.round(b * 4).astype(np.int32))
    if ra[0] > rb[0] + rb[2] or rb[0] > ra[0] + ra[2] or ra[1] > rb[1] + rb[3] or rb[1] > ra[1] + ra[3]:
        return False
    inter, _ = cv2.intersectConvexConvex(a.astype(np.float32), b.astype(np.float32))
    return inter > 0.5


def defects(rng, edge):
    out = []
    if rng.random() < (0.4 if edge == 5 else 0.15):
        out.append("black_line")
    if rng.random() < (0.3 if edge == 5 else 0.1):
        out.append("dent")
    if rng.random() < 0.15:
        out.append("chipped_corner")
    return out


def fill(img, poly, value):
    cv2.fillPoly(img, [np.round(poly * 16).astype(np.int32)], value, lineType=cv2.LINE_AA, shift=4)


def render(rng):
    base = rng.uniform(40, 150)
    low = cv2.resize(rng.normal(0, 1, (12, 15)), (W, H), interpolation=cv2.INTER_CUBIC)
    img = np.clip(base + low * rng.uniform(3, 15) + rng.normal(0, 4, (H, W)), 0, 255).astype(np.float32)
    ids = np.zeros((H, W), np.uint16)
    cubes = sorted(place_cubes(rng), key=lambda c: c[2])
    full_area = {}
    for k, (x, y, z, e, yaw, dfx) in enumerate(cubes, 1):
        irregular = e == 5
        top_mm = square(x, y, e, yaw, rng, irregular)
        top = project(top_mm, z + e)
        bottom = project(top_mm, z)
        if "chipped_corner" in dfx:
            i = int(rng.integers(4))
            a, b, c = top[i - 1], top[i], top[(i + 1) % 4]
            t = rng.uniform(0.15, 0.3)
            top = np.concatenate([top[:i], [b + (a - b) * t, b + (c - b) * t], top[i + 1:]])
        hull = cv2.convexHull(np.concatenate([top, bottom]).astype(np.float32))[:, 0]
        side_v = rng.uniform(20, 90)
        bright = rng.uniform(110, 240) if e == 10 else rng.uniform(70, 200)
        layer = np.zeros((H, W), np.uint8)
        fill(layer, hull, 255)
        img[layer > 0] = side_v + rng.normal(0, 3)
        ids[layer > 0] = 0
        face = np.zeros((H, W), np.uint8)
        fill(face, top, 255)
        shade = bright + rng.normal(0, 4, (H, W)).astype(np.float32)
        m = face > 127
        img[m] = shade[m]
        if "black_line" in dfx:
            p0 = top[int(rng.integers(len(top)))]
            p1 = top.mean(0) + rng.normal(0, 3, 2)
            cv2.line(img, tuple(np.round(p0).astype(int)), tuple(np.round(p1 * 2 - p0).astype(int)),
                     float(rng.uniform(5, 40)), int(rng.integers(1, 4)))
        if "dent" in dfx:
            c = top.mean(0) + rng.normal(0, 2, 2)
            r = max(2, int(e * rng.uniform(0.6, 1.2)))
            dent = np.zeros((H, W), np.uint8)
            cv2.circle(dent, tuple(np.round(c).astype(int)), r, 255, -1)
            dm = (dent > 0) & m
            img[dm] = img[dm] * rng.uniform(0.5, 0.8)
        ids[m] = k
        full_area[k] = int(m.sum())
    gain = rng.uniform(0.7, 1.3)
    img = cv2.GaussianBlur(img * gain, (0, 0), rng.uniform(0.5, 1.1))
    img = np.clip(img + rng.normal(0, rng.uniform(1, 4), img.shape), 0, 255).astype(np.uint8)
    return img, ids, full_area, cubes


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--count", type=int, required=True)
    ap.add_argument("--seed", type=int, required=True)
    ap.add_argument("--out", required=True)
    args = ap.parse_args()
    os.makedirs(os.path.join(args.out, "images"), exist_ok=True)
    coco = {"images": [], "annotations": [],
            "categories": [{"id": 1, "name": "cube_5mm"}, {"id": 2, "name": "cube_10mm"}]}
    ann_id = 1
    for i in range(args.count):
        rng = np.random.default_rng([args.seed, i])
        img, ids, full_area, cubes = render(rng)
        name = f"images/{i:05d}.png"
        cv2.imwrite(os.path.join(args.out, name), img)
        coco["images"].append({"id": i + 1, "file_name": name, "width": W, "height": H})
        for k, (x, y, z, e, yaw, dfx) in enumerate(cubes, 1):
            m = ids == k
            area = int(m.sum())
            # A face less than a quarter visible is not a pick candidate.
            if area == 0 or area < 0.25 * full_area[k]:
                continue
            ys, xs = np.nonzero(m)
            coco["annotations"].append({
                "id": ann_id, "image_id": i + 1, "category_id": 1 if e == 5 else 2,
                "segmentation": rle(m.astype(np.uint8)), "area": area, "iscrowd": 0,
                "bbox": [int(xs.min()), int(ys.min()), int(xs.max() - xs.min() + 1),
                         int(ys.max() - ys.min() + 1)],
                "defects": dfx, "layer": int(round(z / e)) + 1,
            })
            ann_id += 1
    with open(os.path.join(args.out, "annotations.json"), "w") as f:
        json.dump(coco, f)
    print(f"wrote {args.count} images, {ann_id - 1} faces to {args.out}")


if __name__ == "__main__":
    main()
