//! The two boundaries a random walk runs inside.
//!
//! Both answer one question, "leaving from `origin` strictly inside, along unit
//! `d`, where within `t_max` is the boundary first crossed?", and hand back a
//! point strictly inside from which the walk continues after an internal
//! reflection, so that no ray starts on the surface it just hit.

use glam::DVec3;

use crate::descriptor::Cubic;
use crate::error::{Error, Result};
use crate::geometry::{Bvh, Clearance, TriangleMesh};

/// A crossing of the boundary from inside.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BoundaryHit {
    pub t: f64,
    /// The crossing point on the surface.
    pub point: DVec3,
    /// Unit outward normal at `point`.
    pub normal: DVec3,
    /// A point strictly inside near `point`, where a reflected ray restarts.
    pub inside: DVec3,
}

/// The result of a free flight of length `t_max` from inside.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Flight {
    /// The ray reaches the boundary first.
    Crossing(BoundaryHit),
    /// The ray stays inside; the walk scatters this far along it (at most
    /// `t_max`, shortened by the boundary so the vertex stays strictly inside).
    Inside(f64),
    /// The ray was found to be outside already: only possible for broken
    /// geometry or lost precision, and counted, never hidden.
    Leaked,
}

/// What the random walk needs of a boundary.
pub trait Boundary {
    /// The fate of the ray from `origin` (inside) along unit `d` over a
    /// free flight of `t_max`.
    fn exit(&self, origin: DVec3, d: DVec3, t_max: f64) -> Flight;
}

/// Ray-march step of the polynomial intersection, in units of sigma_n. A sign
/// change of P is found whenever the ray spends more than one step outside, so
/// features down to ~2 steps = 0.04 sigma_n thick are resolved; the data
/// generator keeps shapes at least one sigma_n across (thin necks ~0.1 sigma_n).
pub const MARCH_STEP: f64 = 0.02;

/// The medium {P < 0} of a cubic in its own (scaled local) coordinates.
#[derive(Clone, Copy, Debug)]
pub struct PolyBoundary {
    pub poly: Cubic,
}

impl PolyBoundary {
    /// Bisection/Newton on [a, b] with P(a) < 0 <= P(b): the root, and an inside point.
    fn refine(&self, origin: DVec3, d: DVec3, mut a: f64, mut b: f64) -> (f64, DVec3) {
        let mut t = 0.5 * (a + b);
        for _ in 0..64 {
            let p = origin + d * t;
            let value = self.poly.eval(p);
            if value < 0.0 {
                a = t;
            } else {
                b = t;
            }
            if b - a < 1e-12 * (1.0 + b) || value == 0.0 {
                break;
            }
            let slope = self.poly.gradient(p).dot(d);
            let newton = t - value / slope;
            t = if newton > a && newton < b {
                newton
            } else {
                0.5 * (a + b)
            };
        }
        // Newton converging from outside shrinks only b; pull a up to just
        // below the root so that a reflected ray restarts where it hit.
        let probe = b - 1e-9 * (1.0 + b);
        if probe > a && self.poly.eval(origin + d * probe) < 0.0 {
            a = probe;
        }
        (b, origin + d * a)
    }
}

impl Boundary for PolyBoundary {
    fn exit(&self, origin: DVec3, d: DVec3, t_max: f64) -> Flight {
        // Strictly inside, or exactly on P = 0 heading in (the entry point of
        // the polynomial tracer, where c_1 = 0 makes P(0) = 0).
        let value = self.poly.eval(origin);
        if value > 0.0 || (value == 0.0 && self.poly.gradient(origin).dot(d) >= 0.0) {
            return Flight::Leaked;
        }
        let mut t_prev = 0.0;
        while t_prev < t_max {
            let t = (t_prev + MARCH_STEP).min(t_max);
            if self.poly.eval(origin + d * t) >= 0.0 {
                let (t_hit, inside) = self.refine(origin, d, t_prev, t);
                let point = origin + d * t_hit;
                let gradient = self.poly.gradient(point);
                // A vanishing gradient (a singular point of the zero set) has no
                // normal; the ray direction is the only outward direction known.
                let normal = gradient.try_normalize().unwrap_or(d);
                return Flight::Crossing(BoundaryHit {
                    t: t_hit,
                    point,
                    normal,
                    inside,
                });
            }
            t_prev = t;
        }
        // P < 0 at t_max itself (the last march sample), so the vertex is inside.
        Flight::Inside(t_max)
    }
}

/// The inside of a closed, consistently outward-oriented triangle mesh.
pub struct MeshBoundary<'a> {
    mesh: &'a TriangleMesh,
    bvh: &'a Bvh,
    /// Where known, flights shorter than the clearance skip the BVH.
    clearance: Option<&'a Clearance>,
    /// Offset from a hit point into the medium ([`MeshBoundary::new`]).
    epsilon: f64,
}

/// Ray/triangle results carry f32 error relative to the vertex magnitudes
/// (~6e-8 of the largest coordinate): no offset may be smaller than this
/// share of them.
const OFFSET_FLOOR: f64 = 1e-6;
/// Nor larger than this share, a wide margin where the medium allows it.
const OFFSET_CEILING: f64 = 1e-5;
/// The offset as a share of the mean free path, where the two above allow:
/// every vertex it moves is moved by this little of a flight. A fixed share of
/// the mesh instead (the ceiling alone) made the walk absorb too much once the
/// mean free path came near it: -10% reflected at sigma_t R = 1e4, all of it
/// lost at 3e5.
const OFFSET_FREE_PATHS: f64 = 1e-3;

/// Most sigma_t times a mesh's largest coordinate that the walk inside it
/// resolves: beyond it the offset's floor is over 2% of a mean free path.
pub const MAX_OPTICAL_EXTENT: f64 = 0.02 / OFFSET_FLOOR;

fn magnitude((lo, hi): (glam::Vec3, glam::Vec3)) -> f64 {
    f64::from(lo.abs().max(hi.abs()).max_element())
}

impl<'a> MeshBoundary<'a> {
    /// Refuses a medium whose mean free path is too short for `mesh`'s f32
    /// coordinates ([`MAX_OPTICAL_EXTENT`]), where the walk would lose light.
    pub fn check_resolves(mesh: &TriangleMesh, sigma_t: f64) -> Result<()> {
        let extent = sigma_t * magnitude(mesh.bounds());
        if extent > MAX_OPTICAL_EXTENT {
            return Err(Error::Other(format!(
                "{}: sigma_t {sigma_t} times its largest coordinate is {extent:.3e}, past the {MAX_OPTICAL_EXTENT:.0e} \
                 that its f32 geometry resolves: express the scene in larger units (a smaller sigma_t)",
                mesh.name
            )));
        }
        Ok(())
    }

    /// The boundary of a medium of extinction `sigma_t` inside `mesh`.
    pub fn new(mesh: &'a TriangleMesh, bvh: &'a Bvh, sigma_t: f64) -> Self {
        let magnitude = magnitude(bvh.bounds());
        MeshBoundary {
            mesh,
            bvh,
            clearance: None,
            epsilon: (OFFSET_FREE_PATHS / sigma_t).clamp(OFFSET_FLOOR * magnitude, OFFSET_CEILING * magnitude),
        }
    }

    /// The same boundary, skipping the ray query of flights that `clearance`
    /// (of the same mesh) shows cannot reach the surface: the same walk, faster.
    pub fn with_clearance(self, clearance: &'a Clearance) -> Self {
        MeshBoundary {
            clearance: Some(clearance),
            ..self
        }
    }

    /// Where a ray entering at `point` (on the surface, outward normal `n`) starts.
    pub fn entry_point(&self, point: DVec3, n: DVec3) -> DVec3 {
        point - n * self.epsilon
    }
}

impl Boundary for MeshBoundary<'_> {
    fn exit(&self, origin: DVec3, d: DVec3, t_max: f64) -> Flight {
        if self.clearance.is_some_and(|c| t_max + self.epsilon < c.at(origin)) {
            return Flight::Inside(t_max);
        }
        // Look epsilon past the flight: a vertex closer than that to the surface
        // would start its next ray within f32 error of it.
        let limit = (t_max + self.epsilon).min(f64::from(f32::MAX)) as f32;
        let Some(hit) = self.bvh.closest_hit(origin.as_vec3(), d.as_vec3(), 0.0, limit) else {
            return if t_max.is_finite() {
                Flight::Inside(t_max)
            } else {
                Flight::Leaked
            };
        };
        let normal = self.mesh.face_normal(hit.face as usize).as_dvec3();
        if normal.dot(d) <= 0.0 {
            // First surface seen from its front: the ray was outside.
            return Flight::Leaked;
        }
        let t = f64::from(hit.t);
        if t > t_max {
            return Flight::Inside((t - self.epsilon).max(0.0));
        }
        let point = origin + d * t;
        Flight::Crossing(BoundaryHit {
            t,
            point,
            normal,
            inside: point - normal * self.epsilon,
        })
    }
}
