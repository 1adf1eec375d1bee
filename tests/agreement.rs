//! The agreement suite as a test: on a sphere cut coarsely (6 sigma_n per
//! edge) and finely (0.7), PT [poly], the learned model and `auto` stay within 3% of
//! the walk inside the mesh in the white furnace, at samples enough that one
//! standard error of the difference is under 1%. The renders are seeded, so
//! the result is the same on every run of the same code.

use std::path::PathBuf;

use sss::eval::agreement::{run, suite};
use sss::inference::ModelSource;
use sss::render::Method;

/// Largest relative deviation from `volpath` that passes.
const TOLERANCE: f64 = 0.03;

#[test]
fn reduced_suite_agrees_with_the_walk_in_the_mesh() {
    let model = ModelSource::Dir(PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("models"));
    let cells = suite(true);
    let coarse_and_fine = cells.iter().filter_map(|c| c.resolution).collect::<Vec<_>>();
    assert_eq!(coarse_and_fine, [8, 72]);
    for cell in &cells {
        let report = run(cell, 1024, &model, rayon::current_num_threads()).unwrap();
        for method in [Method::VolpathPoly, Method::Learned, Method::Auto] {
            let (deviation, se) = report.deviation(method).unwrap();
            eprintln!(
                "{} r={:?} ({:.2} sigma_n per edge) {method}: {:+.2}% +- {:.2}",
                cell.shape.name(),
                cell.resolution,
                report.cell.edge_sigma_n,
                100.0 * deviation,
                100.0 * se
            );
            assert!(se < 0.01, "{method}: standard error {se} resolves no 1% bias");
            assert!(
                deviation.abs() <= TOLERANCE,
                "{} at {:.2} sigma_n per edge, {method}: {:+.2}% from volpath",
                cell.shape.name(),
                report.cell.edge_sigma_n,
                100.0 * deviation
            );
        }
    }
}
