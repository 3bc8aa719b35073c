#!/usr/bin/env python3
"""Write the OpenCV cornerHarris parity fixture used by src/vision/corners.rs.

Run from the repository root:

    $PYTHON tools/harris_fixture.py   # PYTHON defaults to python3; needs
                                      # numpy and opencv-python-headless

It writes into tests/fixtures/harris/:
  square_48x40.png     8-bit grey image: an anti-aliased rotated square on a
                       gentle gradient, touching the border so that the
                       border handling (BORDER_REFLECT_101) is exercised
  harris_b4_k3.f32     cv2.cornerHarris(img, blockSize=4, ksize=3, k=0.04)
  harris_b3_k5.f32     cv2.cornerHarris(img, blockSize=3, ksize=5, k=0.06)
The .f32 files are the float32 responses, row-major, little-endian, no header
(48 x 40 values). The image is deterministic, so rerunning gives the same
files (up to the OpenCV version, recorded in README.txt there).
"""
import pathlib

import cv2
import numpy as np

W, H = 48, 40
OUT = pathlib.Path("tests/fixtures/harris")


def make_image():
    yy, xx = np.mgrid[0:H, 0:W]
    img = 40.0 + 0.8 * xx + 0.5 * yy  # gradient background
    canvas = np.zeros((H * 8, W * 8), np.uint8)
    centre = (22.0 * 8, 19.0 * 8)
    box = cv2.boxPoints((centre, (20.0 * 8, 20.0 * 8), 27.0))
    cv2.fillConvexPoly(canvas, np.round(box).astype(np.int32), 255)
    # A second, clipped square in the corner: corners at the image border.
    box2 = cv2.boxPoints(((44.0 * 8, 2.0 * 8), (10.0 * 8, 10.0 * 8), 60.0))
    cv2.fillConvexPoly(canvas, np.round(box2).astype(np.int32), 255)
    cover = cv2.resize(canvas.astype(np.float32) / 255.0, (W, H), interpolation=cv2.INTER_AREA)
    img = img * (1.0 - cover) + 210.0 * cover
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


def main():
    OUT.mkdir(parents=True, exist_ok=True)
    img = make_image()
    cv2.imwrite(str(OUT / "square_48x40.png"), img)
    for name, block, ksize, k in (("harris_b4_k3.f32", 4, 3, 0.04), ("harris_b3_k5.f32", 3, 5, 0.06)):
        resp = cv2.cornerHarris(img, block, ksize, k)
        resp.astype("<f4").tofile(OUT / name)
    (OUT / "README.txt").write_text(
        "OpenCV cornerHarris parity fixture; made by tools/harris_fixture.py "
        f"with OpenCV {cv2.__version__}, numpy {np.__version__}.\n"
    )


if __name__ == "__main__":
    main()
