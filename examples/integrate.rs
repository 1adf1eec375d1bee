//! How another renderer uses the library and the shipped model.
//!
//! At a subsurface entry the renderer needs exit points and the fraction of
//! light that leaves the medium. With this crate that is four steps:
//!
//! 1. once per mesh and medium: the kernel size sigma_n of the medium
//!    (Eqs. 12-16) and the point cloud the descriptors are fitted to
//!    ([`EntryFits::new`]);
//! 2. once per program: the model folder ([`ModelFiles`]) and a backend
//!    ([`NativeBackend`] here; `inference::load` picks ONNX Runtime where it
//!    is installed);
//! 3. per entry: the descriptor fitted there ([`EntryFits::at`], one batch of
//!    entries at a time), in the incident frame ([`in_incident_frame`]), and
//!    one [`Ask`] per exit sample, answered in one batch by [`ask::answer`];
//! 4. per exit: the projection onto the mesh along +/-grad P
//!    ([`project_local`]); the exit's weight is 1 - absorption.
//!
//!     cargo run --release --example integrate [-- MODEL_DIR]
//!
//! prints one line per exit sample and a summary; `cargo test --release`
//! runs its test, which checks that output.

use std::path::Path;

use glam::{DVec3, Vec3};
use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;
use sss::descriptor::{in_incident_frame, project_local, smooth_point, EntryFits, FitOptions};
use sss::geometry::procedural::Shape;
use sss::geometry::Bvh;
use sss::inference::ask::{self, Ask};
use sss::inference::{ModelFiles, NativeBackend};
use sss::medium::Medium;

/// Exit samples drawn at the entry.
const SAMPLES: usize = 256;
/// Coefficients beyond the training split's mean +/- this many std are clamped
/// (the renderer's `TRAINING_SIGMAS`).
const TRAINING_SIGMAS: f64 = 8.0;

/// One exit sample: the point on the mesh (None: the projection missed, the
/// sample is lost) and the absorption probability the model gave its query.
struct Exit {
    point: Option<Vec3>,
    absorption: f32,
}

/// What the example computes: the entry, the kernel size and the exits.
struct Report {
    entry: DVec3,
    sigma_n: f64,
    exits: Vec<Exit>,
}

fn run(model_dir: &Path) -> sss::Result<Report> {
    // 1. A closed mesh and its medium (sigma_t in inverse scene units).
    let mesh = Shape::Sphere { radius: 1.0 }.mesh(32)?;
    let bvh = Bvh::new(&mesh);
    let (g, eta) = (0.5, 1.33);
    let medium = Medium::new(20.0, 0.95, g)?;
    let sigma_n = medium.sigma_n();
    let descriptors = EntryFits::new(&mesh, sigma_n, &FitOptions::PAPER, 1)?;

    // 2. The model and its training range.
    let files = ModelFiles::open(model_dir)?;
    let range = files.training_range(TRAINING_SIGMAS);
    let mut model = NativeBackend::new(&files)?;

    // 3. An entry: the centre of face 0, light refracted straight in.
    let face = 0;
    let entry = smooth_point(&mesh, face, [1.0 / 3.0, 1.0 / 3.0]);
    let normal = mesh.face_normal(face as usize).as_dvec3();
    let world = descriptors.at(&[(entry, normal)])?[0];
    let (frame, poly) = in_incident_frame(&world, -normal);
    let material = [medium.effective_albedo() as f32, g as f32, (2.0 * (eta - 1.25)) as f32];
    let mut rng = Pcg64Mcg::seed_from_u64(7);
    let asks: Vec<Ask> = (0..SAMPLES).map(|_| Ask::draw(poly, material, &mut rng)).collect();
    let answers = ask::answer(&mut model, &asks, Some(&range))?;

    // 4. Each exit onto the mesh.
    let (lo, hi) = mesh.bounds();
    let max_distance = (hi - lo).length();
    let exits = answers
        .local
        .iter()
        .zip(&answers.absorption)
        .map(|(&local, &absorption)| Exit {
            point: project_local(&bvh, entry, &frame, sigma_n, &poly, local, max_distance).map(|hit| hit.point),
            absorption,
        })
        .collect();
    Ok(Report { entry, sigma_n, exits })
}

fn main() -> sss::Result<()> {
    let model_dir = std::env::args().nth(1).unwrap_or_else(|| "models".to_string());
    let report = run(Path::new(&model_dir))?;
    let e = report.entry;
    println!("entry {:.6} {:.6} {:.6} sigma_n {:.6}", e.x, e.y, e.z, report.sigma_n);
    for exit in &report.exits {
        match exit.point {
            Some(p) => println!(
                "exit {:.6} {:.6} {:.6} absorption {:.6}",
                p.x, p.y, p.z, exit.absorption
            ),
            None => println!("miss absorption {:.6}", exit.absorption),
        }
    }
    let hits: Vec<f64> = report
        .exits
        .iter()
        .filter_map(|x| x.point)
        .map(|p| (p.as_dvec3() - e).length() / report.sigma_n)
        .collect();
    println!(
        "summary samples {} hits {} mean distance {:.3} sigma_n",
        report.exits.len(),
        hits.len(),
        hits.iter().sum::<f64>() / hits.len().max(1) as f64
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The shipped model at an entry of a unit sphere: exits on the sphere,
    /// near the entry in units of sigma_n, few lost, absorption a probability.
    #[test]
    fn exits_lie_on_the_mesh_near_the_entry() {
        let report = run(&Path::new(env!("CARGO_MANIFEST_DIR")).join("models")).unwrap();
        assert_eq!(report.exits.len(), SAMPLES);
        // One absorption per entry, or two: half the samples ask about the
        // mirror image, whose answer the networks learned separately.
        let absorption: Vec<f32> = report.exits.iter().map(|x| x.absorption).collect();
        assert!(
            absorption.iter().all(|a| (0.0..=1.0).contains(a)),
            "absorption outside [0, 1]"
        );
        let (lo, hi) = absorption
            .iter()
            .fold((1.0f32, 0.0f32), |(lo, hi), &a| (lo.min(a), hi.max(a)));
        assert!(hi - lo < 0.1, "absorption from {lo} to {hi} at one entry");
        let points: Vec<DVec3> = report
            .exits
            .iter()
            .filter_map(|x| x.point)
            .map(|p| p.as_dvec3())
            .collect();
        assert!(
            points.len() >= SAMPLES * 9 / 10,
            "{} of {SAMPLES} exits projected",
            points.len()
        );
        let mut distances: Vec<f64> = points
            .iter()
            .map(|p| {
                assert!(p.is_finite(), "exit {p}");
                assert!((p.length() - 1.0).abs() < 0.01, "exit {p} is off the unit sphere");
                (*p - report.entry).length() / report.sigma_n
            })
            .collect();
        distances.sort_by(f64::total_cmp);
        let median = distances[distances.len() / 2];
        assert!(median > 0.05 && median < 5.0, "median exit distance {median} sigma_n");
    }
}
