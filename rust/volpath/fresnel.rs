//! A smooth dielectric interface: exact unpolarised Fresnel reflectance and Snell
//! refraction. `eta` is always the ratio eta_incident / eta_transmitted.

use glam::DVec3;

/// Fresnel reflectance for a ray arriving with cosine `cos_i` (> 0) to the
/// normal; 1 under total internal reflection.
pub fn fresnel_dielectric(cos_i: f64, eta: f64) -> f64 {
    let cos_i = cos_i.clamp(0.0, 1.0);
    let sin2_t = eta * eta * (1.0 - cos_i * cos_i);
    if sin2_t >= 1.0 {
        return 1.0;
    }
    let cos_t = (1.0 - sin2_t).sqrt();
    let r_parallel = (cos_i - eta * cos_t) / (cos_i + eta * cos_t);
    let r_perpendicular = (eta * cos_i - cos_t) / (eta * cos_i + cos_t);
    0.5 * (r_parallel * r_parallel + r_perpendicular * r_perpendicular)
}

/// Refracts propagation direction `d` at a surface whose unit normal `n` faces
/// the incident side (d . n < 0); None under total internal reflection.
pub fn refract(d: DVec3, n: DVec3, eta: f64) -> Option<DVec3> {
    let cos_i = -d.dot(n);
    let sin2_t = eta * eta * (1.0 - cos_i * cos_i).max(0.0);
    if sin2_t >= 1.0 {
        return None;
    }
    let cos_t = (1.0 - sin2_t).sqrt();
    Some((eta * d + (eta * cos_i - cos_t) * n).normalize())
}

/// Mirror reflection of `d` about the plane with unit normal `n`.
pub fn reflect(d: DVec3, n: DVec3) -> DVec3 {
    d - 2.0 * d.dot(n) * n
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_values() {
        // Normal incidence: ((1 - eta) / (1 + eta))^2; eta = 1.5 -> 0.04.
        assert!((fresnel_dielectric(1.0, 1.0 / 1.5) - 0.04).abs() < 1e-12);
        assert!((fresnel_dielectric(1.0, 1.5) - 0.04).abs() < 1e-12);
        // Index matched: no reflection at any angle.
        for c in [0.01, 0.5, 1.0] {
            assert!(fresnel_dielectric(c, 1.0).abs() < 1e-15);
        }
        // Grazing incidence reflects everything; beyond the critical angle, TIR.
        assert!((fresnel_dielectric(0.0, 1.0 / 1.5) - 1.0).abs() < 1e-12);
        let critical = (1.0f64 / 1.5).asin();
        assert_eq!(fresnel_dielectric((critical + 0.01).cos(), 1.5), 1.0);
        assert!(fresnel_dielectric((critical - 0.01).cos(), 1.5) < 1.0);
        // Brewster's angle: the parallel component vanishes.
        let brewster = 1.5f64.atan();
        let f = fresnel_dielectric(brewster.cos(), 1.0 / 1.5);
        let cos_t = (1.0 - (brewster.sin() / 1.5).powi(2)).sqrt();
        let rs = ((brewster.cos() / 1.5 - cos_t) / (brewster.cos() / 1.5 + cos_t)).powi(2);
        assert!((f - 0.5 * rs).abs() < 1e-12);
    }

    #[test]
    fn snell_and_reversibility() {
        let n = DVec3::Z;
        for theta in [0.0f64, 0.3, 0.8, 1.4] {
            let d = DVec3::new(theta.sin(), 0.0, -theta.cos());
            let t = refract(d, n, 1.0 / 1.33).unwrap();
            // n1 sin(theta_i) = n2 sin(theta_t).
            assert!((theta.sin() - 1.33 * t.x).abs() < 1e-12);
            // Reversing the refracted ray retraces the incident one.
            let back = refract(-t, -n, 1.33).unwrap();
            assert!((back + d).length() < 1e-12);
        }
        assert!(refract(DVec3::new(0.9, 0.0, 0.1f64.sqrt()).normalize(), -n, 1.5).is_none());
        assert_eq!(reflect(DVec3::new(1.0, 0.0, -1.0), n), DVec3::new(1.0, 0.0, 1.0));
    }
}
