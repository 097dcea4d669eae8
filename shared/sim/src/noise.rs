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
}
