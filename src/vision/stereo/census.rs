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

/// Pixels per chunk of [`census_row_generic`]: one AVX-512 vector of bytes.
const CHUNK: usize = 64;

/// Census of one image row `y` into `out`: [`PLANES`] planes of `width`
/// codes each, one after the other. The row is cut into chunks of
/// [`CHUNK`] pixels (the last one shifted left to end at the last column,
/// so that every chunk is whole); per chunk each byte of the codes is
/// built in a fixed-size array, one comparison per lane, a loop shape that
/// the compiler keeps in one vector register. Rows narrower than a chunk
/// take the per-pixel [`census_row_plain`].
#[inline(always)]
fn census_row_generic(image: &[u8], width: usize, height: usize, y: usize, out: &mut [u16]) {
    let out = &mut out[..PLANES * width];
    if y < HALF_H || y + HALF_H >= height || width < CHUNK + 2 * HALF_W {
        census_row_plain(image, width, height, y, out);
        return;
    }
    let last = width - HALF_W - CHUNK;
    for plane in out.chunks_exact_mut(width) {
        plane[..HALF_W].fill(0);
        plane[width - HALF_W..].fill(0);
    }
    let mut x = HALF_W;
    loop {
        let x0 = x.min(last);
        for (b, plane) in out.chunks_exact_mut(width).enumerate() {
            let (low, high) = (
                code_byte(image, width, y, x0, 2 * b),
                code_byte(image, width, y, x0, 2 * b + 1),
            );
            for ((code, &l), &h) in plane[x0..x0 + CHUNK].iter_mut().zip(&low).zip(&high) {
                *code = u16::from(l) | u16::from(h) << 8;
            }
        }
        if x0 == last {
            break;
        }
        x += CHUNK;
    }
}

/// Byte `byte` of the codes of the [`CHUNK`] pixels from column `x0` of row
/// `y` (the window must lie inside the image).
#[inline(always)]
fn code_byte(image: &[u8], width: usize, y: usize, x0: usize, byte: usize) -> [u8; CHUNK] {
    let at = |dx: isize, dy: isize| -> &[u8; CHUNK] {
        let start = ((y as isize + dy) * width as isize + x0 as isize + dx) as usize;
        image[start..start + CHUNK]
            .try_into()
            .expect("a whole chunk")
    };
    let centre = at(0, 0);
    let mut acc = [0u8; CHUNK];
    let bits = &OFFSETS[8 * byte..(8 * byte + 8).min(OFFSETS.len())];
    for (bit, &(dx, dy)) in bits.iter().enumerate() {
        let (neighbour, set) = (at(dx, dy), 1u8 << bit);
        // A select of a constant, not a shifted comparison: one masked or.
        for i in 0..CHUNK {
            acc[i] |= if neighbour[i] < centre[i] { set } else { 0 };
        }
    }
    acc
}

/// The census of row `y`, pixel by pixel: for rows too narrow for a chunk,
/// and the reference the chunked one is tested against.
fn census_row_plain(image: &[u8], width: usize, height: usize, y: usize, out: &mut [u16]) {
    out[..PLANES * width].fill(0);
    if y < HALF_H || y + HALF_H >= height || width <= 2 * HALF_W {
        return;
    }
    for x in HALF_W..width - HALF_W {
        let centre = image[y * width + x];
        for (bit, &(dx, dy)) in OFFSETS.iter().enumerate() {
            let q = ((y as isize + dy) * width as isize + x as isize + dx) as usize;
            if image[q] < centre {
                out[(bit / 16) * width + x] |= 1 << (bit % 16);
            }
        }
    }
}

/// Census of row `y` of a `width` x `height` grey image into `out`
/// ([`PLANES`] planes of `width`), using the fastest instruction set the CPU
/// has (the result is the same on every path).
pub fn census_row(image: &[u8], width: usize, height: usize, y: usize, out: &mut [u16]) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::is_x86_feature_detected!("avx512bw") {
            // SAFETY: AVX-512 BW is present, checked just above.
            unsafe { census_row_avx512(image, width, height, y, out) };
            return;
        }
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: AVX2 is present, checked just above.
            unsafe { census_row_avx2(image, width, height, y, out) };
            return;
        }
    }
    census_row_generic(image, width, height, y, out);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx512bw,avx2")]
fn census_row_avx512(image: &[u8], width: usize, height: usize, y: usize, out: &mut [u16]) {
    census_row_generic(image, width, height, y, out);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn census_row_avx2(image: &[u8], width: usize, height: usize, y: usize, out: &mut [u16]) {
    census_row_generic(image, width, height, y, out);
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
        let mut out = vec![0; PLANES * w];
        census_row(&image, w, h, 4, &mut out);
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
        // 37: narrower than a chunk; 150: two chunks and an overlapping one.
        for w in [37, 150] {
            let h = 11;
            let image: Vec<u8> = (0..w * h).map(|i| ((i * 7919) % 251) as u8).collect();
            for y in 0..h {
                let mut a = vec![1; PLANES * w];
                let mut b = vec![2; PLANES * w];
                census_row(&image, w, h, y, &mut a);
                census_row_plain(&image, w, h, y, &mut b);
                assert_eq!(a, b, "row {y} of a {w} px wide image");
            }
        }
    }
}
