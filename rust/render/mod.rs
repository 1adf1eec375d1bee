//! The renderer: glTF scenes, a wavefront path tracer with next-event
//! estimation and MIS, and the learned BSSRDF next to its references.

pub mod gltf_scene;
pub mod scene;
pub mod scene_writer;
pub mod scenes;
