//! The vector operations the matcher needs, as one trait with a scalar, an
//! AVX2 and an AVX-512 implementation. The matching kernels in `sgm.rs` are
//! written once against [`Lanes`] and instantiated per backend inside a
//! `#[target_feature]` function, so the three paths run the very same integer
//! arithmetic (bit-identical by construction, and a test checks it).
//!
//! Every per-pixel disparity vector is padded to [`MAX_LANES`] entries, the
//! widest backend, so that all backends see the same padded data.

/// The widest vector, in u16 lanes (AVX-512).
pub const MAX_LANES: usize = 32;

/// Which implementation runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Backend {
    Scalar,
    #[cfg(target_arch = "x86_64")]
    Avx2,
    #[cfg(target_arch = "x86_64")]
    Avx512,
}

impl Backend {
    /// The fastest backend this CPU supports.
    pub fn detect() -> Backend {
        #[cfg(target_arch = "x86_64")]
        {
            if Backend::Avx512.is_supported() {
                return Backend::Avx512;
            }
            if Backend::Avx2.is_supported() {
                return Backend::Avx2;
            }
        }
        Backend::Scalar
    }

    /// Whether this CPU can run the backend.
    pub fn is_supported(self) -> bool {
        match self {
            Backend::Scalar => true,
            #[cfg(target_arch = "x86_64")]
            Backend::Avx2 => {
                std::is_x86_feature_detected!("avx2")
                    && std::is_x86_feature_detected!("popcnt")
                    && std::is_x86_feature_detected!("bmi1")
            }
            #[cfg(target_arch = "x86_64")]
            Backend::Avx512 => {
                Backend::Avx2.is_supported()
                    && std::is_x86_feature_detected!("avx512f")
                    && std::is_x86_feature_detected!("avx512bw")
                    && std::is_x86_feature_detected!("avx512bitalg")
                    && std::is_x86_feature_detected!("avx512vbmi2")
            }
        }
    }

    /// Every backend this CPU supports, scalar first.
    pub fn all_supported() -> Vec<Backend> {
        let all = [
            Backend::Scalar,
            #[cfg(target_arch = "x86_64")]
            Backend::Avx2,
            #[cfg(target_arch = "x86_64")]
            Backend::Avx512,
        ];
        all.into_iter().filter(|b| b.is_supported()).collect()
    }
}

/// A vector of `N` u16 lanes. All pointer arguments must be valid for `N`
/// elements; the caller (sgm.rs) guarantees it by sizing every buffer in
/// whole padded disparity vectors.
pub trait Lanes {
    const N: usize;
    type V: Copy;
    /// One flag per lane, as a comparison gives it.
    type M: Copy;

    /// # Safety
    /// `p` valid for `N` reads.
    unsafe fn load(p: *const u16) -> Self::V;
    /// # Safety
    /// `p` valid for `N` writes.
    unsafe fn store(p: *mut u16, v: Self::V);
    /// `N` bytes widened to u16.
    ///
    /// # Safety
    /// `p` valid for `N` reads.
    unsafe fn load_u8(p: *const u8) -> Self::V;
    /// Every lane, saturated to 255, as `N` bytes.
    ///
    /// # Safety
    /// `p` valid for `N` writes.
    unsafe fn store_u8(p: *mut u8, v: Self::V);
    fn splat(x: u16) -> Self::V;
    /// Saturating add.
    fn adds(a: Self::V, b: Self::V) -> Self::V;
    /// Wrapping add and sub (the callers keep values in range).
    fn add(a: Self::V, b: Self::V) -> Self::V;
    fn sub(a: Self::V, b: Self::V) -> Self::V;
    fn min(a: Self::V, b: Self::V) -> Self::V;
    /// Saturating sub.
    fn subs(a: Self::V, b: Self::V) -> Self::V;
    fn and(a: Self::V, b: Self::V) -> Self::V;
    fn or(a: Self::V, b: Self::V) -> Self::V;
    /// Every lane shifted left or right by `S` bits.
    fn shl<const S: i32>(a: Self::V) -> Self::V;
    fn shr<const S: i32>(a: Self::V) -> Self::V;
    /// The lanes where `a >= b` (unsigned).
    fn ge(a: Self::V, b: Self::V) -> Self::M;
    /// `a` in the lanes of `m`, else `b`.
    fn select(m: Self::M, a: Self::V, b: Self::V) -> Self::V;
    /// `acc + 1` in the lanes of `m`, else `acc`.
    fn count(acc: Self::V, m: Self::M) -> Self::V;
    /// The smallest lane.
    fn hmin(a: Self::V) -> u16;
    /// Lane i takes `cur[i-1]`, lane 0 takes `prev[N-1]`: the value at d-1.
    fn shift_up(prev: Self::V, cur: Self::V) -> Self::V;
    /// Lane i takes `cur[i+1]`, lane N-1 takes `next[0]`: the value at d+1.
    fn shift_down(cur: Self::V, next: Self::V) -> Self::V;
    /// The first lane equal to `x`, or `N` if there is none.
    fn first_eq(a: Self::V, x: u16) -> usize;
    /// How many lanes are below `x` (unsigned).
    fn count_below(a: Self::V, x: u16) -> u32;
    /// Lane i: `popcount(left ^ right[i])` for 64-bit codes split into four
    /// planes of 16 bits: `left[b]` holds plane b of the left code in every
    /// lane, plane b of the right codes starts at `right + b * stride`.
    ///
    /// # Safety
    /// `right + b * stride` valid for `N` reads, b = 0..4.
    unsafe fn hamming(left: &[Self::V; 4], right: *const u16, stride: usize) -> Self::V;
    /// A 16 x 16 transpose: row `j` of `dst` (at `dst + j * stride`) takes
    /// element `j` of every `src[i]`, in order.
    ///
    /// # Safety
    /// Every `src[i]` valid for 16 reads, `dst + j * stride` for 16 writes.
    unsafe fn transpose16(src: &[*const u16; 16], dst: *mut u16, stride: usize) {
        for (i, &row) in src.iter().enumerate() {
            for j in 0..16 {
                // SAFETY: the caller's contract.
                unsafe { *dst.add(j * stride + i) = *row.add(j) };
            }
        }
    }
}

/// Portable reference implementation: plain arrays.
pub struct Scalar;

const SCALAR_N: usize = 16;

impl Lanes for Scalar {
    const N: usize = SCALAR_N;
    type V = [u16; SCALAR_N];
    type M = [bool; SCALAR_N];

    unsafe fn load(p: *const u16) -> Self::V {
        // SAFETY: the caller guarantees N readable elements.
        unsafe { std::ptr::read_unaligned(p as *const Self::V) }
    }
    unsafe fn store(p: *mut u16, v: Self::V) {
        // SAFETY: the caller guarantees N writable elements.
        unsafe { std::ptr::write_unaligned(p as *mut Self::V, v) }
    }
    unsafe fn load_u8(p: *const u8) -> Self::V {
        // SAFETY: the caller guarantees N readable bytes.
        let bytes: [u8; SCALAR_N] = unsafe { std::ptr::read_unaligned(p as *const _) };
        bytes.map(u16::from)
    }
    unsafe fn store_u8(p: *mut u8, v: Self::V) {
        let bytes = v.map(|x| x.min(255) as u8);
        // SAFETY: the caller guarantees N writable bytes.
        unsafe { std::ptr::write_unaligned(p as *mut [u8; SCALAR_N], bytes) }
    }
    fn splat(x: u16) -> Self::V {
        [x; SCALAR_N]
    }
    fn adds(a: Self::V, b: Self::V) -> Self::V {
        std::array::from_fn(|i| a[i].saturating_add(b[i]))
    }
    fn add(a: Self::V, b: Self::V) -> Self::V {
        std::array::from_fn(|i| a[i].wrapping_add(b[i]))
    }
    fn sub(a: Self::V, b: Self::V) -> Self::V {
        std::array::from_fn(|i| a[i].wrapping_sub(b[i]))
    }
    fn min(a: Self::V, b: Self::V) -> Self::V {
        std::array::from_fn(|i| a[i].min(b[i]))
    }
    fn subs(a: Self::V, b: Self::V) -> Self::V {
        std::array::from_fn(|i| a[i].saturating_sub(b[i]))
    }
    fn and(a: Self::V, b: Self::V) -> Self::V {
        std::array::from_fn(|i| a[i] & b[i])
    }
    fn or(a: Self::V, b: Self::V) -> Self::V {
        std::array::from_fn(|i| a[i] | b[i])
    }
    fn shl<const S: i32>(a: Self::V) -> Self::V {
        a.map(|x| x << S)
    }
    fn shr<const S: i32>(a: Self::V) -> Self::V {
        a.map(|x| x >> S)
    }
    fn ge(a: Self::V, b: Self::V) -> Self::M {
        std::array::from_fn(|i| a[i] >= b[i])
    }
    fn select(m: Self::M, a: Self::V, b: Self::V) -> Self::V {
        std::array::from_fn(|i| if m[i] { a[i] } else { b[i] })
    }
    fn count(acc: Self::V, m: Self::M) -> Self::V {
        std::array::from_fn(|i| acc[i] + u16::from(m[i]))
    }
    fn hmin(a: Self::V) -> u16 {
        a.into_iter().min().unwrap_or(u16::MAX)
    }
    fn shift_up(prev: Self::V, cur: Self::V) -> Self::V {
        std::array::from_fn(|i| {
            if i == 0 {
                prev[SCALAR_N - 1]
            } else {
                cur[i - 1]
            }
        })
    }
    fn shift_down(cur: Self::V, next: Self::V) -> Self::V {
        std::array::from_fn(|i| {
            if i == SCALAR_N - 1 {
                next[0]
            } else {
                cur[i + 1]
            }
        })
    }
    fn first_eq(a: Self::V, x: u16) -> usize {
        a.iter().position(|&v| v == x).unwrap_or(SCALAR_N)
    }
    fn count_below(a: Self::V, x: u16) -> u32 {
        a.iter().filter(|&&v| v < x).count() as u32
    }
    unsafe fn hamming(left: &[Self::V; 4], right: *const u16, stride: usize) -> Self::V {
        std::array::from_fn(|i| {
            (0..4)
                .map(|b| {
                    // SAFETY: the caller guarantees N elements in each plane.
                    let r = unsafe { *right.add(b * stride + i) };
                    (left[b][i] ^ r).count_ones() as u16
                })
                .sum()
        })
    }
}

#[cfg(target_arch = "x86_64")]
pub use x86::{Avx2, Avx512};

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::Lanes;
    use std::arch::x86_64::*;

    /// 16 lanes in a 256-bit register. Only called from functions compiled
    /// with `target_feature(enable = "avx2")` after runtime detection.
    pub struct Avx2;

    impl Lanes for Avx2 {
        const N: usize = 16;
        type V = __m256i;
        /// All ones in the lanes that are set.
        type M = __m256i;

        #[inline(always)]
        unsafe fn load(p: *const u16) -> __m256i {
            // SAFETY: the caller guarantees 16 readable elements.
            unsafe { _mm256_loadu_si256(p as *const __m256i) }
        }
        #[inline(always)]
        unsafe fn store(p: *mut u16, v: __m256i) {
            // SAFETY: the caller guarantees 16 writable elements.
            unsafe { _mm256_storeu_si256(p as *mut __m256i, v) }
        }
        #[inline(always)]
        unsafe fn load_u8(p: *const u8) -> __m256i {
            // SAFETY: the caller guarantees 16 readable bytes.
            unsafe { _mm256_cvtepu8_epi16(_mm_loadu_si128(p as *const __m128i)) }
        }
        #[inline(always)]
        unsafe fn store_u8(p: *mut u8, v: __m256i) {
            // SAFETY: the caller guarantees 16 writable bytes.
            unsafe {
                // packus saturates signed i16: clamp first so large u16 stay 255.
                let clamped = _mm256_min_epu16(v, _mm256_set1_epi16(255));
                let packed = _mm256_packus_epi16(clamped, clamped);
                let ordered = _mm256_permute4x64_epi64(packed, 0b00_00_10_00);
                _mm_storeu_si128(p as *mut __m128i, _mm256_castsi256_si128(ordered));
            }
        }
        #[inline(always)]
        fn splat(x: u16) -> __m256i {
            // SAFETY: only reached from avx2-enabled code (see the type docs).
            unsafe { _mm256_set1_epi16(x as i16) }
        }
        #[inline(always)]
        fn adds(a: __m256i, b: __m256i) -> __m256i {
            // SAFETY: as for splat.
            unsafe { _mm256_adds_epu16(a, b) }
        }
        #[inline(always)]
        fn add(a: __m256i, b: __m256i) -> __m256i {
            // SAFETY: as for splat.
            unsafe { _mm256_add_epi16(a, b) }
        }
        #[inline(always)]
        fn sub(a: __m256i, b: __m256i) -> __m256i {
            // SAFETY: as for splat.
            unsafe { _mm256_sub_epi16(a, b) }
        }
        #[inline(always)]
        fn min(a: __m256i, b: __m256i) -> __m256i {
            // SAFETY: as for splat.
            unsafe { _mm256_min_epu16(a, b) }
        }
        #[inline(always)]
        fn subs(a: __m256i, b: __m256i) -> __m256i {
            // SAFETY: as for splat.
            unsafe { _mm256_subs_epu16(a, b) }
        }
        #[inline(always)]
        fn and(a: __m256i, b: __m256i) -> __m256i {
            // SAFETY: as for splat.
            unsafe { _mm256_and_si256(a, b) }
        }
        #[inline(always)]
        fn or(a: __m256i, b: __m256i) -> __m256i {
            // SAFETY: as for splat.
            unsafe { _mm256_or_si256(a, b) }
        }
        #[inline(always)]
        fn shl<const S: i32>(a: __m256i) -> __m256i {
            // SAFETY: as for splat.
            unsafe { _mm256_slli_epi16::<S>(a) }
        }
        #[inline(always)]
        fn shr<const S: i32>(a: __m256i) -> __m256i {
            // SAFETY: as for splat.
            unsafe { _mm256_srli_epi16::<S>(a) }
        }
        #[inline(always)]
        fn ge(a: __m256i, b: __m256i) -> __m256i {
            // SAFETY: as for splat. AVX2 has no unsigned compare: a >= b
            // exactly where max(a, b) == a.
            unsafe { _mm256_cmpeq_epi16(_mm256_max_epu16(a, b), a) }
        }
        #[inline(always)]
        fn select(m: __m256i, a: __m256i, b: __m256i) -> __m256i {
            // SAFETY: as for splat.
            unsafe { _mm256_blendv_epi8(b, a, m) }
        }
        #[inline(always)]
        fn count(acc: __m256i, m: __m256i) -> __m256i {
            // SAFETY: as for splat. A set lane is -1.
            unsafe { _mm256_sub_epi16(acc, m) }
        }
        #[inline(always)]
        fn hmin(a: __m256i) -> u16 {
            // SAFETY: as for splat.
            unsafe {
                let m = _mm_min_epu16(_mm256_castsi256_si128(a), _mm256_extracti128_si256(a, 1));
                (_mm_cvtsi128_si32(_mm_minpos_epu16(m)) & 0xffff) as u16
            }
        }
        #[inline(always)]
        fn shift_up(prev: __m256i, cur: __m256i) -> __m256i {
            // SAFETY: as for splat.
            unsafe {
                let t = _mm256_permute2x128_si256(prev, cur, 0x21);
                _mm256_alignr_epi8(cur, t, 14)
            }
        }
        #[inline(always)]
        fn shift_down(cur: __m256i, next: __m256i) -> __m256i {
            // SAFETY: as for splat.
            unsafe {
                let t = _mm256_permute2x128_si256(cur, next, 0x21);
                _mm256_alignr_epi8(t, cur, 2)
            }
        }
        #[inline(always)]
        fn first_eq(a: __m256i, x: u16) -> usize {
            // SAFETY: as for splat.
            let mask = unsafe {
                _mm256_movemask_epi8(_mm256_cmpeq_epi16(a, _mm256_set1_epi16(x as i16))) as u32
            };
            // Two mask bits per lane; bit 32 stands for "none".
            (u64::from(mask) | 1 << 32).trailing_zeros() as usize / 2
        }
        #[inline(always)]
        fn count_below(a: __m256i, x: u16) -> u32 {
            if x == 0 {
                return 0;
            }
            // SAFETY: as for splat.
            let mask = unsafe {
                // a < x  <=>  min(a, x - 1) == a (AVX2 has no unsigned compare).
                let limit = _mm256_set1_epi16((x - 1) as i16);
                _mm256_movemask_epi8(_mm256_cmpeq_epi16(_mm256_min_epu16(a, limit), a)) as u32
            };
            // Two mask bits per lane.
            mask.count_ones() / 2
        }
        #[inline(always)]
        unsafe fn hamming(left: &[__m256i; 4], right: *const u16, stride: usize) -> __m256i {
            // SAFETY: the caller guarantees 16 elements in each plane.
            unsafe {
                // Nibble-table popcount per byte, summed over the planes in
                // bytes (at most 32), then the two bytes of each lane added.
                let lut = _mm256_setr_epi8(
                    0, 1, 1, 2, 1, 2, 2, 3, 1, 2, 2, 3, 2, 3, 3, 4, 0, 1, 1, 2, 1, 2, 2, 3, 1, 2,
                    2, 3, 2, 3, 3, 4,
                );
                let nibble = _mm256_set1_epi8(0x0f);
                let mut bytes = _mm256_setzero_si256();
                for (b, l) in left.iter().enumerate() {
                    let x = _mm256_xor_si256(
                        _mm256_loadu_si256(right.add(b * stride) as *const __m256i),
                        *l,
                    );
                    let lo = _mm256_shuffle_epi8(lut, _mm256_and_si256(x, nibble));
                    let hi =
                        _mm256_shuffle_epi8(lut, _mm256_and_si256(_mm256_srli_epi16(x, 4), nibble));
                    bytes = _mm256_add_epi8(bytes, _mm256_add_epi8(lo, hi));
                }
                _mm256_add_epi16(
                    _mm256_and_si256(bytes, _mm256_set1_epi16(0x00ff)),
                    _mm256_srli_epi16(bytes, 8),
                )
            }
        }
        #[inline(always)]
        unsafe fn transpose16(src: &[*const u16; 16], dst: *mut u16, stride: usize) {
            // SAFETY: the caller's contract.
            unsafe { transpose16_avx2(src, dst, stride) }
        }
    }

    /// [`Lanes::transpose16`] in 64 shuffles: pairs of 16-bit, then 32-bit,
    /// then 64-bit units interleaved within each 128-bit half, then the
    /// halves joined. Only called from functions compiled with AVX2.
    #[inline(always)]
    unsafe fn transpose16_avx2(src: &[*const u16; 16], dst: *mut u16, stride: usize) {
        // SAFETY: the caller's contract; AVX2 is enabled by the caller.
        unsafe {
            let mut a = [_mm256_setzero_si256(); 16];
            for (v, &row) in a.iter_mut().zip(src) {
                *v = _mm256_loadu_si256(row as *const __m256i);
            }
            // t[2i], t[2i + 1]: rows 2i and 2i + 1, columns 0-3 | 8-11 and 4-7 | 12-15.
            let mut t = [_mm256_setzero_si256(); 16];
            for i in 0..8 {
                t[2 * i] = _mm256_unpacklo_epi16(a[2 * i], a[2 * i + 1]);
                t[2 * i + 1] = _mm256_unpackhi_epi16(a[2 * i], a[2 * i + 1]);
            }
            // u[4g + q]: rows 4g..4g + 4, columns 2q, 2q + 1 | 2q + 8, 2q + 9.
            let mut u = [_mm256_setzero_si256(); 16];
            for g in 0..4 {
                u[4 * g] = _mm256_unpacklo_epi32(t[4 * g], t[4 * g + 2]);
                u[4 * g + 1] = _mm256_unpackhi_epi32(t[4 * g], t[4 * g + 2]);
                u[4 * g + 2] = _mm256_unpacklo_epi32(t[4 * g + 1], t[4 * g + 3]);
                u[4 * g + 3] = _mm256_unpackhi_epi32(t[4 * g + 1], t[4 * g + 3]);
            }
            // v[8h + c]: rows 8h..8h + 8, column c | c + 8.
            let mut v = [_mm256_setzero_si256(); 16];
            for h in 0..2 {
                for q in 0..4 {
                    v[8 * h + 2 * q] = _mm256_unpacklo_epi64(u[8 * h + q], u[8 * h + 4 + q]);
                    v[8 * h + 2 * q + 1] = _mm256_unpackhi_epi64(u[8 * h + q], u[8 * h + 4 + q]);
                }
            }
            for c in 0..8 {
                let (low, high) = (v[c], v[8 + c]);
                _mm256_storeu_si256(
                    dst.add(c * stride) as *mut __m256i,
                    _mm256_permute2x128_si256(low, high, 0x20),
                );
                _mm256_storeu_si256(
                    dst.add((c + 8) * stride) as *mut __m256i,
                    _mm256_permute2x128_si256(low, high, 0x31),
                );
            }
        }
    }

    /// 32 lanes in a 512-bit register. Only called from functions compiled
    /// with `target_feature(enable = "avx512f,avx512bw,avx512bitalg,avx512vbmi2")` after
    /// runtime detection.
    pub struct Avx512;

    impl Lanes for Avx512 {
        const N: usize = 32;
        type V = __m512i;
        type M = __mmask32;

        #[inline(always)]
        unsafe fn load(p: *const u16) -> __m512i {
            // SAFETY: the caller guarantees 32 readable elements.
            unsafe { _mm512_loadu_si512(p as *const __m512i) }
        }
        #[inline(always)]
        unsafe fn store(p: *mut u16, v: __m512i) {
            // SAFETY: the caller guarantees 32 writable elements.
            unsafe { _mm512_storeu_si512(p as *mut __m512i, v) }
        }
        #[inline(always)]
        unsafe fn load_u8(p: *const u8) -> __m512i {
            // SAFETY: the caller guarantees 32 readable bytes.
            unsafe { _mm512_cvtepu8_epi16(_mm256_loadu_si256(p as *const __m256i)) }
        }
        #[inline(always)]
        unsafe fn store_u8(p: *mut u8, v: __m512i) {
            // SAFETY: the caller guarantees 32 writable bytes.
            unsafe { _mm256_storeu_si256(p as *mut __m256i, _mm512_cvtusepi16_epi8(v)) }
        }
        #[inline(always)]
        fn splat(x: u16) -> __m512i {
            // SAFETY: only reached from avx512-enabled code (see the type docs).
            unsafe { _mm512_set1_epi16(x as i16) }
        }
        #[inline(always)]
        fn adds(a: __m512i, b: __m512i) -> __m512i {
            // SAFETY: as for splat.
            unsafe { _mm512_adds_epu16(a, b) }
        }
        #[inline(always)]
        fn add(a: __m512i, b: __m512i) -> __m512i {
            // SAFETY: as for splat.
            unsafe { _mm512_add_epi16(a, b) }
        }
        #[inline(always)]
        fn sub(a: __m512i, b: __m512i) -> __m512i {
            // SAFETY: as for splat.
            unsafe { _mm512_sub_epi16(a, b) }
        }
        #[inline(always)]
        fn min(a: __m512i, b: __m512i) -> __m512i {
            // SAFETY: as for splat.
            unsafe { _mm512_min_epu16(a, b) }
        }
        #[inline(always)]
        fn subs(a: __m512i, b: __m512i) -> __m512i {
            // SAFETY: as for splat.
            unsafe { _mm512_subs_epu16(a, b) }
        }
        #[inline(always)]
        fn and(a: __m512i, b: __m512i) -> __m512i {
            // SAFETY: as for splat.
            unsafe { _mm512_and_si512(a, b) }
        }
        #[inline(always)]
        fn or(a: __m512i, b: __m512i) -> __m512i {
            // SAFETY: as for splat.
            unsafe { _mm512_or_si512(a, b) }
        }
        // The count in a register: the immediate forms take a u32 constant,
        // the trait's is an i32 (as AVX2's); the count is folded in.
        #[inline(always)]
        fn shl<const S: i32>(a: __m512i) -> __m512i {
            // SAFETY: as for splat.
            unsafe { _mm512_sll_epi16(a, _mm_cvtsi32_si128(S)) }
        }
        #[inline(always)]
        fn shr<const S: i32>(a: __m512i) -> __m512i {
            // SAFETY: as for splat.
            unsafe { _mm512_srl_epi16(a, _mm_cvtsi32_si128(S)) }
        }
        #[inline(always)]
        fn ge(a: __m512i, b: __m512i) -> __mmask32 {
            // SAFETY: as for splat.
            unsafe { _mm512_cmpge_epu16_mask(a, b) }
        }
        #[inline(always)]
        fn select(m: __mmask32, a: __m512i, b: __m512i) -> __m512i {
            // SAFETY: as for splat. The blend takes its second operand where m is set.
            unsafe { _mm512_mask_blend_epi16(m, b, a) }
        }
        #[inline(always)]
        fn count(acc: __m512i, m: __mmask32) -> __m512i {
            // SAFETY: as for splat.
            unsafe { _mm512_mask_add_epi16(acc, m, acc, _mm512_set1_epi16(1)) }
        }
        #[inline(always)]
        fn hmin(a: __m512i) -> u16 {
            // SAFETY: as for splat.
            unsafe {
                let m256 =
                    _mm256_min_epu16(_mm512_castsi512_si256(a), _mm512_extracti64x4_epi64(a, 1));
                let m = _mm_min_epu16(
                    _mm256_castsi256_si128(m256),
                    _mm256_extracti128_si256(m256, 1),
                );
                (_mm_cvtsi128_si32(_mm_minpos_epu16(m)) & 0xffff) as u16
            }
        }
        // The one-lane shifts are a 64-bit lane alignment plus a 16-bit
        // funnel shift (VBMI2): 2 single-uop instructions, where a word
        // permute of two sources (vpermt2w) is 3 uops with twice the
        // latency, on the horizontal paths' critical chain.
        #[inline(always)]
        fn shift_up(prev: __m512i, cur: __m512i) -> __m512i {
            // SAFETY: as for splat.
            unsafe {
                // [prev.q7, cur.q0, .., cur.q6]: each qword's predecessor.
                let before = _mm512_alignr_epi64(cur, prev, 7);
                _mm512_shldi_epi64(cur, before, 16)
            }
        }
        #[inline(always)]
        fn shift_down(cur: __m512i, next: __m512i) -> __m512i {
            // SAFETY: as for splat.
            unsafe {
                // [cur.q1, .., cur.q7, next.q0]: each qword's successor.
                let after = _mm512_alignr_epi64(next, cur, 1);
                _mm512_shrdi_epi64(cur, after, 16)
            }
        }
        #[inline(always)]
        fn first_eq(a: __m512i, x: u16) -> usize {
            // SAFETY: as for splat.
            let mask = unsafe { _mm512_cmpeq_epi16_mask(a, _mm512_set1_epi16(x as i16)) };
            (u64::from(mask) | 1 << 32).trailing_zeros() as usize
        }
        #[inline(always)]
        fn count_below(a: __m512i, x: u16) -> u32 {
            // SAFETY: as for splat.
            unsafe { _mm512_cmplt_epu16_mask(a, _mm512_set1_epi16(x as i16)).count_ones() }
        }
        #[inline(always)]
        unsafe fn hamming(left: &[__m512i; 4], right: *const u16, stride: usize) -> __m512i {
            // SAFETY: the caller guarantees 32 elements in each plane.
            unsafe {
                let plane = |b: usize| {
                    _mm512_popcnt_epi16(_mm512_xor_si512(
                        _mm512_loadu_si512(right.add(b * stride) as *const __m512i),
                        left[b],
                    ))
                };
                _mm512_add_epi16(
                    _mm512_add_epi16(plane(0), plane(1)),
                    _mm512_add_epi16(plane(2), plane(3)),
                )
            }
        }
        // The AVX2 one (every AVX-512 CPU has AVX2): a 16 x 16 tile is its size.
        #[inline(always)]
        unsafe fn transpose16(src: &[*const u16; 16], dst: *mut u16, stride: usize) {
            // SAFETY: the caller's contract.
            unsafe { transpose16_avx2(src, dst, stride) }
        }
    }
}
