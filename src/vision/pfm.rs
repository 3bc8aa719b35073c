//! PFM disparity files, Middlebury convention: header `Pf` (one channel),
//! `width height`, scale `-1.0` (negative: little-endian floats), then the
//! rows bottom to top; `+inf` marks an unknown disparity.

use std::io::Write;
use std::path::Path;

use crate::vision::fuse::INVALID_DISPARITY;

#[derive(Debug, thiserror::Error)]
pub enum PfmError {
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: {message}")]
    Format { path: String, message: String },
}

/// A one-channel float image, rows top to bottom in memory.
#[derive(Clone, Debug, PartialEq)]
pub struct Pfm {
    pub width: usize,
    pub height: usize,
    pub data: Vec<f32>,
}

impl Pfm {
    /// Disparities in 1/16 px to pixels, `+inf` where invalid.
    pub fn from_disparity16(width: usize, height: usize, disp: &[u16]) -> Pfm {
        let data = disp
            .iter()
            .map(|&d| {
                if d == INVALID_DISPARITY {
                    f32::INFINITY
                } else {
                    f32::from(d) / 16.0
                }
            })
            .collect();
        Pfm {
            width,
            height,
            data,
        }
    }

    pub fn to_bytes(&self) -> Vec<u8> {
        let mut bytes = format!("Pf\n{} {}\n-1.0\n", self.width, self.height).into_bytes();
        bytes.reserve(self.data.len() * 4);
        for row in self.data.chunks(self.width.max(1)).rev() {
            for v in row {
                bytes.extend_from_slice(&v.to_le_bytes());
            }
        }
        bytes
    }

    pub fn save(&self, path: &Path) -> Result<(), PfmError> {
        let io = |source| PfmError::Io {
            path: path.display().to_string(),
            source,
        };
        let mut file = std::fs::File::create(path).map_err(io)?;
        file.write_all(&self.to_bytes()).map_err(io)
    }

    /// Parse a one-channel PFM of either byte order; `path` names errors.
    pub fn from_bytes(bytes: &[u8], path: &str) -> Result<Pfm, PfmError> {
        let bad = |message: String| PfmError::Format {
            path: path.to_string(),
            message,
        };
        // Three whitespace-separated header lines: magic, size, scale.
        let mut pos = 0;
        let mut token = |what: &str| -> Result<String, PfmError> {
            while pos < bytes.len() && bytes[pos].is_ascii_whitespace() {
                pos += 1;
            }
            let start = pos;
            while pos < bytes.len() && !bytes[pos].is_ascii_whitespace() {
                pos += 1;
            }
            if start == pos {
                return Err(bad(format!("header ends before the {what} (byte {start})")));
            }
            Ok(String::from_utf8_lossy(&bytes[start..pos]).into_owned())
        };
        let magic = token("magic")?;
        if magic != "Pf" {
            return Err(bad(format!(
                "magic is {magic:?}, expected \"Pf\" (one-channel PFM)"
            )));
        }
        let number = |text: String, what: &str| -> Result<usize, PfmError> {
            text.parse()
                .map_err(|_| bad(format!("{what} {text:?} is not a positive integer")))
        };
        let width = number(token("width")?, "width")?;
        let height = number(token("height")?, "height")?;
        let scale_text = token("scale")?;
        let scale: f32 = scale_text
            .parse()
            .map_err(|_| bad(format!("scale {scale_text:?} is not a number")))?;
        // Exactly one whitespace byte separates the header from the data.
        let data_start = pos + 1;
        let expected = width * height * 4;
        if bytes.len() < data_start + expected {
            return Err(bad(format!(
                "{width}x{height} needs {expected} data bytes after byte {data_start}, file has {}",
                bytes.len().saturating_sub(data_start)
            )));
        }
        let raw = &bytes[data_start..data_start + expected];
        let value = |chunk: &[u8]| {
            let b = [chunk[0], chunk[1], chunk[2], chunk[3]];
            if scale < 0.0 {
                f32::from_le_bytes(b)
            } else {
                f32::from_be_bytes(b)
            }
        };
        let mut data = vec![0.0; width * height];
        for (r, row) in raw.chunks(width * 4).enumerate() {
            let y = height - 1 - r;
            for (x, chunk) in row.chunks(4).enumerate() {
                data[y * width + x] = value(chunk);
            }
        }
        Ok(Pfm {
            width,
            height,
            data,
        })
    }

    pub fn load(path: &Path) -> Result<Pfm, PfmError> {
        let shown = path.display().to_string();
        let bytes = std::fs::read(path).map_err(|source| PfmError::Io {
            path: shown.clone(),
            source,
        })?;
        Self::from_bytes(&bytes, &shown)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_keeps_values_and_the_bottom_up_order() {
        let disp = [16, 40, INVALID_DISPARITY, 8, 0, 1600];
        let pfm = Pfm::from_disparity16(3, 2, &disp);
        let bytes = pfm.to_bytes();
        assert!(bytes.starts_with(b"Pf\n3 2\n-1.0\n"));
        // The first stored row is the bottom image row.
        assert_eq!(&bytes[12..16], &0.5f32.to_le_bytes());
        let back = Pfm::from_bytes(&bytes, "mem").unwrap();
        assert_eq!(back, pfm);
        assert_eq!(back.data[1], 2.5);
        assert!(back.data[2].is_infinite());
    }

    #[test]
    fn a_truncated_file_is_explained() {
        let err = Pfm::from_bytes(b"Pf\n4 4\n-1.0\n\0\0", "d.pfm")
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("d.pfm") && err.contains("64 data bytes"),
            "{err}"
        );
    }
}
