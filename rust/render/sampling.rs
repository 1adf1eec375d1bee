//! Sample warps and discrete distributions of the integrator (pbrt-v4's
//! `sampling.h` in miniature): the few the renderer needs, each with its pdf.

use std::f32::consts::{FRAC_1_PI, PI, TAU};

use glam::{Vec2, Vec3};

/// Cosine-weighted direction about +z; pdf = cos(theta) / pi (Malley's method).
pub fn cosine_hemisphere(u: Vec2) -> Vec3 {
    let r = u.x.sqrt();
    let phi = TAU * u.y;
    Vec3::new(r * phi.cos(), r * phi.sin(), (1.0 - u.x).max(0.0).sqrt())
}

pub fn cosine_hemisphere_pdf(cos_theta: f32) -> f32 {
    cos_theta.max(0.0) * FRAC_1_PI
}

/// Uniform direction on the unit sphere; pdf = 1 / (4 pi).
pub fn uniform_sphere(u: Vec2) -> Vec3 {
    let z = 1.0 - 2.0 * u.x;
    let r = (1.0 - z * z).max(0.0).sqrt();
    let phi = TAU * u.y;
    Vec3::new(r * phi.cos(), r * phi.sin(), z)
}

pub const UNIFORM_SPHERE_PDF: f32 = 0.25 * FRAC_1_PI;

/// Barycentric weights (b1, b2) of a uniform point in a triangle (pbrt-v4's
/// equal-area warp, which keeps strata compact).
pub fn uniform_triangle(u: Vec2) -> [f32; 2] {
    let (b0, b1) = if u.x < u.y {
        let b0 = u.x / 2.0;
        (b0, u.y - b0)
    } else {
        let b1 = u.y / 2.0;
        (u.x - b1, b1)
    };
    [b1, 1.0 - b0 - b1]
}

/// Veach's power heuristic (beta = 2) for two strategies with one sample each.
pub fn power_heuristic(pdf: f32, other: f32) -> f32 {
    let (a, b) = (pdf * pdf, other * other);
    if a == 0.0 {
        0.0
    } else if a.is_infinite() {
        1.0
    } else {
        a / (a + b)
    }
}

/// A piecewise-constant distribution over `n` bins, sampled by inverting its CDF.
#[derive(Clone, Debug)]
pub struct Distribution1D {
    /// Normalised cumulative weights; cdf[n] = 1.
    cdf: Vec<f32>,
    /// Normalised probabilities of the bins.
    pmf: Vec<f32>,
    /// Sum of the weights before normalisation.
    total: f64,
}

impl Distribution1D {
    /// None when no weight is positive. Negative and non-finite weights count as 0.
    pub fn new(weights: &[f32]) -> Option<Self> {
        let clean = |w: f32| if w.is_finite() && w > 0.0 { f64::from(w) } else { 0.0 };
        let total: f64 = weights.iter().map(|&w| clean(w)).sum();
        if total <= 0.0 {
            return None;
        }
        let mut running = 0.0;
        let mut cdf = Vec::with_capacity(weights.len() + 1);
        cdf.push(0.0);
        for &w in weights {
            running += clean(w);
            cdf.push((running / total) as f32);
        }
        *cdf.last_mut().expect("n + 1 entries") = 1.0;
        let pmf = weights.iter().map(|&w| (clean(w) / total) as f32).collect();
        Some(Distribution1D { cdf, pmf, total })
    }

    pub fn total(&self) -> f64 {
        self.total
    }

    pub fn pmf(&self, index: usize) -> f32 {
        self.pmf[index]
    }

    /// A bin with probability pmf(bin), and `u` remapped to [0, 1) within it.
    pub fn sample(&self, u: f32) -> (usize, f32) {
        // The last bin whose cdf start is <= u, skipping empty bins.
        let i = self.cdf.partition_point(|&c| c <= u).clamp(1, self.pmf.len()) - 1;
        let i = (i..self.pmf.len())
            .find(|&j| self.pmf[j] > 0.0)
            .or_else(|| (0..i).rev().find(|&j| self.pmf[j] > 0.0))
            .expect("a positive bin exists");
        let remapped = ((u - self.cdf[i]) / self.pmf[i]).clamp(0.0, 1.0 - f32::EPSILON);
        (i, remapped)
    }
}

/// A piecewise-constant density on [0, 1)^2 over a `width` x `height` grid:
/// a marginal over rows, then a conditional within the row.
#[derive(Clone, Debug)]
pub struct Distribution2D {
    rows: Vec<Option<Distribution1D>>,
    marginal: Distribution1D,
    width: usize,
    height: usize,
}

impl Distribution2D {
    /// Row-major weights; None when none is positive.
    pub fn new(weights: &[f32], width: usize, height: usize) -> Option<Self> {
        let rows: Vec<Option<Distribution1D>> = weights.chunks_exact(width).map(Distribution1D::new).collect();
        let row_weights: Vec<f32> = rows
            .iter()
            .map(|r| r.as_ref().map_or(0.0, |d| d.total() as f32))
            .collect();
        let marginal = Distribution1D::new(&row_weights)?;
        Some(Distribution2D {
            rows,
            marginal,
            width,
            height,
        })
    }

    /// Sum of all weights before normalisation.
    pub fn total(&self) -> f64 {
        self.marginal.total()
    }

    /// A point in [0, 1)^2 and its density.
    pub fn sample(&self, u: Vec2) -> (Vec2, f32) {
        let (row, v) = self.marginal.sample(u.y);
        let conditional = self.rows[row].as_ref().expect("sampled rows have weight");
        let (column, w) = conditional.sample(u.x);
        let point = Vec2::new(
            (column as f32 + w) / self.width as f32,
            (row as f32 + v) / self.height as f32,
        );
        let pdf = self.marginal.pmf(row) * conditional.pmf(column) * (self.width * self.height) as f32;
        (point, pdf)
    }

    /// The density at `p` in [0, 1)^2.
    pub fn pdf(&self, p: Vec2) -> f32 {
        let column = ((p.x * self.width as f32) as usize).min(self.width - 1);
        let row = ((p.y * self.height as f32) as usize).min(self.height - 1);
        match &self.rows[row] {
            Some(conditional) => self.marginal.pmf(row) * conditional.pmf(column) * (self.width * self.height) as f32,
            None => 0.0,
        }
    }
}

/// Equirectangular map coordinates of a unit direction (y up, u = 0 at -z).
pub fn direction_to_equirect(d: Vec3) -> Vec2 {
    let u = 0.5 + d.x.atan2(-d.z) / TAU;
    let v = d.y.clamp(-1.0, 1.0).acos() / PI;
    Vec2::new(u.rem_euclid(1.0), v)
}

/// The inverse of [`direction_to_equirect`], with sin(theta) for the Jacobian.
pub fn equirect_to_direction(p: Vec2) -> (Vec3, f32) {
    let theta = PI * p.y;
    let phi = TAU * (p.x - 0.5);
    let sin_theta = theta.sin();
    (
        Vec3::new(sin_theta * phi.sin(), theta.cos(), -sin_theta * phi.cos()),
        sin_theta,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn discrete_sampling_follows_the_weights() {
        let d = Distribution1D::new(&[1.0, 0.0, 3.0, f32::NAN]).unwrap();
        let mut counts = [0usize; 4];
        let n = 40_000;
        for i in 0..n {
            let (bin, u) = d.sample((i as f32 + 0.5) / n as f32);
            assert!((0.0..1.0).contains(&u));
            counts[bin] += 1;
        }
        assert_eq!(counts[1] + counts[3], 0);
        assert!((counts[0] as f32 / n as f32 - 0.25).abs() < 1e-3, "{counts:?}");
        assert!(Distribution1D::new(&[0.0, -1.0]).is_none());
    }

    #[test]
    fn two_d_density_integrates_to_one_and_matches_samples() {
        let (w, h) = (8, 4);
        let weights: Vec<f32> = (0..w * h).map(|i| ((i * 7) % 5) as f32).collect();
        let d = Distribution2D::new(&weights, w, h).unwrap();
        let mut integral = 0.0;
        for j in 0..h {
            for i in 0..w {
                integral += d.pdf(Vec2::new((i as f32 + 0.5) / w as f32, (j as f32 + 0.5) / h as f32));
            }
        }
        assert!((integral / (w * h) as f32 - 1.0).abs() < 1e-5);
        for k in 0..100 {
            let u = Vec2::new((k as f32 * 0.618_034).fract(), (k as f32 * 0.414_214).fract());
            let (p, pdf) = d.sample(u);
            assert!((pdf - d.pdf(p)).abs() < 1e-4 * pdf.max(1.0), "{p} {pdf}");
        }
    }

    #[test]
    fn equirect_round_trip() {
        for d in [Vec3::Y, -Vec3::Z, Vec3::new(0.3, -0.5, 0.8).normalize(), Vec3::X] {
            let (back, _) = equirect_to_direction(direction_to_equirect(d));
            assert!((back - d).length() < 1e-5, "{d} {back}");
        }
    }

    #[test]
    fn warps_stay_on_their_domains() {
        for k in 0..64 {
            let u = Vec2::new((k as f32 * 0.618_034).fract(), (k as f32 * 0.414_214).fract());
            assert!((uniform_sphere(u).length() - 1.0).abs() < 1e-5);
            let c = cosine_hemisphere(u);
            assert!((c.length() - 1.0).abs() < 1e-5 && c.z >= 0.0);
            let [b1, b2] = uniform_triangle(u);
            assert!(b1 >= 0.0 && b2 >= 0.0 && b1 + b2 <= 1.0 + 1e-6);
        }
        assert_eq!(power_heuristic(0.0, 1.0), 0.0);
        assert_eq!(power_heuristic(f32::INFINITY, 1.0), 1.0);
        assert!((power_heuristic(1.0, 1.0) - 0.5).abs() < 1e-7);
    }
}
