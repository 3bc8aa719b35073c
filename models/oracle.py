"""The bound of the face + core representation: what recall and precision a
network would reach whose outputs were exactly its training targets.

The targets (data.targets, on the output grid) go through a Python copy of
the Rust post-processing's core: 4-connected cores are the seeds, face
cells join the core that reaches them first, cells are mapped back to
image pixels by the cell they lie in (segment.rs interpolates the borders;
here the nearest cell), instances under 300 image pixels are dropped, and
a face is found when an instance covers it with mask IoU >= 0.5 (as
`pickcell bench segment`). Misses that are left say what the network can
never be taught, however large it is.

  $PYTHON models/oracle.py --dataset DIR [--grid-scale S] [--min-area PX]

`--grid-scale` makes the grid S times finer than the model's output (2: the
input's resolution), `--min-area` changes the size rule: what a finer
output would buy. It also counts the faces that the truth shows in pieces
(cut by a cube lying across them): a connected mask covers only one piece,
and the others become false detections.
"""

import argparse
import collections

import cv2
import numpy as np

import data
from export import INPUT_H, INPUT_W

MIN_AREA_PX = 300  # segment.rs min_area_px


def instances(face, core, shape, min_area=MIN_AREA_PX):
    """Instance masks in image pixels from face and core grids."""
    n, label = cv2.connectedComponents(core, connectivity=4)
    label = label.astype(np.int32)
    h, w = face.shape
    queue = collections.deque(zip(*np.nonzero(label)))
    while queue:
        y, x = queue.popleft()
        for yy, xx in ((y, x + 1), (y + 1, x), (y, x - 1), (y - 1, x)):
            if 0 <= yy < h and 0 <= xx < w and face[yy, xx] and not label[yy, xx]:
                label[yy, xx] = label[y, x]
                queue.append((yy, xx))
    full = cv2.resize(label.astype(np.float32), shape[::-1], interpolation=cv2.INTER_NEAREST)
    masks = (full == k for k in range(1, n))
    return [m for m in masks if m.sum() >= min_area]


def largest_piece_share(crop):
    """Share of a face's visible pixels in its largest 8-connected piece,
    and whether a second piece holds at least a tenth of them."""
    _, _, stats, _ = cv2.connectedComponentsWithStats(crop.astype(np.uint8), connectivity=8)
    areas = np.sort(stats[1:, cv2.CC_STAT_AREA])[::-1]
    return areas[0] / areas.sum(), len(areas) > 1 and areas[1] >= 0.1 * areas.sum()


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--dataset", required=True, help="directory from `pickcell twin dataset`")
    ap.add_argument("--grid-scale", type=float, default=1.0,
                    help="output grid this many times finer than the model's (default 1)")
    ap.add_argument("--min-area", type=int, default=MIN_AREA_PX,
                    help=f"drop instances under this many image pixels (default {MIN_AREA_PX})")
    args = ap.parse_args()
    out_h, out_w = round(INPUT_H // 2 * args.grid_scale), round(INPUT_W // 2 * args.grid_scale)
    found = total = detections = split = unmatchable = 0
    missed = collections.Counter()
    for gray, crops, boxes in data.load_fast(args.dataset):
        face, core, _ = data.targets(crops, out_h, out_w, boxes, gray.shape)
        masks = instances(face, core, gray.shape, args.min_area)
        detections += len(masks)
        used = set()
        for crop, (x0, y0, x1, y1) in zip(crops, boxes):
            total += 1
            share, in_pieces = largest_piece_share(crop)
            split += in_pieces
            unmatchable += share < 0.5
            best, best_k = 0.0, None
            for k, m in enumerate(masks):
                inter = (m[y0:y1, x0:x1] & crop).sum()
                if k in used or not inter:
                    continue
                iou = inter / (m.sum() + crop.sum() - inter)
                if iou > best:
                    best, best_k = iou, k
            if best >= 0.5:
                found += 1
                used.add(best_k)
            else:
                area = int(crop.sum())
                missed["under 300 px" if area < 300 else
                       "300-1000 px" if area < 1000 else "1000 px and more"] += 1
    print(f"{args.dataset}: {total} faces, output grid {out_w}x{out_h}, min area {args.min_area} px")
    print(f"  recall    {100 * found / total:.1f} % ({found} / {total})")
    print(f"  precision {100 * found / max(detections, 1):.1f} % ({found} / {detections})")
    for what, n in sorted(missed.items()):
        print(f"  missed, {what}: {n}")
    print(f"  truth faces in pieces (the second >= 10 %): {split} ({100 * split / total:.1f} %), "
          f"no piece with half the face: {unmatchable} ({100 * unmatchable / total:.1f} %)")


if __name__ == "__main__":
    main()
