//! Procedural textures: value noise on a hashed lattice, so that every
//! pixel of every frame can be shaded independently and the same inputs
//! give the same image.

/// A well-mixed 32-bit hash of three integers (a variant of the lowbias32
/// integer hash).
pub fn hash3(a: u32, b: u32, c: u32) -> u32 {
    let mut h =
        a.wrapping_mul(0x9e37_79b1) ^ b.wrapping_mul(0x85eb_ca77) ^ c.wrapping_mul(0xc2b2_ae3d);
    h ^= h >> 16;
    h = h.wrapping_mul(0x7feb_352d);
    h ^= h >> 15;
    h = h.wrapping_mul(0x846c_a68b);
    h ^ (h >> 16)
}

/// Uniform in [0, 1).
pub fn unit(h: u32) -> f32 {
    (h >> 8) as f32 * (1.0 / 16_777_216.0)
}

const SIDE: usize = 256;

/// Random values on a 256 x 256 lattice that repeats: looking them up is
/// several times faster than hashing every lattice point per pixel, and the
/// repeat (256 features) is far larger than any texture's visible extent.
pub struct Lattice {
    values: Vec<f32>,
}

impl Lattice {
    pub fn new(seed: u32) -> Self {
        let values = (0..SIDE * SIDE)
            .map(|i| unit(hash3((i % SIDE) as u32, (i / SIDE) as u32, seed)))
            .collect();
        Lattice { values }
    }

    /// Smooth value noise in [0, 1) with unit feature size.
    pub fn noise(&self, x: f32, y: f32) -> f32 {
        // Truncation towards zero, corrected for negatives: floor without libm.
        let (ix, iy) = (x as i32 - i32::from(x < 0.0), y as i32 - i32::from(y < 0.0));
        let (tx, ty) = (x - ix as f32, y - iy as f32);
        let (sx, sy) = (tx * tx * (3.0 - 2.0 * tx), ty * ty * (3.0 - 2.0 * ty));
        let (x0, y0) = (ix as usize & (SIDE - 1), iy as usize & (SIDE - 1));
        let (x1, y1) = ((x0 + 1) & (SIDE - 1), (y0 + 1) & (SIDE - 1));
        let v = |x: usize, y: usize| self.values[y * SIDE + x];
        let top = v(x0, y0) + (v(x1, y0) - v(x0, y0)) * sx;
        let bottom = v(x0, y1) + (v(x1, y1) - v(x0, y1)) * sx;
        top + (bottom - top) * sy
    }

    /// Two octaves of value noise, centred on 0, roughly in [-0.5, 0.5].
    pub fn mottle(&self, x: f32, y: f32) -> f32 {
        0.67 * self.noise(x, y) + 0.33 * self.noise(2.03 * x + 71.3, 2.03 * y + 17.9) - 0.5
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_is_bounded_and_continuous() {
        let lattice = Lattice::new(1);
        let mut prev = lattice.noise(-5.0, 0.3);
        for i in 1..1000 {
            let v = lattice.noise(-5.0 + i as f32 * 0.01, 0.3);
            assert!((0.0..1.0).contains(&v));
            assert!((v - prev).abs() < 0.05, "{v} after {prev}");
            prev = v;
        }
    }
}
