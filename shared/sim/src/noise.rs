//! Deterministic hashed lattice noise in phantom coordinates.
//!
//! Scatterers and tissue texture are functions of the position in the phantom, not of the frame:
//! a lattice node's value is a hash of its integer coordinates and the phantom seed, and a point
//! between nodes interpolates trilinearly. So two frames at nearby poses sample the same field
//! (coherent speckle), and the field needs no memory however large the phantom is.

/// Mixes lattice coordinates and a seed into 64 well-distributed bits (splitmix64 finaliser).
#[inline]
pub(crate) fn hash3(seed: u64, ix: i64, iy: i64, iz: i64) -> u64 {
    let mut h = seed
        ^ (ix as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15)
        ^ (iy as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F)
        ^ (iz as u64).wrapping_mul(0x1656_67B1_9E37_79F9);
    h ^= h >> 30;
    h = h.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    h ^= h >> 27;
    h = h.wrapping_mul(0x94D0_49BB_1331_11EB);
    h ^ (h >> 31)
}

/// Maps 32 bits to a uniform value in [-1, 1).
#[inline]
fn unit(bits: u32) -> f32 {
    (bits as f32) * (2.0 / 4_294_967_296.0) - 1.0
}

/// Trilinear weights and base node of a point given in lattice units.
#[inline]
fn cell(p: [f64; 3]) -> ([i64; 3], [f32; 3]) {
    let f = [p[0].floor(), p[1].floor(), p[2].floor()];
    (
        [f[0] as i64, f[1] as i64, f[2] as i64],
        [
            (p[0] - f[0]) as f32,
            (p[1] - f[1]) as f32,
            (p[2] - f[2]) as f32,
        ],
    )
}

/// Two independent complex scatterer amplitudes `[re_a, im_a, re_b, im_b]` (two compounding
/// looks), each uniform in [-1, 1] at the nodes (16 bits each, from one hash per node),
/// interpolated trilinearly and divided by the root of the summed squared weights. Plain
/// interpolation would make the variance depend on where a point falls in its cell (between
/// 1/8 and 1), which shows as moire between the lattice and the pixel grid; the normalisation
/// keeps the variance constant and the field continuous. `p` is the position divided by the
/// lattice spacing.
#[inline]
pub(crate) fn speckle_lattice(seed: u64, p: [f64; 3]) -> [f32; 4] {
    let (n, w) = cell(p);
    let mut acc = [0.0f32; 4];
    let mut weight2 = 0.0f32;
    for corner in 0..8u32 {
        let dx = (corner & 1) as i64;
        let dy = ((corner >> 1) & 1) as i64;
        let dz = ((corner >> 2) & 1) as i64;
        let wx = if dx == 1 { w[0] } else { 1.0 - w[0] };
        let wy = if dy == 1 { w[1] } else { 1.0 - w[1] };
        let wz = if dz == 1 { w[2] } else { 1.0 - w[2] };
        let h = hash3(seed, n[0] + dx, n[1] + dy, n[2] + dz);
        let weight = wx * wy * wz;
        weight2 += weight * weight;
        for (k, a) in acc.iter_mut().enumerate() {
            let bits = (h >> (16 * k)) as u16;
            *a += weight * (bits as f32 * (2.0 / 65_536.0) - 1.0);
        }
    }
    let norm = weight2.sqrt().recip();
    acc.map(|a| a * norm)
}

/// Smooth real value noise in [-1, 1]: uniform node values, smoothstep-interpolated so that
/// texture bands have no lattice creases. `p` is in lattice units.
#[inline]
pub(crate) fn value_noise(seed: u64, p: [f64; 3]) -> f32 {
    let (n, w) = cell(p);
    let s = w.map(|t| t * t * (3.0 - 2.0 * t));
    let mut v = 0.0f32;
    for corner in 0..8u32 {
        let dx = (corner & 1) as i64;
        let dy = ((corner >> 1) & 1) as i64;
        let dz = ((corner >> 2) & 1) as i64;
        let wx = if dx == 1 { s[0] } else { 1.0 - s[0] };
        let wy = if dy == 1 { s[1] } else { 1.0 - s[1] };
        let wz = if dz == 1 { s[2] } else { 1.0 - s[2] };
        v += wx * wy * wz * unit(hash3(seed, n[0] + dx, n[1] + dy, n[2] + dz) as u32);
    }
    v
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
