"""Where each raw left pixel lies in pickcell's rectified left image, from
calib.toml via cv2.stereoRectify (pickcell follows its conventions)."""
import tomllib
import cv2
import numpy as np


def load(path):
    c = tomllib.load(open(path, "rb"))
    def cam(k):
        s = c[k]; d = s["distortion"]
        K = np.array([[s["fx"], 0, s["cx"]], [0, s["fy"], s["cy"]], [0, 0, 1]], float)
        D = np.array([d["k1"], d["k2"], d["p1"], d["p2"], d["k3"]], float)
        return K, D, (s["width"], s["height"])
    K1, D1, size = cam("left"); K2, D2, _ = cam("right")
    R = np.array(c["stereo"]["rotation"], float); T = np.array(c["stereo"]["translation_mm"], float).reshape(3, 1)
    return K1, D1, K2, D2, size, R, T


def rectified_coords(path, f=None, cx=None, cy=None):
    K1, D1, K2, D2, size, R, T = load(path)
    R1, R2, P1, P2, Q, _, _ = cv2.stereoRectify(K1, D1, K2, D2, size, R, T, flags=0, alpha=-1)
    if f is not None:
        P1 = P1.copy(); P1[0, 0] = P1[1, 1] = f; P1[0, 2] = cx; P1[1, 2] = cy
    w, h = size
    v, u = np.mgrid[0:h, 0:w].astype(np.float32)
    pts = np.stack([u.ravel(), v.ravel()], 1)[:, None, :]
    r = cv2.undistortPoints(pts, K1, D1, R=R1, P=P1).reshape(h, w, 2)
    return r, (K1, D1, R1, P1)
