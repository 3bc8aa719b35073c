"""Compare pickcell's stereo matcher with OpenCV StereoSGBM on one pair.

In one run, on the same rectified pair, region of interest and disparity
band, this times OpenCV StereoSGBM (MODE_SGBM and MODE_SGBM_3WAY, one
thread) and `pickcell bench stereo` (timed inside the binary, 1 and 2
threads, with both four-path variants), then scores every disparity map against the ground truth:
bad-pixel rates (> 1 px and > 2 px, a missing pixel counts as bad) over
the valid ground truth inside the ROI, and density (valid share of the
ROI). pickcell's PFM output is read back with numpy.

The default pair is Middlebury Motorcycle as shipped in scikit-image
(741 x 500, a quarter of the original size; ground truth in
skimage/data/motorcycle_disp.npz).

Usage:
  cargo build --release --workspace --bins
  $PYTHON bench/compare_stereo.py [--pickcell target/release/pickcell] [--runs 10]
Requirements: bench/requirements.txt.
"""
import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

import cv2
import numpy as np


def read_pfm(path):
    """A one-channel PFM as a top-to-bottom float32 array."""
    with open(path, "rb") as f:
        if f.readline().strip() != b"Pf":
            raise ValueError(f"{path}: not a one-channel PFM")
        width, height = map(int, f.readline().split())
        scale = float(f.readline())
        data = np.fromfile(f, dtype="<f4" if scale < 0 else ">f4", count=width * height)
    return np.flipud(data.reshape(height, width))


def motorcycle():
    from skimage import data

    left, right, disp = data.stereo_motorcycle()
    grey = lambda im: cv2.cvtColor(im, cv2.COLOR_RGB2GRAY)
    return grey(left), grey(right), disp.astype(np.float32)


def score(disp, gt, roi):
    """bad>1, bad>2 over valid ground truth in the ROI; density over the ROI."""
    x0, y0, x1, y1 = roi
    d, g = disp[y0:y1, x0:x1], gt[y0:y1, x0:x1]
    valid_gt = np.isfinite(g) & (g > 0)
    have = np.isfinite(d)
    err = np.where(have, np.abs(d - np.where(valid_gt, g, 0)), np.inf)[valid_gt]
    return {
        "bad1": float(np.mean(err > 1.0)),
        "bad2": float(np.mean(err > 2.0)),
        "density": float(np.mean(have)),
    }


def time_runs(fn, runs):
    """Output, best and median wall ms, median process CPU ms."""
    fn()
    ms, cpu = [], []
    for _ in range(runs):
        t, c = time.perf_counter(), time.process_time()
        out = fn()
        ms.append((time.perf_counter() - t) * 1e3)
        cpu.append((time.process_time() - c) * 1e3)
    ms.sort()
    cpu.sort()
    return out, ms[0], ms[len(ms) // 2], cpu[len(cpu) // 2]


def opencv(left, right, band, mode, runs):
    dmin, dmax = band
    block = 5
    sgbm = cv2.StereoSGBM_create(
        minDisparity=dmin, numDisparities=dmax - dmin, blockSize=block,
        P1=8 * block * block, P2=32 * block * block, disp12MaxDiff=1,
        preFilterCap=63, uniquenessRatio=10, speckleWindowSize=100,
        speckleRange=2, mode=mode)
    raw, best, median, cpu = time_runs(lambda: sgbm.compute(left, right), runs)
    disp = raw.astype(np.float32) / 16.0
    disp[raw < dmin * 16] = np.inf
    return disp, best, median, cpu


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--pickcell", default="target/release/pickcell")
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--dmin", type=int, default=4)
    ap.add_argument("--dmax", type=int, default=68)
    ap.add_argument("--json", help="also write the results here")
    args = ap.parse_args()
    cv2.setNumThreads(1)

    left, right, gt = motorcycle()
    h, w = left.shape
    band = (args.dmin, args.dmax)
    # Both matchers only answer where the whole band fits the right image.
    roi = (args.dmax - 1, 0, w, h)
    results = []
    with tempfile.TemporaryDirectory() as tmp:
        lp, rp, out = (os.path.join(tmp, n) for n in ("left.png", "right.png", "ours.pfm"))
        cv2.imwrite(lp, left)
        cv2.imwrite(rp, right)
        # "four": left, right, above, below (two passes, the default);
        # "four-down": left, right, above, above-left (one pass).
        for paths in ("four", "four-down"):
            cmd = [args.pickcell, "bench", "stereo", "--left", lp, "--right", rp,
                   "--dmin", str(band[0]), "--dmax", str(band[1]),
                   "--roi", ",".join(map(str, roi)), "--thread-counts", "1,2",
                   "--paths", paths, "--runs", str(args.runs), "--out", out]
            report = json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout)
            s = score(read_pfm(out), gt, roi)
            for t in report["timings"]:
                results.append({"method": f"pickcell census+SGM {paths} ({report['backend']})",
                                "paths": paths, "threads": t["threads"], "best_ms": t["best_ms"],
                                "median_ms": t["median_ms"],
                                "cpu_ms": t.get("cpu_median_ms", float("nan")), **s})
    for name, mode in (("OpenCV SGBM", cv2.STEREO_SGBM_MODE_SGBM), ("OpenCV SGBM_3WAY", cv2.STEREO_SGBM_MODE_SGBM_3WAY)):
        disp, best, median, cpu = opencv(left, right, band, mode, args.runs)
        results.append({"method": name, "threads": 1, "best_ms": best, "median_ms": median, "cpu_ms": cpu,
                        **score(disp, gt, roi)})

    print(f"Middlebury Motorcycle (scikit-image, {w}x{h}), band [{band[0]}, {band[1]}), "
          f"ROI x {roi[0]}..{roi[2]}, y {roi[1]}..{roi[3]}, best/median of {args.runs} runs")
    print("| method | threads | best ms | median ms | CPU median ms | bad>1px | bad>2px | density |")
    print("|---|---|---|---|---|---|---|---|")
    for r in results:
        print(f"| {r['method']} | {r['threads']} | {r['best_ms']:.1f} | {r['median_ms']:.1f} | {r['cpu_ms']:.1f} | "
              f"{100 * r['bad1']:.1f} % | {100 * r['bad2']:.1f} % | {100 * r['density']:.1f} % |")
    three_way = next(r for r in results if r["method"] == "OpenCV SGBM_3WAY")
    for ours1 in (r for r in results if r["method"].startswith("pickcell") and r["threads"] == 1):
        print(f"speed-up of {ours1['paths']} over SGBM_3WAY, one thread each: "
              f"{three_way['median_ms'] / ours1['median_ms']:.2f}x (median wall), "
              f"{three_way['cpu_ms'] / ours1['cpu_ms']:.2f}x (median CPU time, steadier under load); "
              f"bad>2px {100 * ours1['bad2']:.2f} % vs {100 * three_way['bad2']:.2f} %")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"pair": "motorcycle", "band": band, "roi": roi, "results": results}, f, indent=1)


if __name__ == "__main__":
    sys.exit(main())
