"""Run pickcell's stereo (the cell's settings) on every pair of a dataset
with right/ images, and write depth/NAME.png: the rectified depth (mm x 20,
0 where stereo has none) at each raw left pixel."""
import json, os, subprocess, sys, tempfile
from concurrent.futures import ThreadPoolExecutor
import cv2, numpy as np
HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, HERE)
import rectmap
sys.path.insert(0, os.path.join(ROOT, "bench"))
from compare_stereo import read_pfm

B = os.path.join(ROOT, "target", "release", "pickcell")
ARGS = ["--bin", "200,50,120,100,0,50", "--resolution", "half", "--p1", "10", "--p2", "120",
        "--flat-step", "0", "--uniqueness", "10", "--threads", "1"]


def main(d):
    calib = os.path.join(d, "calib.toml")
    os.makedirs(os.path.join(d, "depth"), exist_ok=True)
    names = sorted(os.listdir(os.path.join(d, "images")))
    tmp = tempfile.mkdtemp()
    # Q from one run.
    subprocess.run([B, "bench", "stereo", "--left", os.path.join(d, "images", names[0]), "--right",
                    os.path.join(d, "right", names[0]), "--calib", calib, *ARGS[:-2], "--runs", "1",
                    "--thread-counts", "1", "--save-rectified", os.path.join(tmp, "r")],
                   check=True, capture_output=True)
    q = json.load(open(os.path.join(tmp, "r", "rectification.json")))["q"]
    coords, (K1, D1, R1, P1) = rectmap.rectified_coords(calib, q[2][3], -q[0][3], -q[1][3])
    mx, my = coords[..., 0], coords[..., 1]
    # Depth along the raw left camera's axis: X_raw = R1^T X_rect.
    f, cx, cy = q[2][3], -q[0][3], -q[1][3]
    H, W = mx.shape
    vv, uu = np.mgrid[0:H, 0:W].astype(np.float64)
    axis = R1.T @ np.stack([(uu - cx) / f, (vv - cy) / f, np.ones_like(uu)]).reshape(3, -1)
    zfac = axis[2].reshape(H, W).astype(np.float32)

    def one(name):
        out = os.path.join(tmp, name + ".pfm")
        subprocess.run([B, "stereo", "--left", os.path.join(d, "images", name), "--right",
                        os.path.join(d, "right", name), "--calib", calib, *ARGS, "--out", out],
                       check=True, capture_output=True)
        disp = read_pfm(out)
        os.remove(out)
        z = q[2][3] / (q[3][2] * disp + q[3][3])
        z = z * zfac
        z[~np.isfinite(disp)] = 0
        zr = cv2.remap(z.astype(np.float32), mx, my, cv2.INTER_NEAREST, borderValue=0)
        cv2.imwrite(os.path.join(d, "depth", name), np.clip(np.round(zr * 20), 0, 65535).astype(np.uint16))

    with ThreadPoolExecutor(2) as ex:
        list(ex.map(one, names))


if __name__ == "__main__":
    main(sys.argv[1])
