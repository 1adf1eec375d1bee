//! Counter-based random streams: one independent generator per (seed, a, b),
//! so that results depend on what is computed, never on which thread or in
//! which order it runs; and the standard normals the model's z is drawn from.

use std::f32::consts::TAU;

use glam::Vec2;
use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;

/// The generator for (seed, a, b), keyed through [`mix64`].
pub fn stream(seed: u64, a: u64, b: u64) -> Pcg64Mcg {
    Pcg64Mcg::seed_from_u64(mix64(
        seed ^ a.wrapping_mul(0x9e37_79b9_7f4a_7c15) ^ b.wrapping_mul(0xd1b5_4a32_d192_ed03),
    ))
}

/// SplitMix64's finaliser: a bijective hash of 64 bits whose every output bit
/// depends on every input bit.
pub fn mix64(mut z: u64) -> u64 {
    z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    z ^ (z >> 31)
}

/// Two independent standard normals (Box-Muller) from two uniforms in [0, 1).
pub fn standard_normals(u: Vec2) -> [f32; 2] {
    let r = (-2.0 * (1.0 - u.x).ln()).sqrt();
    let phi = TAU * u.y;
    [r * phi.cos(), r * phi.sin()]
}
