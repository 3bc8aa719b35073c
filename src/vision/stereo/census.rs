//! The census transform: per pixel, one bit per neighbour in a 9 x 7 window,
//! set where the neighbour is darker than the centre.
//!
//! Why 9 x 7: it is the largest full window whose 62 bits fit one `u64`, so
//! the Hamming cost is one xor and one popcount per disparity (AVX-512
//! BITALG does it on four 16-bit planes of the codes, 32 disparities per
//! `vpopcntw`). A full census keeps every comparison,
//! which matches better on the rig's weakly textured resin faces than a
//! centre-symmetric or sparse census of the same size; the window is wider
//! than tall because matching runs along rows. Census only compares grey
//! levels, so a gain or exposure difference between the two cameras does
//! not change the cost.
//!
//! Pixels closer than the half window to the image border get code 0.

/// Half window width and height.
pub const HALF_W: usize = 4;
pub const HALF_H: usize = 3;

/// Largest Hamming distance between two codes (the 62 bits).
pub const BITS: u16 = ((2 * HALF_W + 1) * (2 * HALF_H + 1) - 1) as u16;

/// Offsets (dx, dy) of the compared neighbours, in bit order.
const OFFSETS: [(isize, isize); BITS as usize] = {
    let mut table = [(0, 0); BITS as usize];
    let mut n = 0;
    let mut dy = -(HALF_H as isize);
    while dy <= HALF_H as isize {
        let mut dx = -(HALF_W as isize);
        while dx <= HALF_W as isize {
            if dx != 0 || dy != 0 {
                table[n] = (dx, dy);
                n += 1;
            }
            dx += 1;
        }
        dy += 1;
    }
    table
};

/// The codes are handed out as this many planes of 16 bits (plane `b` holds
/// bits `16 b .. 16 b + 16`): the Hamming kernels work on 16-bit lanes.
pub const PLANES: usize = 4;

/// Census of one image row `y` into `out`: [`PLANES`] planes of `width`
/// codes each, one after the other. The bits are built in 8 byte planes,
/// one comparison per lane, a loop shape that the compiler vectorises over
/// x; pairs of byte planes are then joined into the 16-bit planes.
///
/// `bytes` is scratch space of at least `8 * width` bytes.
#[inline(always)]
fn census_row_generic(
    image: &[u8],
    width: usize,
    height: usize,
    y: usize,
    bytes: &mut [u8],
    out: &mut [u16],
) {
    let out = &mut out[..PLANES * width];
    out.fill(0);
    if y < HALF_H || y + HALF_H >= height || width <= 2 * HALF_W {
        return;
    }
    let inner = width - 2 * HALF_W;
    let centre = &image[y * width + HALF_W..y * width + HALF_W + inner];
    bytes[..8 * width].fill(0);
    for (plane_index, group) in OFFSETS.chunks(8).enumerate() {
        let plane = &mut bytes[plane_index * width..plane_index * width + inner];
        for (bit, &(dx, dy)) in group.iter().enumerate() {
            let start = ((y as isize + dy) * width as isize + HALF_W as isize + dx) as usize;
            let neighbour = &image[start..start + inner];
            for ((p, &n), &c) in plane.iter_mut().zip(neighbour).zip(centre) {
                *p |= u8::from(n < c) << bit;
            }
        }
    }
    for (b, plane) in out.chunks_exact_mut(width).enumerate() {
        let (low, high) = (
            &bytes[2 * b * width..][..inner],
            &bytes[(2 * b + 1) * width..][..inner],
        );
        for ((code, &l), &h) in plane[HALF_W..HALF_W + inner].iter_mut().zip(low).zip(high) {
            *code = u16::from(l) | u16::from(h) << 8;
        }
    }
}

/// Census of row `y` of a `width` x `height` grey image into `out`
/// ([`PLANES`] planes of `width`), using the fastest instruction set the CPU
/// has (the result is the same on every path). `bytes`: scratch of `8 * width`.
pub fn census_row(
    image: &[u8],
    width: usize,
    height: usize,
    y: usize,
    bytes: &mut [u8],
    out: &mut [u16],
) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx512bw") {
            // SAFETY: AVX-512 BW is present, checked just above.
            unsafe { census_row_avx512(image, width, height, y, bytes, out) };
            return;
        }
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: AVX2 is present, checked just above.
            unsafe { census_row_avx2(image, width, height, y, bytes, out) };
            return;
        }
    }
    census_row_generic(image, width, height, y, bytes, out);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx2")]
fn census_row_avx512(
    image: &[u8],
    width: usize,
    height: usize,
    y: usize,
    bytes: &mut [u8],
    out: &mut [u16],
) {
    census_row_generic(image, width, height, y, bytes, out);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn census_row_avx2(
    image: &[u8],
    width: usize,
    height: usize,
    y: usize,
    bytes: &mut [u8],
    out: &mut [u16],
) {
    census_row_generic(image, width, height, y, bytes, out);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn census_sets_the_bits_of_darker_neighbours() {
        let (w, h) = (12, 9);
        let mut image = vec![100u8; w * h];
        // One darker pixel right of the centre (6, 4), one brighter above.
        image[4 * w + 7] = 10;
        image[3 * w + 6] = 200;
        let mut bytes = vec![0; 8 * w];
        let mut out = vec![0; PLANES * w];
        census_row(&image, w, h, 4, &mut bytes, &mut out);
        let code = |x: usize| -> u64 {
            (0..PLANES)
                .map(|b| u64::from(out[b * w + x]) << (16 * b))
                .sum()
        };
        let bit_right = OFFSETS.iter().position(|&o| o == (1, 0)).unwrap();
        assert_eq!(code(6), 1u64 << bit_right);
        // The darker pixel itself sees every neighbour brighter: no bit.
        assert_eq!(code(7), 0);
        assert_eq!(code(0), 0, "border pixels have code 0");
        assert_eq!(BITS, 62);
    }

    #[test]
    fn vectorised_and_plain_census_agree() {
        let (w, h) = (37, 11);
        let image: Vec<u8> = (0..w * h).map(|i| ((i * 7919) % 251) as u8).collect();
        let mut bytes = vec![0; 8 * w];
        for y in 0..h {
            let mut a = vec![0; PLANES * w];
            let mut b = vec![0; PLANES * w];
            census_row(&image, w, h, y, &mut bytes, &mut a);
            census_row_generic(&image, w, h, y, &mut bytes, &mut b);
            assert_eq!(a, b);
        }
    }
}
