//! Evaluation: the tools that measure the pipeline against its references.
//!
//! [`trace`] runs the random walk (or the model in its place) for one
//! configuration, as `sss trace`; [`stress`] is the white-furnace stability
//! sweep of every method (`sss stress`); [`agreement`] compares the learned
//! model and PT [poly] with the walk inside the mesh (`sss agree`);
//! [`throughput`] measures the inference backends (`sss bench-infer`).

pub mod agreement;
pub mod stress;
pub mod throughput;
pub mod trace;
