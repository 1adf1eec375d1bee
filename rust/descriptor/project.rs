//! Projection of a sampled exit point onto the mesh (section 4, "Projection").
//!
//! The network places x' near, not on, the surface. Rays from x' along +grad P
//! and -grad P find the surface; the nearer hit is the exit vertex. A sample
//! whose rays both miss is lost, which is why projection never adds energy.

use glam::Vec3;

use crate::geometry::{Bvh, Hit};

/// The nearer of the hits along +/-`gradient` from `point` within `max_distance`,
/// or None (a miss) when neither ray hits or the gradient vanishes.
pub fn project(bvh: &Bvh, point: Vec3, gradient: Vec3, max_distance: f32) -> Option<Hit> {
    let direction = gradient.try_normalize()?;
    if !point.is_finite() {
        return None;
    }
    let forward = bvh.closest_hit(point, direction, 0.0, max_distance);
    let backward = bvh.closest_hit(point, -direction, 0.0, max_distance);
    match (forward, backward) {
        (Some(f), Some(b)) => Some(if f.t <= b.t { f } else { b }),
        (f, b) => f.or(b),
    }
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
}
