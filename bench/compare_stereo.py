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

With --twin DIR (a `pickcell twin render` output: raw pair, calib.toml,
depth.pfm) the pair is the cell's default rig instead: `pickcell bench
stereo --save-rectified` rectifies it, derives band and ROI from --bin and
writes the true disparity of every rectified pixel; OpenCV then matches
the same rectified pair, cropped to the ROI's rows and the columns the band
needs, with the same band (its width rounded down to a multiple of 16, as
OpenCV requires; pickcell is given that band too). Besides the bad-pixel
rates, every method gets its depth error in mm (rectified depth through Q,
against the truth's). pickcell also runs at half resolution, the cell's
default (`--resolution half`: the pair averaged 2 x 2, band and ROI
halved), scored at full size like the rest.

Usage:
  cargo build --release --workspace --bins
  $PYTHON bench/compare_stereo.py [--pickcell target/release/pickcell] [--runs 10]
  target/release/pickcell twin render --scene config/scenes/random-10mm-seed42.toml --out /tmp/twin1
  $PYTHON bench/compare_stereo.py --twin /tmp/twin1 --bin 200,50,120,100,0,20 --runs 5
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


def score(disp, gt, roi, q=None):
    """bad>1, bad>2 over valid ground truth in the ROI; density over the ROI;
    with Q, the depth error (mm) of the pixels both have."""
    x0, y0, x1, y1 = roi
    d, g = disp[y0:y1, x0:x1], gt[y0:y1, x0:x1]
    valid_gt = np.isfinite(g) & (g > 0)
    have = np.isfinite(d)
    err = np.where(have, np.abs(d - np.where(valid_gt, g, 0)), np.inf)[valid_gt]
    result = {
        "bad1": float(np.mean(err > 1.0)),
        "bad2": float(np.mean(err > 2.0)),
        "density": float(np.mean(have)),
    }
    if q is not None:
        both = have & valid_gt
        depth = lambda disp: q[2, 3] / (q[3, 2] * disp + q[3, 3])
        dz = np.abs(depth(d[both]) - depth(g[both]))
        result.update(depth_median_mm=float(np.median(dz)), depth_p90_mm=float(np.percentile(dz, 90)),
                      within_1mm=float(np.mean(dz <= 1.0)))
    return result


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


def opencv(left, right, band, mode, runs, roi, half=False):
    """OpenCV on the ROI's rows and the columns its band needs, placed back
    into a full-size map (+inf outside). With `half`, as pickcell's half
    resolution: the crop averaged 2 x 2 (inside the timed call), the band
    halved (rounded outwards, then widened to a multiple of 16), the
    disparities doubled and each one written to its 2 x 2 pixels."""
    dmin, dmax = band
    x0, y0, x1, y1 = roi
    c0 = max(0, x0 - (dmax - 1))
    if half:
        y1, x1 = y0 + (y1 - y0) // 2 * 2, c0 + (x1 - c0) // 2 * 2
        dmin, dmax = dmin // 2, -(-dmax // 2)
        dmax = dmin + -(-(dmax - dmin) // 16) * 16
    else:
        dmax = dmin + (dmax - dmin) // 16 * 16
    left, right = left[y0:y1, c0:x1], right[y0:y1, c0:x1]
    block = 5
    sgbm = cv2.StereoSGBM_create(
        minDisparity=dmin, numDisparities=dmax - dmin, blockSize=block,
        P1=8 * block * block, P2=32 * block * block, disp12MaxDiff=1,
        preFilterCap=63, uniquenessRatio=10, speckleWindowSize=100,
        speckleRange=2, mode=mode)
    shrink = lambda im: cv2.resize(im, (im.shape[1] // 2, im.shape[0] // 2), interpolation=cv2.INTER_AREA)
    match = (lambda: sgbm.compute(shrink(left), shrink(right))) if half else (lambda: sgbm.compute(left, right))
    raw, best, median, cpu = time_runs(match, runs)
    crop = raw.astype(np.float32) / 16.0
    crop[raw < dmin * 16] = np.inf
    if half:
        crop = 2 * np.repeat(np.repeat(crop, 2, axis=0), 2, axis=1)
    disp = np.full((y1, x1), np.inf, np.float32)
    disp[y0:y1, c0:x1] = crop
    return disp, best, median, cpu


def ours(args, tmp, pair_args, paths, resolution, gt, roi, q):
    """`pickcell bench stereo` on the pair: its timings and its scores."""
    out = os.path.join(tmp, "ours.pfm")
    cmd = [args.pickcell, "bench", "stereo", *pair_args, "--thread-counts", "1,2",
           "--paths", paths, "--resolution", resolution, "--runs", str(args.runs), "--out", out,
           *args.pickcell_args.split()]
    report = json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout)
    s = score(read_pfm(out), gt, roi, q)
    name = f"pickcell census+SGM {paths}" + (", half resolution" if resolution == "half" else "")
    return [{"method": f"{name} ({report['backend']})", "paths": paths, "resolution": resolution,
             "threads": t["threads"], "best_ms": t["best_ms"], "median_ms": t["median_ms"],
             "cpu_ms": t.get("cpu_median_ms", float("nan")), **s} for t in report["timings"]]


def motorcycle_pair(args, tmp):
    left, right, gt = motorcycle()
    h, w = left.shape
    band = (args.dmin, args.dmax)
    # Both matchers only answer where the whole band fits the right image.
    roi = (args.dmax - 1, 0, w, h)
    lp, rp = os.path.join(tmp, "left.png"), os.path.join(tmp, "right.png")
    cv2.imwrite(lp, left)
    cv2.imwrite(rp, right)
    pair_args = ["--left", lp, "--right", rp, "--dmin", str(band[0]), "--dmax", str(band[1]),
                 "--roi", ",".join(map(str, roi))]
    title = f"Middlebury Motorcycle (scikit-image, {w}x{h})"
    return title, left, right, gt, band, roi, None, pair_args, ("full",)


def twin_pair(args, tmp):
    """The twin render, rectified by pickcell with its truth disparity."""
    raw = ["--left", os.path.join(args.twin, "left.png"), "--right", os.path.join(args.twin, "right.png"),
           "--calib", os.path.join(args.twin, "calib.toml"), "--bin", args.bin]
    rect = os.path.join(tmp, "rect")
    subprocess.run([args.pickcell, "bench", "stereo", *raw, "--truth-depth", os.path.join(args.twin, "depth.pfm"),
                    "--thread-counts", "1", "--runs", "1", "--save-rectified", rect],
                   check=True, capture_output=True, text=True)
    with open(os.path.join(rect, "rectification.json")) as f:
        saved = json.load(f)
    dmin, dmax = saved["band"]
    band = (dmin, dmin + (dmax - dmin) // 16 * 16)
    # OpenCV matches only where the whole band lies in the right image; our
    # four- and eight-path kernels also left of that (docs/stereo.md,
    # round 10). Compare both on OpenCV's region.
    roi = (max(saved["roi"][0], band[1] - 1), *saved["roi"][1:])
    left = cv2.imread(os.path.join(rect, "left.png"), cv2.IMREAD_GRAYSCALE)
    right = cv2.imread(os.path.join(rect, "right.png"), cv2.IMREAD_GRAYSCALE)
    gt = read_pfm(os.path.join(rect, "truth-disparity.pfm"))
    pair_args = raw + ["--dmin", str(band[0]), "--dmax", str(band[1]), "--roi", ",".join(map(str, roi))]
    title = f"twin render {args.twin} ({saved['width']}x{saved['height']}, default rig, bin {args.bin})"
    return title, left, right, gt, band, roi, np.array(saved["q"]), pair_args, ("full", "half")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--pickcell", default="target/release/pickcell")
    ap.add_argument("--runs", type=int, default=10)
    ap.add_argument("--dmin", type=int, default=4, help="Motorcycle only")
    ap.add_argument("--dmax", type=int, default=68, help="Motorcycle only")
    ap.add_argument("--twin", help="a `pickcell twin render` folder instead of Motorcycle")
    ap.add_argument("--bin", default="200,50,120,100,0,20",
                    help="with --twin: the working volume band and ROI come from (as `bench stereo --bin`)")
    ap.add_argument("--pickcell-args", default="",
                    help='extra `bench stereo` options for every pickcell run, e.g. "--p1 70 --p2 193"')
    ap.add_argument("--json", help="also write the results here")
    args = ap.parse_args()
    cv2.setNumThreads(1)

    results = []
    with tempfile.TemporaryDirectory() as tmp:
        pair = twin_pair if args.twin else motorcycle_pair
        title, left, right, gt, band, roi, q, pair_args, resolutions = pair(args, tmp)
        # "four": left, right, above, below (two passes, the default);
        # "four-down": left, right, above, above-left (one pass).
        for resolution in resolutions:
            for paths in ("four", "four-down"):
                results += ours(args, tmp, pair_args, paths, resolution, gt, roi, q)
    opencv_runs = [("OpenCV SGBM", cv2.STEREO_SGBM_MODE_SGBM, False),
                   ("OpenCV SGBM_3WAY", cv2.STEREO_SGBM_MODE_SGBM_3WAY, False)]
    if "half" in resolutions:
        opencv_runs.append(("OpenCV SGBM_3WAY, half resolution", cv2.STEREO_SGBM_MODE_SGBM_3WAY, True))
    for name, mode, half in opencv_runs:
        disp, best, median, cpu = opencv(left, right, band, mode, args.runs, roi, half)
        shape = np.full(gt.shape, np.inf, np.float32)
        shape[:disp.shape[0], :disp.shape[1]] = disp
        results.append({"method": name, "threads": 1, "best_ms": best, "median_ms": median, "cpu_ms": cpu,
                        **score(shape, gt, roi, q)})

    print(f"{title}, band [{band[0]}, {band[1]}), "
          f"ROI x {roi[0]}..{roi[2]}, y {roi[1]}..{roi[3]}, best/median of {args.runs} runs")
    depth = q is not None
    print("| method | threads | best ms | median ms | CPU median ms | bad>1px | bad>2px | density |"
          + (" depth error median / p90 mm | within 1 mm |" if depth else ""))
    print("|---|---|---|---|---|---|---|---|" + ("---|---|" if depth else ""))
    for r in results:
        row = (f"| {r['method']} | {r['threads']} | {r['best_ms']:.1f} | {r['median_ms']:.1f} | {r['cpu_ms']:.1f} | "
               f"{100 * r['bad1']:.1f} % | {100 * r['bad2']:.1f} % | {100 * r['density']:.1f} % |")
        if depth:
            row += f" {r['depth_median_mm']:.3f} / {r['depth_p90_mm']:.3f} | {100 * r['within_1mm']:.1f} % |"
        print(row)
    three_way = next(r for r in results if r["method"] == "OpenCV SGBM_3WAY")
    for ours1 in (r for r in results if r["method"].startswith("pickcell") and r["threads"] == 1):
        print(f"speed-up of {ours1['paths']} ({ours1['resolution']} resolution) over SGBM_3WAY, one thread each: "
              f"{three_way['median_ms'] / ours1['median_ms']:.2f}x (median wall), "
              f"{three_way['cpu_ms'] / ours1['cpu_ms']:.2f}x (median CPU time, steadier under load); "
              f"bad>2px {100 * ours1['bad2']:.2f} % vs {100 * three_way['bad2']:.2f} %")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"pair": title, "band": band, "roi": roi, "results": results}, f, indent=1)


if __name__ == "__main__":
    sys.exit(main())
