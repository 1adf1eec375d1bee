//! The volumetric random walk: the ground truth of the whole project.
//!
//! One medium core ([`walk`]) runs inside any [`Boundary`]: the zero level set
//! of a local cubic ([`PolyBoundary`], the training target of section 4,
//! "Polynomial path tracer") or a closed triangle mesh ([`MeshBoundary`], the
//! reference). [`fresnel`] is the smooth dielectric interface, [`phase`] the
//! Henyey-Greenstein phase function.

pub mod boundary;
pub mod fresnel;
pub mod phase;
pub mod walk;

pub use boundary::{Boundary, BoundaryHit, Flight, MeshBoundary, PolyBoundary};
pub use walk::{trace_path, PathOutcome, WalkMedium, MAX_BOUNCES};
