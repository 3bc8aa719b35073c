//! A minimal PFM writer (Middlebury convention: `Pf`, `width height`, scale
//! `-1.0` for little-endian floats, rows bottom to top, `+inf` = unknown),
//! the same format the controller reads, kept here because the twin does not
//! depend on the controller crate.

/// The PFM file of a one-channel image stored top row first.
pub fn encode(width: usize, height: usize, data: &[f32]) -> Vec<u8> {
    assert_eq!(
        data.len(),
        width * height,
        "PFM data must be width x height"
    );
    let mut bytes = format!("Pf\n{width} {height}\n-1.0\n").into_bytes();
    bytes.reserve(data.len() * 4);
    for row in data.chunks(width.max(1)).rev() {
        for v in row {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
    }
    bytes
}

#[cfg(test)]
mod tests {
    #[test]
    fn rows_are_written_bottom_to_top() {
        let bytes = super::encode(2, 2, &[1.0, 2.0, 3.0, f32::INFINITY]);
        let header = b"Pf\n2 2\n-1.0\n";
        assert_eq!(&bytes[..header.len()], header);
        let floats: Vec<f32> = bytes[header.len()..]
            .chunks(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        assert_eq!(floats, vec![3.0, f32::INFINITY, 1.0, 2.0]);
    }
}
