//! Deterministic hashed lattice noise in phantom coordinates.
//!
//! Scatterers and tissue texture are functions of the position in the phantom, not of the frame:
//! a lattice node's value is a hash of its integer coordinates and the phantom seed, and a point
//! between nodes interpolates trilinearly. So two frames at nearby poses sample the same field
//! (coherent speckle), and the field needs no memory however large the phantom is.

/// Per-axis odd multipliers of [`hash3`]: node `(ix, iy, iz)` hashes
/// `seed ^ ix * KX ^ iy * KY ^ iz * KZ`, so the products of a cell's corners are one addition
/// apart and each corner costs only the finaliser.
const KX: u64 = 0x9E37_79B9_7F4A_7C15;
const KY: u64 = 0xC2B2_AE3D_27D4_EB4F;
const KZ: u64 = 0x1656_67B1_9E37_79F9;

/// splitmix64 finaliser: spreads every input bit over all 64 output bits.
#[inline(always)]
fn finalize(mut h: u64) -> u64 {
    h ^= h >> 30;
    h = h.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    h ^= h >> 27;
    h = h.wrapping_mul(0x94D0_49BB_1331_11EB);
    h ^ (h >> 31)
}

/// Mixes lattice coordinates and a seed into 64 well-distributed bits (splitmix64 finaliser).
#[inline]
pub(crate) fn hash3(seed: u64, ix: i64, iy: i64, iz: i64) -> u64 {
    finalize(
        seed ^ (ix as u64).wrapping_mul(KX)
            ^ (iy as u64).wrapping_mul(KY)
            ^ (iz as u64).wrapping_mul(KZ),
    )
}

/// `floor` without the libm call (without SSE4.1 `f64::floor` is a function call, and it runs
/// three times per pixel): the node index and the fraction in [0, 1).
#[inline(always)]
fn floor_frac(x: f64) -> (i64, f32) {
    let i = x as i64;
    let i = i - (x < i as f64) as i64;
    (i, (x - i as f64) as f32)
}

/// The 8 corner hashes of the cell containing `p` (lattice units), corner `c` at offset
/// `(c & 1, c >> 1 & 1, c >> 2 & 1)`, and the fractions of `p` in the cell.
#[inline(always)]
fn cell_hashes(seed: u64, p: [f64; 3]) -> ([u64; 8], [f32; 3]) {
    let (ix, fx) = floor_frac(p[0]);
    let (iy, fy) = floor_frac(p[1]);
    let (iz, fz) = floor_frac(p[2]);
    let x = (ix as u64).wrapping_mul(KX);
    let y = (iy as u64).wrapping_mul(KY);
    let z = (iz as u64).wrapping_mul(KZ);
    let xs = [x, x.wrapping_add(KX)];
    let ys = [y, y.wrapping_add(KY)];
    let zs = [z, z.wrapping_add(KZ)];
    let hashes =
        std::array::from_fn(|c| finalize(seed ^ xs[c & 1] ^ ys[(c >> 1) & 1] ^ zs[(c >> 2) & 1]));
    (hashes, [fx, fy, fz])
}

/// Trilinear weight of each corner (same corner order as [`cell_hashes`]).
#[inline(always)]
fn corner_weights(w: [f32; 3]) -> [f32; 8] {
    let wx = [1.0 - w[0], w[0]];
    let wy = [1.0 - w[1], w[1]];
    let wz = [1.0 - w[2], w[2]];
    std::array::from_fn(|c| wx[c & 1] * wy[(c >> 1) & 1] * wz[(c >> 2) & 1])
}

/// Maps 32 bits to a uniform value in [-1, 1).
#[inline]
fn unit(bits: u32) -> f32 {
    (bits as f32) * (2.0 / 4_294_967_296.0) - 1.0
}

/// Two independent complex scatterer amplitudes `[re_a, im_a, re_b, im_b]` (two compounding
/// looks), each uniform in [-1, 1] at the nodes (16 bits each, from one hash per node),
/// interpolated trilinearly and divided by the root of the summed squared weights. Plain
/// interpolation would make the variance depend on where a point falls in its cell (between
/// 1/8 and 1), which shows as moire between the lattice and the pixel grid; the normalisation
/// keeps the variance constant and the field continuous. `p` is the position divided by the
/// lattice spacing.
#[inline(always)]
pub(crate) fn speckle_lattice(seed: u64, p: [f64; 3]) -> [f32; 4] {
    let (hashes, w) = cell_hashes(seed, p);
    let weights = corner_weights(w);
    // The node value is `bits * 2 / 65536 - 1`; the weights sum to 1, so the offset and scale
    // apply once after the weighted sum of the raw 16-bit fields.
    let acc = weighted_fields(&hashes, &weights);
    // The sum of squared trilinear weights factorises over the axes.
    let sq = |t: f32| t * t + (1.0 - t) * (1.0 - t);
    let norm = (sq(w[0]) * sq(w[1]) * sq(w[2])).sqrt().recip();
    acc.map(|a| (a * (2.0 / 65_536.0) - 1.0) * norm)
}

/// The scatterer field along a straight line, times an amplitude per point: for each `r` in
/// `rows`, `out[k][r] = speckle_lattice(seed, first + step * r)[k] * amplitude[r]`, and exactly 0
/// where `amplitude[r]` is 0 (the renderer marks echoes far below the noise so, and their
/// lattice is not evaluated).
#[inline(always)]
fn speckle_rows(
    seed: u64,
    first: [f64; 3],
    step: [f64; 3],
    amplitude: &[f32],
    out: &mut [&mut [f32]; 4],
    rows: std::ops::Range<usize>,
) {
    for row in rows {
        let a = amplitude[row];
        if a == 0.0 {
            out.iter_mut().for_each(|o| o[row] = 0.0);
            continue;
        }
        let r = row as f64;
        let looks = speckle_lattice(seed, std::array::from_fn(|i| first[i] + step[i] * r));
        for (o, look) in out.iter_mut().zip(looks) {
            o[row] = look * a;
        }
    }
}

/// [`speckle_rows`] over a whole scan line (`amplitude.len()` points, every `out[k]` as long).
/// With `avx512` (the CPU has AVX-512 F, DQ and VL) eight points go through the lattice at once,
/// which gives the same bits: the same IEEE operations on each lane in the same order, and the
/// same integer hashes.
#[inline(always)]
pub(crate) fn speckle_line(
    seed: u64,
    first: [f64; 3],
    step: [f64; 3],
    amplitude: &[f32],
    mut out: [&mut [f32]; 4],
    avx512: bool,
) {
    assert!(
        out.iter().all(|o| o.len() == amplitude.len()),
        "speckle_line: output length differs"
    );
    #[cfg(target_arch = "x86_64")]
    if avx512 {
        // SAFETY: `avx512` is set only where the CPU reports AVX-512 F, DQ and VL (and AVX2);
        // every output slice is as long as `amplitude`, which bounds all loads and stores.
        unsafe { speckle_line_avx512(seed, first, step, amplitude, &mut out) };
        return;
    }
    let _ = avx512;
    speckle_rows(seed, first, step, amplitude, &mut out, 0..amplitude.len());
}

/// Eight-lane build of [`speckle_rows`]: lanes are consecutive points of the line. Each step
/// mirrors the scalar code (`floor_frac`, `cell_hashes`, `corner_weights`, `weighted_fields`,
/// the normalisation) operation for operation; the tail of fewer than 8 points runs scalar.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,avx512f,avx512dq,avx512vl")]
fn speckle_line_avx512(
    seed: u64,
    first: [f64; 3],
    step: [f64; 3],
    amplitude: &[f32],
    out: &mut [&mut [f32]; 4],
) {
    use std::arch::x86_64::*;
    let n = amplitude.len();
    let chunks = n / 8 * 8;
    let lanes = _mm512_set_pd(7.0, 6.0, 5.0, 4.0, 3.0, 2.0, 1.0, 0.0);
    let multipliers = [KX, KY, KZ].map(|k| _mm512_set1_epi64(k as i64));
    let one_i = _mm512_set1_epi64(1);
    let one = _mm256_set1_ps(1.0);
    let seed_v = _mm512_set1_epi64(seed as i64);
    let fin = |mut h: __m512i| {
        h = _mm512_xor_si512(h, _mm512_srli_epi64::<30>(h));
        h = _mm512_mullo_epi64(h, _mm512_set1_epi64(0xBF58_476D_1CE4_E5B9_u64 as i64));
        h = _mm512_xor_si512(h, _mm512_srli_epi64::<27>(h));
        h = _mm512_mullo_epi64(h, _mm512_set1_epi64(0x94D0_49BB_1331_11EB_u64 as i64));
        _mm512_xor_si512(h, _mm512_srli_epi64::<31>(h))
    };
    for start in (0..chunks).step_by(8) {
        // SAFETY (all loads and stores below): `start + 8 <= n`, the length of every slice.
        let amp = unsafe { _mm256_loadu_ps(amplitude.as_ptr().add(start)) };
        let skipped = _mm256_cmp_ps_mask::<_CMP_EQ_OQ>(amp, _mm256_setzero_ps());
        if skipped == 0xFF {
            for o in out.iter_mut() {
                unsafe { _mm256_storeu_ps(o.as_mut_ptr().add(start), _mm256_setzero_ps()) };
            }
            continue;
        }
        let r = _mm512_add_pd(_mm512_set1_pd(start as f64), lanes);
        // floor_frac per axis, and the node's hash term (index times the axis multiplier).
        let mut terms = [_mm512_setzero_si512(); 3];
        let mut fracs = [_mm256_setzero_ps(); 3];
        for axis in 0..3 {
            let x = _mm512_add_pd(
                _mm512_set1_pd(first[axis]),
                _mm512_mul_pd(_mm512_set1_pd(step[axis]), r),
            );
            let truncated = _mm512_cvttpd_epi64(x);
            let below = _mm512_cmp_pd_mask::<_CMP_LT_OQ>(x, _mm512_cvtepi64_pd(truncated));
            let node = _mm512_mask_sub_epi64(truncated, below, truncated, one_i);
            fracs[axis] = _mm512_cvtpd_ps(_mm512_sub_pd(x, _mm512_cvtepi64_pd(node)));
            terms[axis] = _mm512_mullo_epi64(node, multipliers[axis]);
        }
        let ends = |axis: usize| {
            [
                terms[axis],
                _mm512_add_epi64(terms[axis], multipliers[axis]),
            ]
        };
        let (xs, ys, zs) = (ends(0), ends(1), ends(2));
        let side = |t: __m256| [_mm256_sub_ps(one, t), t];
        let (wx, wy, wz) = (side(fracs[0]), side(fracs[1]), side(fracs[2]));
        let mut acc = [_mm256_setzero_ps(); 4];
        for c in 0..8 {
            let weight =
                _mm256_mul_ps(_mm256_mul_ps(wx[c & 1], wy[(c >> 1) & 1]), wz[(c >> 2) & 1]);
            let hash = fin(_mm512_xor_si512(
                _mm512_xor_si512(seed_v, xs[c & 1]),
                _mm512_xor_si512(ys[(c >> 1) & 1], zs[(c >> 2) & 1]),
            ));
            let fields = [
                hash,
                _mm512_srli_epi64::<16>(hash),
                _mm512_srli_epi64::<32>(hash),
                _mm512_srli_epi64::<48>(hash),
            ];
            for (a, field) in acc.iter_mut().zip(fields) {
                let value = _mm256_cvtepi32_ps(_mm256_cvtepu16_epi32(_mm512_cvtepi64_epi16(field)));
                *a = _mm256_add_ps(*a, _mm256_mul_ps(weight, value));
            }
        }
        let sq = |t: __m256| {
            let u = _mm256_sub_ps(one, t);
            _mm256_add_ps(_mm256_mul_ps(t, t), _mm256_mul_ps(u, u))
        };
        let norm = _mm256_div_ps(
            one,
            _mm256_sqrt_ps(_mm256_mul_ps(
                _mm256_mul_ps(sq(fracs[0]), sq(fracs[1])),
                sq(fracs[2]),
            )),
        );
        for (o, a) in out.iter_mut().zip(acc) {
            let look = _mm256_mul_ps(
                _mm256_sub_ps(_mm256_mul_ps(a, _mm256_set1_ps(2.0 / 65_536.0)), one),
                norm,
            );
            let value =
                _mm256_mask_blend_ps(skipped, _mm256_mul_ps(look, amp), _mm256_setzero_ps());
            unsafe { _mm256_storeu_ps(o.as_mut_ptr().add(start), value) };
        }
    }
    speckle_rows(seed, first, step, amplitude, out, chunks..n);
}

/// `sum_c weights[c] * field_k(hashes[c])` for the four 16-bit fields `k` of the hashes, summed
/// corner by corner (the same order in both implementations, so they agree bit for bit).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn weighted_fields(hashes: &[u64; 8], weights: &[f32; 8]) -> [f32; 4] {
    use std::arch::x86_64::{
        _mm_add_ps, _mm_cvtepi32_ps, _mm_cvtsi64_si128, _mm_mul_ps, _mm_set1_ps, _mm_setzero_ps,
        _mm_setzero_si128, _mm_storeu_ps, _mm_unpacklo_epi16,
    };
    // SAFETY: SSE2 is part of the x86_64 baseline; the store writes exactly 4 f32 into `out`.
    unsafe {
        let zero = _mm_setzero_si128();
        let mut acc = _mm_setzero_ps();
        for (&hash, &weight) in hashes.iter().zip(weights) {
            // The four u16 fields widened to i32 lanes, then to f32 (exact below 2^24).
            let fields = _mm_cvtepi32_ps(_mm_unpacklo_epi16(_mm_cvtsi64_si128(hash as i64), zero));
            acc = _mm_add_ps(acc, _mm_mul_ps(_mm_set1_ps(weight), fields));
        }
        let mut out = [0.0f32; 4];
        _mm_storeu_ps(out.as_mut_ptr(), acc);
        out
    }
}

#[cfg(not(target_arch = "x86_64"))]
#[inline(always)]
fn weighted_fields(hashes: &[u64; 8], weights: &[f32; 8]) -> [f32; 4] {
    let mut acc = [0.0f32; 4];
    for (&hash, &weight) in hashes.iter().zip(weights) {
        for (k, a) in acc.iter_mut().enumerate() {
            *a += weight * f32::from((hash >> (16 * k)) as u16);
        }
    }
    acc
}

/// Smooth real value noise in [-1, 1]: uniform node values, smoothstep-interpolated so that
/// texture bands have no lattice creases. `p` is in lattice units.
#[inline]
pub(crate) fn value_noise(seed: u64, p: [f64; 3]) -> f32 {
    let (hashes, w) = cell_hashes(seed, p);
    let weights = corner_weights(w.map(|t| t * t * (3.0 - 2.0 * t)));
    hashes
        .iter()
        .zip(&weights)
        .map(|(&h, w)| w * unit(h as u32))
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lattice_is_continuous_and_seeded() {
        let a = speckle_lattice(7, [10.3, 2.2, 5.5]);
        let b = speckle_lattice(7, [10.3001, 2.2, 5.5]);
        assert!(a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-2));
        let c = speckle_lattice(8, [10.3, 2.2, 5.5]);
        assert_ne!(a, c);
        let v = value_noise(3, [0.5, 0.5, 0.5]);
        assert!((-1.0..=1.0).contains(&v));
    }

    /// The AVX-512 line (where the CPU has it) gives the scalar lattice's bits, on lines that
    /// cross cells in every axis, with negative coordinates, skipped points and a ragged tail.
    #[test]
    fn speckle_line_matches_the_scalar_lattice() {
        #[cfg(target_arch = "x86_64")]
        let avx512 = std::is_x86_feature_detected!("avx512f")
            && std::is_x86_feature_detected!("avx512dq")
            && std::is_x86_feature_detected!("avx512vl")
            && std::is_x86_feature_detected!("avx2");
        #[cfg(not(target_arch = "x86_64"))]
        let avx512 = false;
        let n = 203;
        let amplitude: Vec<f32> = (0..n)
            .map(|i| {
                if i % 17 < 3 {
                    0.0
                } else {
                    0.5 + i as f32 * 0.01
                }
            })
            .collect();
        for (first, step) in [
            ([-12.7, 3.3, 150.2], [0.013, -0.002, 1.95]),
            ([4000.5, -77.25, -9.0], [-0.4, 0.31, -1.7]),
        ] {
            let mut lines = [
                [vec![0.0f32; n], vec![0.0; n], vec![0.0; n], vec![0.0; n]],
                Default::default(),
            ];
            lines[1] = lines[0].clone();
            for (line, vector) in lines.iter_mut().zip([avx512, false]) {
                let [a, b, c, d] = line;
                speckle_line(9, first, step, &amplitude, [a, b, c, d], vector);
            }
            assert_eq!(lines[0], lines[1]);
            for (row, &a) in amplitude.iter().enumerate() {
                let r = row as f64;
                let looks = speckle_lattice(9, std::array::from_fn(|i| first[i] + step[i] * r));
                for k in 0..4 {
                    let expected = if a == 0.0 { 0.0 } else { looks[k] * a };
                    assert_eq!(lines[1][k][row].to_bits(), expected.to_bits(), "row {row}");
                }
            }
        }
    }
}
