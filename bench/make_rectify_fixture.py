"""Write bench/fixtures/rectify_opencv.json: a converged stereo rig and what
OpenCV's stereoRectify (flags=0, alpha=0 and alpha=-1) makes of it. The Rust
test src/vision/rectify/tests.rs compares our rectification with it.

Run: $PYTHON bench/make_rectify_fixture.py   (needs bench/requirements.txt)
"""
import json
import os

import cv2
import numpy as np

here = os.path.dirname(os.path.abspath(__file__))
w, h = 1280, 1024
k1 = np.array([[2750.0, 0, 652.0], [0, 2745.0, 498.0], [0, 0, 1]])
k2 = np.array([[2760.0, 0, 630.0], [0, 2758.0, 520.0], [0, 0, 1]])
d1 = np.array([-0.08, 0.04, 0.0005, -0.0003, 0.0])
d2 = np.array([-0.07, 0.03, -0.0004, 0.0002, 0.0])


def look_at(centre, target, down):
    """World-to-camera rotation of a camera at centre looking at target."""
    z = target - centre
    z /= np.linalg.norm(z)
    x = np.cross(down, z)
    x /= np.linalg.norm(x)
    return np.array([x, np.cross(z, x), z])


# Cameras 160 mm apart, 300 mm above the bin, converged on it, slightly
# imperfect (a few mm and tenths of a degree off) like a real mount.
c_l, c_r = np.array([-80.0, 0.0, 0.0]), np.array([80.0, 1.2, -0.8])
rw_l = look_at(c_l, np.array([0.0, 0.0, 300.0]), np.array([0.0, 1.0, 0.0]))
rw_r = look_at(c_r, np.array([1.5, -0.7, 300.0]), np.array([0.01, 1.0, 0.0]))
r = rw_r @ rw_l.T
t = rw_r @ (c_l - c_r)
out = {
    "width": w, "height": h,
    "k1": k1.tolist(), "d1": d1.tolist(), "k2": k2.tolist(), "d2": d2.tolist(),
    "r": r.tolist(), "t": t.tolist(),
    "left_world_to_camera": rw_l.tolist(), "left_centre": c_l.tolist(), "cases": [],
}
for alpha in (0.0, -1.0):
    r1, r2, p1, p2, q, _, _ = cv2.stereoRectify(
        k1, d1, k2, d2, (w, h), r, t.reshape(3, 1), flags=0, alpha=alpha)
    out["cases"].append({
        "alpha": alpha, "r1": r1.tolist(), "r2": r2.tolist(),
        "p1": p1.tolist(), "p2": p2.tolist(), "q": q.tolist(),
    })
with open(os.path.join(here, "fixtures", "rectify_opencv.json"), "w") as f:
    json.dump(out, f, indent=1)
