//! The local polynomial shape descriptor (section 4, "Polynomial shape descriptors").
//!
//! [`poly`] is the cubic and its frame changes, [`fit`] the moving-least-squares
//! fit around one point, [`entry`] the fits at entry points that the renderer
//! makes lazily, [`precompute`] the per-vertex fits of a (mesh, sigma_n) pair
//! (`sss fit`) and the incident frame, and [`project`] the projection of a
//! sampled exit point back onto the mesh along the polynomial's gradient.

pub mod entry;
pub mod fit;
pub mod poly;
pub mod precompute;
pub mod project;

pub use entry::EntryFits;
pub use fit::{fit, fit_quality, smooth_point, Fit, FitOptions, FitQuality, PointCloud};
pub use poly::{Cubic, MIRROR, N_COEFFS};
pub use precompute::{frame_from_z, in_incident_frame, incident_frame, PrecomputeStats, VertexDescriptors};
pub use project::{project, project_local};
