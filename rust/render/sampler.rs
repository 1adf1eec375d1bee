//! Pixel samplers: where the random numbers of each camera path come from.
//!
//! `zsobol`, the default, follows pbrt-v4's ZSobolSampler (Ahmed and Wonka
//! 2020, "Screen-space blue-noise diffusion of Monte Carlo sampling error via
//! hierarchical ordering of pixels"). It takes the first two dimensions of the
//! Sobol sequence, with a fresh Owen scrambling for every dimension a path
//! asks for, and indexes them along a Morton curve over pixels and samples,
//! the index itself scrambled per dimension. The first 2^k samples of a pixel
//! then form a (0, k, 2)-net in each 2D draw (the pixel footprint, and at each
//! bounce the light sample and the lobe sample) and are stratified in each 1D
//! draw, so the direct light and the first bounces converge faster than with
//! independent numbers. Samples whose paths branch differently (glass, the
//! roulette) fall out of step in their dimension numbers past the branch, and
//! are only as good as independent there.
//!
//! One deviation: pbrt permutes the index's base-4 digits, each by a hash of
//! the digits above it, which costs a hash per digit of every number drawn.
//! Here the index's bits get the same nested (Owen) scrambling as the values,
//! by one Laine-Karras hash. Both map every aligned block of indices onto an
//! aligned block, which is what keeps each pixel's samples a net; the bitwise
//! one reaches 8 of the 24 permutations of each digit.
//!
//! What draws an unbounded count of numbers (a subsurface query, its walk)
//! takes an independent stream from [`PixelSampler::stream`]. `independent`
//! draws every number from the path's own PCG stream.

use glam::Vec2;
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;

use crate::random::{mix64, stream};

/// log2 of the samples per pixel of one index block when the count is not
/// known in advance (time-budgeted renders); past a block, each further block
/// is scrambled afresh, so every block on its own is a net.
const BLOCK_LOG2_SPP: u32 = 12;

/// Bits of an index: a pixel's Morton code and its sample's bits. Blocks
/// shrink below 2^BLOCK_LOG2_SPP on images over 1024 pixels a side; past
/// 65 536 a side, pixels 65 536 apart share their numbers.
const INDEX_BITS: u32 = 32;

/// How the paths of a render draw their random numbers.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum SamplerKind {
    /// Owen-scrambled Sobol points in Morton order (the default).
    #[default]
    ZSobol,
    /// Independent uniform numbers from a PCG stream per path.
    Independent,
}

impl SamplerKind {
    pub const ALL: [SamplerKind; 2] = [SamplerKind::ZSobol, SamplerKind::Independent];

    pub fn name(self) -> &'static str {
        match self {
            SamplerKind::ZSobol => "zsobol",
            SamplerKind::Independent => "independent",
        }
    }
}

impl std::fmt::Display for SamplerKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

parse_by_name!(SamplerKind, "sampler");

/// The sampler of one render: hands each (pixel, sample) its [`PixelSampler`].
#[derive(Clone, Copy, Debug)]
pub struct Sampler {
    kind: SamplerKind,
    seed: u64,
    /// log2 of the samples per pixel in one index block.
    log2_spp: u32,
}

impl Sampler {
    /// A sampler for a `resolution` image of `spp` samples per pixel (None:
    /// not known in advance).
    pub fn new(kind: SamplerKind, seed: u64, resolution: [u32; 2], spp: Option<u32>) -> Sampler {
        let wanted = spp.map_or(BLOCK_LOG2_SPP, |n| {
            n.max(1).checked_next_power_of_two().map_or(31, u32::trailing_zeros)
        });
        let side = resolution[0].max(resolution[1]).clamp(1, 1 << 16).next_power_of_two();
        Sampler {
            kind,
            seed,
            log2_spp: wanted.min(31).min(INDEX_BITS - 2 * side.trailing_zeros()),
        }
    }

    /// The numbers of sample `sample` of pixel `pixel`.
    pub fn start(&self, pixel: [u32; 2], sample: u32) -> PixelSampler {
        match self.kind {
            SamplerKind::Independent => PixelSampler::Independent(stream(
                self.seed,
                u64::from(pixel[1]) << 32 | u64::from(pixel[0]),
                u64::from(sample),
            )),
            SamplerKind::ZSobol => {
                let block = u64::from(sample >> self.log2_spp);
                let index = sample & ((1 << self.log2_spp) - 1);
                PixelSampler::ZSobol(ZSobol {
                    seed: mix64(self.seed ^ block.wrapping_mul(0x9e37_79b9_7f4a_7c15)),
                    morton: morton2(pixel) << self.log2_spp | index,
                    dimension: 0,
                })
            }
        }
    }
}

/// The random numbers of one camera path.
#[derive(Clone, Debug)]
pub enum PixelSampler {
    Independent(Pcg64Mcg),
    ZSobol(ZSobol),
}

impl PixelSampler {
    /// A number in [0, 1).
    pub fn get1d(&mut self) -> f32 {
        match self {
            PixelSampler::Independent(rng) => rng.random(),
            PixelSampler::ZSobol(z) => z.get1d(),
        }
    }

    /// A point in [0, 1)^2.
    pub fn get2d(&mut self) -> Vec2 {
        match self {
            PixelSampler::Independent(rng) => Vec2::new(rng.random(), rng.random()),
            PixelSampler::ZSobol(z) => z.get2d(),
        }
    }

    /// An independent stream, for a consumer of unbounded numbers.
    pub fn stream(&mut self) -> Pcg64Mcg {
        match self {
            PixelSampler::Independent(rng) => Pcg64Mcg::seed_from_u64(rng.random()),
            PixelSampler::ZSobol(z) => {
                z.dimension += 1;
                stream(z.seed, u64::from(z.morton), u64::from(z.dimension))
            }
        }
    }

    /// The sampler of branch `branch` (< 8) of a path split in several,
    /// independent of the other branches' and of this one's later numbers.
    pub fn branch(&mut self, branch: u32) -> PixelSampler {
        debug_assert!(branch < 8, "branch {branch}");
        match self {
            PixelSampler::Independent(rng) => PixelSampler::Independent(Pcg64Mcg::seed_from_u64(rng.random())),
            PixelSampler::ZSobol(z) => PixelSampler::ZSobol(ZSobol {
                // Each branch numbers its dimensions from its own 2^28.
                dimension: z.dimension + ((branch + 1) << 28),
                ..*z
            }),
        }
    }
}

/// The state of a [`PixelSampler::ZSobol`] path.
#[derive(Clone, Copy, Debug)]
pub struct ZSobol {
    seed: u64,
    /// The pixel's Morton code, then the sample's bits.
    morton: u32,
    /// Dimensions drawn so far.
    dimension: u32,
}

impl ZSobol {
    fn get1d(&mut self) -> f32 {
        self.dimension += 1;
        let bits = mix64(self.seed ^ u64::from(self.dimension));
        let index = scrambled_index(self.morton, (bits >> 32) as u32);
        unit_float(fast_owen(sobol0_reversed(index), bits as u32))
    }

    fn get2d(&mut self) -> Vec2 {
        self.dimension += 2;
        let bits = mix64(self.seed ^ u64::from(self.dimension));
        let index = scrambled_index(self.morton, mix64(bits) as u32);
        Vec2::new(
            unit_float(fast_owen(sobol0_reversed(index), bits as u32)),
            unit_float(fast_owen(sobol1_reversed(index), (bits >> 32) as u32)),
        )
    }
}

/// The Sobol index of Morton index `morton` in one dimension: its bits
/// Owen-scrambled by `seed`, each flipped by a function of the bits above it.
/// That maps every aligned block of 2^k indices onto another (so each pixel's
/// samples stay a net) while decorrelating the dimensions and the pixels.
fn scrambled_index(morton: u32, seed: u32) -> u32 {
    fast_owen(morton.reverse_bits(), seed)
}

// The two Sobol dimensions below come bit-reversed, the order that the Owen
// scrambling works in: the van der Corput sequence reversed is the index itself.

/// The first Sobol dimension (van der Corput), bit-reversed: the index.
fn sobol0_reversed(index: u32) -> u32 {
    index
}

/// The second Sobol dimension, bit-reversed: the index's bits times the
/// Pascal matrix mod 2 (primitive polynomial x + 1), through one table of
/// column sums per index byte.
fn sobol1_reversed(index: u32) -> u32 {
    SOBOL1_BYTES
        .iter()
        .enumerate()
        .fold(0, |v, (k, table)| v ^ table[((index >> (8 * k)) & 0xff) as usize])
}

/// The columns of the second Sobol dimension's generator matrix:
/// v_0 = 2^31, v_i = v_(i-1) xor (v_(i-1) >> 1).
const SOBOL1: [u32; 32] = {
    let mut m = [0u32; 32];
    m[0] = 1 << 31;
    let mut i = 1;
    while i < 32 {
        m[i] = m[i - 1] ^ (m[i - 1] >> 1);
        i += 1;
    }
    m
};

/// For index byte k and value b, the xor of the columns 8k + j of [`SOBOL1`]
/// whose bit j is set in b, bit-reversed.
static SOBOL1_BYTES: [[u32; 256]; 4] = {
    let mut t = [[0u32; 256]; 4];
    let mut k = 0;
    while k < 4 {
        let mut b = 0;
        while b < 256 {
            let mut j = 0;
            while j < 8 {
                if b & (1 << j) != 0 {
                    t[k][b] ^= SOBOL1[8 * k + j].reverse_bits();
                }
                j += 1;
            }
            b += 1;
        }
        k += 1;
    }
    t
};

/// A 32-bit fixed-point number as a float in [0, 1): its top 24 bits, which
/// an f32 holds exactly, so no point crosses into the next stratum.
fn unit_float(v: u32) -> f32 {
    (v >> 8) as f32 * (1.0 / 16_777_216.0)
}

/// Laine and Karras's hash-based Owen scrambling (as in pbrt-v4) of the
/// number whose bits reversed are `v`: each bit is flipped by a function of
/// `seed` and the bits above it, so the stratification of a net survives.
fn fast_owen(reversed: u32, seed: u32) -> u32 {
    let mut v = reversed;
    v ^= v.wrapping_mul(0x3d20_adea);
    v = v.wrapping_add(seed);
    v = v.wrapping_mul((seed >> 16) | 1);
    v ^= v.wrapping_mul(0x0552_6c56);
    v ^= v.wrapping_mul(0x53a2_2864);
    v.reverse_bits()
}

/// Interleaves the low 16 bits of x (even) and of y (odd).
fn morton2(pixel: [u32; 2]) -> u32 {
    fn spread(v: u32) -> u32 {
        let mut v = v & 0xffff;
        v = (v | (v << 8)) & 0x00ff_00ff;
        v = (v | (v << 4)) & 0x0f0f_0f0f;
        v = (v | (v << 2)) & 0x3333_3333;
        (v | (v << 1)) & 0x5555_5555
    }
    spread(pixel[0]) | spread(pixel[1]) << 1
}

#[cfg(test)]
mod tests {
    use super::*;

    fn zsobol(spp: u32) -> Sampler {
        Sampler::new(SamplerKind::ZSobol, 3, [64, 48], Some(spp))
    }

    /// Draws `n` samples of `pixel`, skipping `skip` dimensions first.
    fn points(sampler: &Sampler, pixel: [u32; 2], n: u32, skip: u32) -> Vec<Vec2> {
        (0..n)
            .map(|i| {
                let mut s = sampler.start(pixel, i);
                for _ in 0..skip {
                    s.get1d();
                }
                s.get2d()
            })
            .collect()
    }

    /// Every elementary interval of area 1/n holds exactly one of the n points.
    fn is_net(points: &[Vec2]) -> bool {
        let m = points.len().trailing_zeros();
        (0..=m).all(|k| {
            let (nx, ny) = (1usize << k, 1usize << (m - k));
            let mut count = vec![0; nx * ny];
            for p in points {
                let (i, j) = ((p.x * nx as f32) as usize, (p.y * ny as f32) as usize);
                count[j * nx + i] += 1;
            }
            count.iter().all(|&c| c == 1)
        })
    }

    #[test]
    fn the_first_two_sobol_dimensions_are_the_known_ones() {
        assert_eq!(
            &SOBOL1[..6],
            &[
                0x8000_0000,
                0xc000_0000,
                0xa000_0000,
                0xf000_0000,
                0x8800_0000,
                0xcc00_0000
            ]
        );
        // The byte tables against the matrix, column by column.
        let mut rng = Pcg64Mcg::seed_from_u64(1);
        for _ in 0..1000 {
            let index: u32 = rng.random();
            let direct = (0..32).filter(|i| index >> i & 1 == 1).fold(0, |v, i| v ^ SOBOL1[i]);
            assert_eq!(sobol1_reversed(index).reverse_bits(), direct, "index {index:#x}");
        }
        assert_eq!(morton2([0b11, 0b01]), 0b0111);
    }

    #[test]
    fn each_pixels_2d_draws_are_nets() {
        for spp in [16, 32, 64] {
            let sampler = zsobol(spp);
            for pixel in [[0, 0], [5, 9], [63, 47]] {
                for skip in [0, 1, 2, 7] {
                    let p = points(&sampler, pixel, spp, skip);
                    assert!(is_net(&p), "spp {spp} pixel {pixel:?} skip {skip}");
                }
            }
        }
    }

    #[test]
    fn a_prefix_of_a_time_budgeted_render_is_a_net() {
        // Unknown spp: 4096-sample blocks, of which a render uses a prefix.
        let sampler = Sampler::new(SamplerKind::ZSobol, 1, [400, 300], None);
        for n in [4, 16, 64] {
            assert!(is_net(&points(&sampler, [200, 100], n, 3)), "prefix {n}");
        }
        // An 8192 x 4096 image leaves 6 bits of the index to the sample:
        // blocks of 64, each scrambled afresh, each a net.
        let sampler = Sampler::new(SamplerKind::ZSobol, 1, [8192, 4096], None);
        let p: Vec<Vec2> = (64..128).map(|i| sampler.start([8000, 4000], i).get2d()).collect();
        assert!(is_net(&p));
        assert!(!is_net(
            &(32..96)
                .map(|i| sampler.start([8000, 4000], i).get2d())
                .collect::<Vec<_>>()
        ));
    }

    #[test]
    fn extreme_counts_and_sizes_stay_in_range() {
        for (resolution, spp, pixel, sample) in [
            ([1, 1], Some(u32::MAX), [0, 0], u32::MAX),
            ([70_000, 1], None, [69_999, 0], 5000),
            ([8192, 8192], Some(1 << 20), [8191, 8191], (1 << 20) - 1),
        ] {
            let mut s = Sampler::new(SamplerKind::ZSobol, 2, resolution, spp).start(pixel, sample);
            let (a, b) = (s.get1d(), s.get2d());
            assert!((0.0..1.0).contains(&a) && b.cmpge(Vec2::ZERO).all() && b.cmplt(Vec2::ONE).all());
        }
    }

    #[test]
    fn independent_points_are_not_a_net() {
        // The check above can fail: independent points fail it at once.
        let sampler = Sampler::new(SamplerKind::Independent, 3, [64, 48], Some(16));
        assert!(!is_net(&points(&sampler, [5, 9], 16, 0)));
    }

    #[test]
    fn the_numbers_are_uniform_and_the_dimensions_uncorrelated() {
        // Over 64 x 48 pixels of 4 samples, dimensions 0..12: the mean of each
        // dimension within 5 standard errors of 1/2, and the correlation of
        // consecutive dimensions within 5 standard errors of 0.
        let sampler = zsobol(4);
        let dims = 12;
        let mut values = vec![Vec::new(); dims];
        for y in 0..48 {
            for x in 0..64 {
                for i in 0..4 {
                    let mut s = sampler.start([x, y], i);
                    for v in values.iter_mut() {
                        v.push(f64::from(s.get1d()));
                    }
                }
            }
        }
        let n = values[0].len() as f64;
        for (d, v) in values.iter().enumerate() {
            assert!(v.iter().all(|&x| (0.0..1.0).contains(&x)));
            let mean = v.iter().sum::<f64>() / n;
            assert!(
                (mean - 0.5).abs() < 5.0 * (1.0 / 12.0 / n).sqrt(),
                "dimension {d}: mean {mean}"
            );
        }
        for d in 0..dims - 1 {
            let c = values[d]
                .iter()
                .zip(&values[d + 1])
                .map(|(a, b)| (a - 0.5) * (b - 0.5))
                .sum::<f64>()
                / n;
            let r = c * 12.0;
            assert!(r.abs() < 5.0 / n.sqrt(), "dimensions {d}, {}: correlation {r}", d + 1);
        }
    }

    #[test]
    fn neighbouring_pixels_and_branches_draw_different_numbers() {
        let sampler = zsobol(16);
        let a = points(&sampler, [10, 10], 16, 0);
        let b = points(&sampler, [11, 10], 16, 0);
        assert!(a.iter().zip(&b).all(|(p, q)| p != q));
        let mut s = sampler.start([10, 10], 0);
        let (mut x, mut y) = (s.branch(0), s.branch(1));
        assert_ne!(x.get2d(), y.get2d());
    }
}
