//! The volumetric random walk: the ground truth of the whole project.
//!
//! One medium core ([`walk`]) runs inside any [`Boundary`]: the zero level set
//! of a local cubic ([`PolyBoundary`], the training target of section 4,
//! "Polynomial path tracer") or a closed triangle mesh ([`MeshBoundary`], the
//! reference). [`interface`] is the dielectric boundary, smooth ([`fresnel`])
//! or rough ([`microfacet`]); [`phase`] is the Henyey-Greenstein phase function.

pub mod boundary;
pub mod fresnel;
pub mod interface;
pub mod microfacet;
pub mod phase;
pub mod walk;

pub use boundary::{Boundary, BoundaryHit, Flight, MeshBoundary, PolyBoundary};
pub use interface::{Crossing, Interface};
pub use walk::{trace_path, PathOutcome, WalkMedium, MAX_BOUNCES};
