"""Read a COCO instance-segmentation dataset (as written by
`pickcell twin dataset`) and turn it into network inputs and targets.

The pre-processing here must match src/vision/segment.rs: the region of
interest (the whole image) is scaled to the model's input size with
cv2.resize INTER_LINEAR and divided by 255. Targets live on the output grid
(half the input size):
  face: the cell is covered by an instance's visible top face;
  core: the cell is at least CORE_FRACTION of the way from the face's
        border to its centre (distance transform), so cores of touching
        faces are separated by background.
"""

import json
import os

import cv2
import numpy as np

CORE_FRACTION = 0.45


def decode_rle(counts, h, w):
    """COCO run-length mask (column-major), counts as a list or a string."""
    if isinstance(counts, str):
        counts = _rle_string_to_counts(counts)
    flat = np.zeros(h * w, np.uint8)
    pos, val = 0, 0
    for c in counts:
        if val:
            flat[pos:pos + c] = 1
        pos += c
        val ^= 1
    return flat.reshape(w, h).T


def _rle_string_to_counts(s):
    # The compressed form of pycocotools' maskApi.c rleFrString.
    counts, i, n = [], 0, len(s)
    while i < n:
        x, k, more = 0, 0, True
        while more:
            c = ord(s[i]) - 48
            x |= (c & 0x1F) << (5 * k)
            more = bool(c & 0x20)
            i += 1
            k += 1
            if not more and (c & 0x10):
                x |= -1 << (5 * k)
        if len(counts) > 2:
            x += counts[-2]
        counts.append(x)
    return counts


def decode_segmentation(seg, h, w):
    if isinstance(seg, list):  # polygons
        mask = np.zeros((h, w), np.uint8)
        for poly in seg:
            pts = np.asarray(poly, np.float64).reshape(-1, 2)
            cv2.fillPoly(mask, [np.round(pts * 16).astype(np.int32)], 1, shift=4)
        return mask
    size = seg.get("size", [h, w])
    return decode_rle(seg["counts"], size[0], size[1])


def load_coco(directory, annotations=None):
    """Yields (image path, gray image, list of (mask, annotation))."""
    if annotations is None:
        candidates = [f for f in sorted(os.listdir(directory)) if f.endswith(".json")]
        if not candidates:
            raise FileNotFoundError(f"no COCO .json file in {directory}")
        annotations = os.path.join(directory, candidates[0])
    with open(annotations) as f:
        coco = json.load(f)
    by_image = {}
    for a in coco["annotations"]:
        by_image.setdefault(a["image_id"], []).append(a)
    base = os.path.dirname(annotations)
    for im in sorted(coco["images"], key=lambda i: i["id"]):
        path = os.path.join(base, im["file_name"])
        gray = cv2.imread(path, cv2.IMREAD_GRAYSCALE)
        if gray is None:
            raise FileNotFoundError(f"cannot read image {path} listed in {annotations}")
        h, w = gray.shape
        anns = [(decode_segmentation(a["segmentation"], h, w), a) for a in by_image.get(im["id"], [])]
        yield path, gray, anns


def load_fast(directory):
    """Like `load_coco`, from the dataset's `top_faces/` id images (the same
    pixels as the RLE masks) instead of decoding RLE. Yields (gray image,
    list of mask crops, list of their boxes x0, y0, x1, y1)."""
    path = os.path.join(directory, "annotations.json")
    with open(path) as f:
        coco = json.load(f)
    by_image = {}
    for a in coco["annotations"]:
        by_image.setdefault(a["image_id"], []).append(a)
    for im in sorted(coco["images"], key=lambda i: i["id"]):
        name = os.path.join(directory, im["file_name"])
        gray = cv2.imread(name, cv2.IMREAD_GRAYSCALE)
        ids = cv2.imread(name.replace("images", "top_faces", 1), cv2.IMREAD_UNCHANGED)
        if gray is None or ids is None:
            raise FileNotFoundError(f"cannot read {name} or its top_faces/ image ({path})")
        crops, boxes = [], []
        for a in by_image.get(im["id"], []):
            x, y, bw, bh = a["bbox"]
            box = (x, y, x + bw, y + bh)
            crops.append(ids[y:y + bh, x:x + bw] == a["cube_id"])
            boxes.append(box)
        yield gray, crops, boxes


def to_input(gray, in_h, in_w):
    return cv2.resize(gray, (in_w, in_h), interpolation=cv2.INTER_LINEAR)


def area_weights(n_in, n_out):
    """n_out x n_in matrix of the share of each input pixel in each output
    cell: the INTER_AREA rule for shrinking, as one matrix product."""
    scale = n_in / n_out
    edges = np.arange(n_out + 1) * scale
    lo, hi = edges[:-1, None], edges[1:, None]
    px = np.arange(n_in)[None, :]
    return (np.clip(np.minimum(hi, px + 1) - np.maximum(lo, px), 0, None) / scale).astype(np.float32)


def shrink(crop, box, wy, wx):
    """Cover fraction per output cell of a mask that is zero outside `box`
    (x0, y0, x1, y1) and `crop` inside it, with the row and column weights
    of `area_weights`."""
    x0, y0, x1, y1 = box
    return wy[:, y0:y1] @ crop.astype(np.float32) @ wx[:, x0:x1].T


def targets(masks, out_h, out_w, boxes=None, image_size=None):
    """face, core and touch maps (uint8 0/1) on the output grid. Each mask
    is a whole image, or with `boxes` (x0, y0, x1, y1 per mask) the crop of
    its box, which is much faster (then `image_size` = (h, w) is needed)."""
    face = np.zeros((out_h, out_w), np.uint8)
    core = np.zeros((out_h, out_w), np.uint8)
    near = np.zeros((out_h, out_w), np.uint8)  # how many faces lie within one cell
    ring = np.ones((3, 3), np.uint8)
    if not masks:
        return face, core, near
    if boxes is None:
        h, w = masks[0].shape
        boxes = [(0, 0, w, h)] * len(masks)
    h = max(b[3] for b in boxes) if image_size is None else image_size[0]
    w = max(b[2] for b in boxes) if image_size is None else image_size[1]
    wy, wx = area_weights(h, out_h), area_weights(w, out_w)
    for m, box in zip(masks, boxes):
        small = shrink(m, box, wy, wx) > 0.5
        if not small.any():
            continue
        small = small.astype(np.uint8)
        face |= small
        dist = cv2.distanceTransform(np.pad(small, 1), cv2.DIST_L2, 3)[1:-1, 1:-1]
        core |= (dist >= max(1.0, CORE_FRACTION * dist.max())).astype(np.uint8) & small
        near += cv2.dilate(small, ring)
    return face, core, (near >= 2).astype(np.uint8)
