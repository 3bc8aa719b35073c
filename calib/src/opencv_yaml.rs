//! Import of a stereo calibration written by OpenCV's `cv::FileStorage` as
//! YAML, with the key names of OpenCV's stereo calibration samples:
//! `K1 D1 K2 D2 R T` (or `M1`/`M2`, or `cameraMatrix1`/`distCoeffs1`...),
//! plus the image size as `image_width`/`image_height` or `imageSize`.
//! `T` is taken in mm: the unit of the calibration target's square size.
//!
//! FileStorage output is not plain YAML: OpenCV before 5 writes the
//! directive `%YAML:1.0` (no YAML parser accepts the colon) and every matrix
//! carries the local tag `!!opencv-matrix`. Both are dropped before parsing.

use std::path::Path;

use nalgebra::Matrix3;
use serde_yaml_ng::{Mapping, Value};

use crate::{CalibError, Camera, Distortion, Intrinsics, StereoCameras, Transform};

/// A parsed YAML document and the file it came from, for error messages.
pub(crate) struct Doc {
    path: String,
    root: Mapping,
}

impl Doc {
    pub(crate) fn parse(text: &str, path: &str) -> Result<Doc, CalibError> {
        let root: Value = serde_yaml_ng::from_str(text).map_err(|e| CalibError::Parse {
            path: path.to_string(),
            message: e.to_string(),
        })?;
        match root {
            Value::Mapping(root) => Ok(Doc {
                path: path.to_string(),
                root,
            }),
            _ => Err(CalibError::Parse {
                path: path.to_string(),
                message: "the document is not a mapping of keys".into(),
            }),
        }
    }

    pub(crate) fn invalid(&self, key: &str, message: impl Into<String>) -> CalibError {
        CalibError::Invalid {
            path: self.path.clone(),
            key: key.to_string(),
            message: message.into(),
        }
    }

    /// The first of `keys` that is present, with its value.
    pub(crate) fn first_of<'a>(
        &'a self,
        keys: &[&'a str],
    ) -> Result<(&'a str, &'a Value), CalibError> {
        keys.iter()
            .find_map(|&k| self.root.get(k).map(|v| (k, v)))
            .ok_or_else(|| self.invalid(&keys.join(" | "), "missing"))
    }

    pub(crate) fn uint(&self, key: &str) -> Result<u32, CalibError> {
        let (key, value) = self.first_of(&[key])?;
        value
            .as_u64()
            .and_then(|v| u32::try_from(v).ok())
            .filter(|&v| v > 0)
            .ok_or_else(|| self.invalid(key, "must be a positive integer"))
    }

    /// A `{rows, cols, data}` matrix, row-major; the first present of `keys`.
    /// Returns the key found, the shape and the values.
    pub(crate) fn matrix<'a>(
        &'a self,
        keys: &[&'a str],
    ) -> Result<(&'a str, usize, usize, Vec<f64>), CalibError> {
        let (key, value) = self.first_of(keys)?;
        let field = |name: &str| {
            value
                .get(name)
                .ok_or_else(|| self.invalid(key, format!("matrix without `{name}`")))
        };
        let dim = |name: &str| {
            field(name)?
                .as_u64()
                .map(|v| v as usize)
                .ok_or_else(|| self.invalid(key, format!("`{name}` is not an integer")))
        };
        let (rows, cols) = (dim("rows")?, dim("cols")?);
        let data = field("data")?
            .as_sequence()
            .ok_or_else(|| self.invalid(key, "`data` is not a list"))?
            .iter()
            .map(|v| v.as_f64())
            .collect::<Option<Vec<f64>>>()
            .ok_or_else(|| self.invalid(key, "`data` holds a non-number"))?;
        if data.len() != rows * cols {
            return Err(self.invalid(
                key,
                format!("{rows}x{cols} matrix with {} values", data.len()),
            ));
        }
        Ok((key, rows, cols, data))
    }

    /// A 3x3 matrix.
    pub(crate) fn matrix3(&self, keys: &[&str]) -> Result<Matrix3<f64>, CalibError> {
        let (key, rows, cols, data) = self.matrix(keys)?;
        if (rows, cols) != (3, 3) {
            return Err(self.invalid(key, format!("expected 3x3, found {rows}x{cols}")));
        }
        Ok(Matrix3::from_row_slice(&data))
    }

    /// A camera matrix: fx, fy, cx, cy with no skew.
    pub(crate) fn intrinsics(&self, keys: &[&str]) -> Result<Intrinsics, CalibError> {
        let k = self.matrix3(keys)?;
        let key = self.first_of(keys)?.0;
        let (fx, fy) = (k[(0, 0)], k[(1, 1)]);
        if !(fx > 0.0 && fy > 0.0) {
            return Err(self.invalid(key, "focal lengths must be positive"));
        }
        if k[(0, 1)] != 0.0 || k[(1, 0)] != 0.0 || k[(2, 0)] != 0.0 || k[(2, 1)] != 0.0 {
            return Err(self.invalid(key, "skewed camera matrices are not supported"));
        }
        if k[(2, 2)] != 1.0 {
            return Err(self.invalid(key, "the last row must be [0, 0, 1]"));
        }
        Ok(Intrinsics {
            fx,
            fy,
            cx: k[(0, 2)],
            cy: k[(1, 2)],
        })
    }

    /// OpenCV distortion coefficients `(k1, k2, p1, p2[, k3[, k4, ...]])`.
    /// The rational and thin-prism terms beyond k3 must be zero: the rig's
    /// model does not have them, and dropping them would skew every ray.
    pub(crate) fn distortion(&self, keys: &[&str]) -> Result<Distortion, CalibError> {
        let (key, rows, cols, d) = self.matrix(keys)?;
        if rows != 1 && cols != 1 || d.len() < 4 {
            return Err(self.invalid(
                key,
                format!("expected a vector of 4, 5 or more coefficients, found {rows}x{cols}"),
            ));
        }
        if d.iter().skip(5).any(|&c| c != 0.0) {
            return Err(self.invalid(
                key,
                "coefficients beyond k3 (rational or thin-prism model) are not supported",
            ));
        }
        Ok(Distortion {
            k1: d[0],
            k2: d[1],
            p1: d[2],
            p2: d[3],
            k3: d.get(4).copied().unwrap_or(0.0),
        })
    }
}

/// Read an OpenCV FileStorage stereo calibration; `path` is only used in
/// error messages.
pub fn from_opencv_yaml_str(text: &str, path: &str) -> Result<StereoCameras, CalibError> {
    let doc = Doc::parse(&plain_yaml(text), path)?;
    let (width, height) = image_size(&doc)?;
    let camera = |n: &str| -> Result<Camera, CalibError> {
        Ok(Camera {
            width,
            height,
            intrinsics: doc.intrinsics(&[
                &format!("K{n}"),
                &format!("M{n}"),
                &format!("cameraMatrix{n}"),
            ])?,
            distortion: doc.distortion(&[&format!("D{n}"), &format!("distCoeffs{n}")])?,
        })
    };
    let (left, right) = (camera("1")?, camera("2")?);
    let rotation = doc.matrix3(&["R"])?;
    let (key, rows, cols, t) = doc.matrix(&["T"])?;
    if rows * cols != 3 || (rows != 1 && cols != 1) {
        return Err(doc.invalid(key, format!("expected a 3-vector, found {rows}x{cols}")));
    }
    let stereo = Transform {
        rotation: [
            [rotation[(0, 0)], rotation[(0, 1)], rotation[(0, 2)]],
            [rotation[(1, 0)], rotation[(1, 1)], rotation[(1, 2)]],
            [rotation[(2, 0)], rotation[(2, 1)], rotation[(2, 2)]],
        ],
        translation_mm: [t[0], t[1], t[2]],
    };
    Ok(StereoCameras {
        left,
        right,
        right_from_left: stereo.isometry().map_err(|m| doc.invalid("R", m))?,
    })
}

/// Read an OpenCV FileStorage stereo calibration file.
pub fn load(path: &Path) -> Result<StereoCameras, CalibError> {
    let (text, shown) = crate::read(path)?;
    from_opencv_yaml_str(&text, &shown)
}

/// FileStorage YAML made plain YAML: without the `%YAML` directive line and
/// without the `!!opencv-matrix` tags (the mappings under them stay).
fn plain_yaml(text: &str) -> String {
    let body = match text.strip_prefix("%YAML") {
        Some(rest) => rest.split_once('\n').map_or("", |(_, body)| body),
        None => text,
    };
    body.replace("!!opencv-matrix", "")
}

fn image_size(doc: &Doc) -> Result<(u32, u32), CalibError> {
    if doc.first_of(&["image_width", "imageSize"])?.0 == "image_width" {
        return Ok((doc.uint("image_width")?, doc.uint("image_height")?));
    }
    let (key, _, _, size) = doc.matrix(&["imageSize"])?;
    match size[..] {
        [w, h] if w >= 1.0 && h >= 1.0 && w.fract() == 0.0 && h.fract() == 0.0 => {
            Ok((w as u32, h as u32))
        }
        _ => Err(doc.invalid(key, "expected [width, height] in pixels")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_directive_and_tags_are_dropped() {
        let text = "%YAML:1.0\n---\nR: !!opencv-matrix\n   rows: 1\n";
        assert_eq!(plain_yaml(text), "---\nR: \n   rows: 1\n");
    }

    #[test]
    fn a_missing_key_is_named() {
        let text = "%YAML:1.0\nimage_width: 10\nimage_height: 10\n";
        let err = from_opencv_yaml_str(text, "s.yml").unwrap_err().to_string();
        assert_eq!(err, "s.yml: K1 | M1 | cameraMatrix1: missing");
    }

    #[test]
    fn a_short_matrix_is_named() {
        let text = "image_width: 10\nimage_height: 10\n\
                    K1: !!opencv-matrix\n  rows: 3\n  cols: 3\n  dt: d\n  data: [1, 0, 5]\n";
        let err = from_opencv_yaml_str(text, "s.yml").unwrap_err().to_string();
        assert_eq!(err, "s.yml: K1: 3x3 matrix with 3 values");
    }
}
