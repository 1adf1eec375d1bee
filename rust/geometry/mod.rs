//! Geometry: the triangle mesh, its loaders, BVH queries, distance bounds,
//! area sampling and procedural closed shapes.

pub mod bvh;
pub mod clearance;
pub mod load;
pub mod mesh;
pub mod procedural;
pub mod sampling;

pub use bvh::{Bvh, Hit};
pub use clearance::Clearance;
pub use mesh::{Topology, TriangleMesh};
pub use sampling::SurfaceSampler;
