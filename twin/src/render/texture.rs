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
    /// A fixed size, so that masked indices need no bounds checks.
    values: Box<[f32; SIDE * SIDE]>,
}

impl Lattice {
    pub fn new(seed: u32) -> Self {
        let mut values = Box::new([0.0; SIDE * SIDE]);
        for (i, v) in values.iter_mut().enumerate() {
            *v = unit(hash3((i % SIDE) as u32, (i / SIDE) as u32, seed));
        }
        Lattice { values }
    }

    /// Smooth value noise in [0, 1) with unit feature size.
    pub fn noise(&self, x: f32, y: f32) -> f32 {
        let (ix, iy) = (lattice_cell(x), lattice_cell(y));
        let (tx, ty) = (x - ix as f32, y - iy as f32);
        let (sx, sy) = (tx * tx * (3.0 - 2.0 * tx), ty * ty * (3.0 - 2.0 * ty));
        let (x0, y0) = (ix as usize & (SIDE - 1), iy as usize & (SIDE - 1));
        let (x1, y1) = ((x0 + 1) & (SIDE - 1), (y0 + 1) & (SIDE - 1));
        let v = |x: usize, y: usize| self.values[(y * SIDE + x) & (SIDE * SIDE - 1)];
        let top = v(x0, y0) + (v(x1, y0) - v(x0, y0)) * sx;
        let bottom = v(x0, y1) + (v(x1, y1) - v(x0, y1)) * sx;
        top + (bottom - top) * sy
    }

    /// Two octaves of value noise, centred on 0, roughly in [-0.5, 0.5].
    pub fn mottle(&self, x: f32, y: f32) -> f32 {
        0.67 * self.noise(x, y) + 0.33 * self.noise(2.03 * x + 71.3, 2.03 * y + 17.9) - 0.5
    }

    /// [`Lattice::noise`] at [`LANES`] points: the same arithmetic lane by
    /// lane (so the same values), laid out for the compiler to vectorise.
    pub fn noise_lanes(&self, x: &Lanes, y: &Lanes) -> Lanes {
        let (ix, iy) = (x.map(lattice_cell), y.map(lattice_cell));
        let smooth = |v: &Lanes, i: &[i32; LANES]| -> Lanes {
            std::array::from_fn(|k| {
                let t = v[k] - i[k] as f32;
                t * t * (3.0 - 2.0 * t)
            })
        };
        let (sx, sy) = (smooth(x, &ix), smooth(y, &iy));
        let mut out = [0.0; LANES];
        for k in 0..LANES {
            let (x0, y0) = (ix[k] as usize & (SIDE - 1), iy[k] as usize & (SIDE - 1));
            let (x1, y1) = ((x0 + 1) & (SIDE - 1), (y0 + 1) & (SIDE - 1));
            let v = |x: usize, y: usize| self.values[(y * SIDE + x) & (SIDE * SIDE - 1)];
            let top = v(x0, y0) + (v(x1, y0) - v(x0, y0)) * sx[k];
            let bottom = v(x0, y1) + (v(x1, y1) - v(x0, y1)) * sx[k];
            out[k] = top + (bottom - top) * sy[k];
        }
        out
    }

    /// [`Lattice::mottle`] at [`LANES`] points.
    pub fn mottle_lanes(&self, x: &Lanes, y: &Lanes) -> Lanes {
        let a = self.noise_lanes(x, y);
        let b = self.noise_lanes(&x.map(|x| 2.03 * x + 71.3), &y.map(|y| 2.03 * y + 17.9));
        std::array::from_fn(|k| 0.67 * a[k] + 0.33 * b[k] - 0.5)
    }
}

/// The lattice cell of a coordinate: truncation towards zero, corrected for
/// negatives (floor without libm). The clamp to +-2^30 changes nothing for
/// the coordinates a view can show (mm, well below 10^6); it lets the
/// conversion skip the checks of a saturating `as`, so that it vectorises.
fn lattice_cell(v: f32) -> i32 {
    const LIMIT: f32 = (1u32 << 30) as f32;
    // `max` and `min` return the non-NaN operand, so v is finite from here
    // (`clamp` would keep a NaN, which the conversion below must not see).
    #[allow(clippy::manual_clamp)]
    let v = v.max(-LIMIT).min(LIMIT);
    // SAFETY: v is finite and within +-2^30, so its integer part fits.
    let t: i32 = unsafe { v.to_int_unchecked() };
    t - i32::from(v < 0.0)
}

/// How many points the `_lanes` functions take at once.
pub const LANES: usize = 8;

/// One value per lane.
pub type Lanes = [f32; LANES];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lanes_give_the_values_of_single_points() {
        let lattice = Lattice::new(3);
        for start in [-700.0f32, -3.0, 0.0, 0.999, 250.5, 1e4] {
            let x: Lanes = std::array::from_fn(|k| start + k as f32 * 0.37);
            let y: Lanes = std::array::from_fn(|k| start * 0.5 - k as f32 * 1.13);
            let (noise, mottle) = (lattice.noise_lanes(&x, &y), lattice.mottle_lanes(&x, &y));
            for k in 0..LANES {
                assert_eq!(noise[k].to_bits(), lattice.noise(x[k], y[k]).to_bits());
                assert_eq!(mottle[k].to_bits(), lattice.mottle(x[k], y[k]).to_bits());
            }
        }
    }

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
