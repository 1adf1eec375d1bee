//! Geometry: the triangle mesh, its loaders, BVH queries, distance bounds,
//! area sampling, procedural closed shapes and tangent frames.

pub mod bvh;
pub mod clearance;
pub mod load;
pub mod mesh;
pub mod procedural;
pub mod sampling;
pub mod tangents;

pub use bvh::{Bvh, Hit};
pub use clearance::Clearance;
pub use mesh::{Topology, TriangleMesh};
pub use sampling::SurfaceSampler;
