#!/usr/bin/env python3
"""Write the calibration import fixtures used by calib/tests/import.rs.

Run from the repository root:

    $PYTHON tools/calib_fixtures.py   # PYTHON defaults to python3; needs
                                      # numpy and opencv-python-headless

One synthetic rig (known K, D, R, T) is written in three forms into
calib/tests/fixtures/:
  opencv_stereo.yml   cv2.FileStorage with K1 D1 K2 D2 R T, image_width and
                      image_height (the stereo_calib sample's names)
  opencv_m1m2.yml     cv2.FileStorage with M1 D1 M2 D2 R T and imageSize,
                      D as 1x4 (the older samples' names), and the
                      "%YAML:1.0" directive that OpenCV before 5 writes
  ros_left.yaml,      ROS camera_info YAML (camera_calibration's format),
  ros_right.yaml      rectified by cv2.stereoRectify, so that the importer
                      must recover R and T from R1, R2 and P2
  rig.txt             the true values, for the reader
"""
import pathlib

import cv2
import numpy as np

OUT = pathlib.Path("calib/tests/fixtures")
SIZE = (1280, 1024)
K1 = np.array([[2500.0, 0, 639.5], [0, 2501.0, 511.5], [0, 0, 1]])
K2 = np.array([[2504.0, 0, 642.0], [0, 2503.5, 509.0], [0, 0, 1]])
D1 = np.array([[-0.08, 0.12, 0.0005, -0.0003, 0.0]])
D2 = np.array([[-0.075, 0.11, 0.0003, -0.0002, 0.0]])
R, _ = cv2.Rodrigues(np.array([0.01, -0.12, 0.02]))
T = np.array([[-158.0, 2.5, 41.0]])


def write_opencv(path, names, size_as_pair, d_cols):
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    if size_as_pair:
        fs.write("imageSize", np.array(SIZE, dtype=np.int32).reshape(1, 2))
    else:
        fs.write("image_width", SIZE[0])
        fs.write("image_height", SIZE[1])
    fs.write(names[0], K1)
    fs.write("D1", D1[:, :d_cols])
    fs.write(names[1], K2)
    fs.write("D2", D2[:, :d_cols])
    fs.write("R", R)
    fs.write("T", T.reshape(3, 1))
    fs.release()
    if size_as_pair:
        lines = path.read_text().splitlines(keepends=True)
        path.write_text("%YAML:1.0\n" + "".join(lines[1:]))


def matrix(name, m):
    rows, cols = m.shape
    data = ", ".join(repr(float(v)) for v in m.ravel())
    return f"{name}:\n  rows: {rows}\n  cols: {cols}\n  data: [{data}]\n"


def write_ros(path, name, k, d, rect, proj):
    text = (
        f"image_width: {SIZE[0]}\nimage_height: {SIZE[1]}\ncamera_name: {name}\n"
        + matrix("camera_matrix", k)
        + "distortion_model: plumb_bob\n"
        + matrix("distortion_coefficients", d)
        + matrix("rectification_matrix", rect)
        + matrix("projection_matrix", proj)
    )
    path.write_text(text)


def main():
    OUT.mkdir(parents=True, exist_ok=True)
    write_opencv(OUT / "opencv_stereo.yml", ("K1", "K2"), False, 5)
    write_opencv(OUT / "opencv_m1m2.yml", ("M1", "M2"), True, 4)
    r1, r2, p1, p2, _, _, _ = cv2.stereoRectify(
        K1, D1, K2, D2, SIZE, R, T.reshape(3, 1), alpha=0
    )
    write_ros(OUT / "ros_left.yaml", "left", K1, D1, r1, p1)
    write_ros(OUT / "ros_right.yaml", "right", K2, D2, r2, p2)
    (OUT / "rig.txt").write_text(
        f"OpenCV {cv2.__version__}\nR =\n{R!r}\nT = {T!r}\n"
    )


if __name__ == "__main__":
    main()
