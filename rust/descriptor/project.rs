//! Projection of a sampled exit point onto the mesh (section 4, "Projection").
//!
//! The network places x' near, not on, the surface. Rays from x' along +grad P
//! and -grad P find the surface; the nearer hit is the exit vertex. A sample
//! whose rays both miss is lost, which is why projection never adds energy.
//! The second ray only needs to look as far as the first one's hit, so the
//! side where P says the surface is goes first.

use glam::{DMat3, DVec3, Vec3};

use super::Cubic;
use crate::geometry::{Bvh, Hit};

/// The nearer of the hits along +/-`gradient` from `point` within `max_distance`,
/// or None (a miss) when neither ray hits or the gradient vanishes. The ray
/// along +`gradient` runs first and wins a tie; the sign of `gradient`
/// changes only which ray that is.
pub fn project(bvh: &Bvh, point: Vec3, gradient: Vec3, max_distance: f32) -> Option<Hit> {
    let direction = gradient.try_normalize()?;
    if !point.is_finite() {
        return None;
    }
    let first = bvh.closest_hit(point, direction, 0.0, max_distance);
    let reach = first.as_ref().map_or(max_distance, |f| f.t);
    // Inclusive of `reach`: a hit at the same distance loses the tie.
    let second = bvh.closest_hit(point, -direction, 0.0, reach);
    match (first, second) {
        (Some(f), Some(b)) => Some(if f.t <= b.t { f } else { b }),
        (f, b) => f.or(b),
    }
}

/// [`project`] for a sample in the scaled incident frame: `local` is the
/// world point `entry + sigma_n * frame * local`, and P's gradient there is
/// taken to world space by the same frame. Where P > 0 the zero set lies
/// down the gradient, so that ray goes first.
pub fn project_local(
    bvh: &Bvh,
    entry: DVec3,
    frame: &DMat3,
    sigma_n: f64,
    poly: &Cubic,
    local: DVec3,
    max_distance: f32,
) -> Option<Hit> {
    let point = entry + sigma_n * (*frame * local);
    let gradient = *frame * poly.gradient(local);
    let towards_surface = if poly.eval(local) > 0.0 { -gradient } else { gradient };
    project(bvh, point.as_vec3(), towards_surface.as_vec3(), max_distance)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::procedural::Shape;

    #[test]
    fn nearer_hit_along_the_gradient_or_a_miss() {
        let mesh = Shape::Sphere { radius: 1.0 }.mesh(32).unwrap();
        let bvh = Bvh::new(&mesh);
        let direction = Vec3::new(0.3, -0.5, 0.8).normalize();
        // Just inside and just outside: the nearer hit is the sphere point along the radius.
        for r in [0.9f32, 1.1] {
            let hit = project(&bvh, direction * r, direction, 10.0).unwrap();
            assert!((hit.point - direction).length() < 5e-3, "r = {r}: {}", hit.point);
            // The gradient's sign does not matter: both directions are traced.
            let flipped = project(&bvh, direction * r, -direction, 10.0).unwrap();
            assert_eq!(hit.face, flipped.face);
        }
        // Outside, gradient tangent to the sphere: both rays miss.
        let tangent = direction.any_orthonormal_vector();
        assert!(project(&bvh, direction * 1.5, tangent, 10.0).is_none());
        // Beyond the maximum distance, or with a vanishing gradient: a miss.
        assert!(project(&bvh, direction * 3.0, direction, 1.0).is_none());
        assert!(project(&bvh, direction * 0.9, Vec3::ZERO, 10.0).is_none());
        assert!(project(&bvh, Vec3::NAN, direction, 10.0).is_none());
    }

    #[test]
    fn local_samples_are_placed_by_the_frame_and_sigma_n() {
        let mesh = Shape::Sphere { radius: 1.0 }.mesh(64).unwrap();
        let bvh = Bvh::new(&mesh);
        // Entry at the north pole, local z (the refracted direction) pointing down.
        let frame = DMat3::from_cols(DVec3::X, -DVec3::Y, -DVec3::Z);
        let mut plane = [0.0; crate::descriptor::N_COEFFS];
        plane[3] = 1.0; // P = z: the tangent plane, grad P = local z.
        let local = DVec3::new(0.4, 0.2, 0.3);
        let hit = project_local(&bvh, DVec3::Z, &frame, 0.5, &Cubic(plane), local, 10.0).unwrap();
        // World point (0.2, -0.1, 0.85); the rays run along world z to the sphere.
        let want = Vec3::new(0.2, -0.1, (1.0f32 - 0.05).sqrt());
        assert!((hit.point - want).length() < 2e-3, "{}", hit.point);
    }
}
