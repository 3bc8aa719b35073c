"""Experiment (session 24): a height channel from a depth image (the twin's
truth, or pickcell's stereo mapped to the raw left image), 0 where there is
no depth. Height = the local floor's depth (the farthest depth within about
300 px, smoothed) minus the depth."""
import os
import cv2
import numpy as np


def height(depth_u16):
    z = depth_u16.astype(np.float32) / 20.0
    h, w = z.shape
    # Farthest valid depth per 8 x 8 block; blocks without any take their
    # neighbours' (sparse stereo), then a closing removes the workpieces.
    small = z[: h // 8 * 8, : w // 8 * 8].reshape(h // 8, 8, w // 8, 8).max((1, 3))
    for _ in range(64):
        holes = small == 0
        if not holes.any():
            break
        small[holes] = cv2.dilate(small, np.ones((3, 3), np.uint8))[holes]
    far = cv2.morphologyEx(small, cv2.MORPH_CLOSE, np.ones((37, 37), np.uint8))
    far = cv2.GaussianBlur(far, (0, 0), 6)
    floor = cv2.resize(far, (w, h), interpolation=cv2.INTER_LINEAR)
    return np.where(z > 0, floor - z, 0).astype(np.float32)


def height_over(depth_u16, floor_u16):
    """Height of `depth_u16` (stereo, sparse) over the floor of the dense
    `floor_u16` (truth): the floor stands for the cell's calibrated stage."""
    z = depth_u16.astype(np.float32) / 20.0
    zt = floor_u16.astype(np.float32) / 20.0
    floor = zt + height(floor_u16)
    return np.where(z > 0, floor - z, 0).astype(np.float32)


TRUTH = {}  # stereo dataset dir -> truth-depth dataset dir (experiment 2)


def channel(directory, name, in_h, in_w):
    d = cv2.imread(os.path.join(directory, "depth", name), cv2.IMREAD_UNCHANGED)
    if directory in TRUTH:
        t = cv2.imread(os.path.join(TRUTH[directory], "depth", name), cv2.IMREAD_UNCHANGED)
        hm = height_over(d, t)
    else:
        hm = height(d)
    small = cv2.resize(hm, (in_w, in_h), interpolation=cv2.INTER_AREA)
    return np.clip(small / 30.0, -0.5, 1.5).astype(np.float16)
