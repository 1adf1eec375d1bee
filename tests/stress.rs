//! The stress suite as a test: the reduced sweep for every method has no
//! non-finite value and no energy gain, and the furnace check flags a film
//! that does gain energy (so the first test can fail).

use std::path::PathBuf;

use glam::Vec3;
use sss::eval::stress::{confirmed, furnace_check, run_cell, sweep, Summary, GAIN_SIGMAS};
use sss::inference::ModelSource;
use sss::render::Method;

fn model_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("models")
}

#[test]
fn reduced_sweep_is_finite_without_energy_gain() {
    let cells = sweep(true);
    assert!((20..=30).contains(&cells.len()), "{} cells", cells.len());
    let mut reports = Vec::new();
    for cell in &cells {
        for method in Method::ALL {
            let report = run_cell(cell, method, cell.spp(method), &ModelSource::Dir(model_dir())).unwrap();
            assert!(report.spp >= 2, "per-pixel standard errors need two passes");
            if !report.passed() {
                eprintln!("FAIL {cell:?} {method}: {report:?}");
            }
            reports.push(report);
        }
    }
    let summary = Summary::new(&reports);
    eprintln!("{}", summary.line());
    // The diagnostics exist where they should.
    for r in &reports {
        // `auto` fits only the media it may give to the model.
        match r.method {
            "learned" | "volpath-poly" => assert!(r.condition.is_some(), "{}: condition", r.method),
            "volpath" | "volpath-diffuse" => assert!(r.condition.is_none(), "{}: condition", r.method),
            _ => {}
        }
        assert!(r.miss_rate.is_none_or(|m| (0.0..=1.0).contains(&m)), "{}", r.method);
        assert!(!r.clamped || r.method == "learned", "{}: clamped", r.method);
    }
    assert!(
        reports.iter().any(|r| r.clamped),
        "g = 0.99 and eta = 2 are outside the training range"
    );
    assert_eq!(summary.non_finite, 0, "{}", summary.line());
    assert_eq!(summary.energy_gains, 0, "{}", summary.line());
}

/// A synthetic furnace image: 36 pixels at `value` with standard error `se`.
fn film(value: f32, se: f32) -> (Vec<Vec3>, Vec<Vec3>) {
    (vec![Vec3::splat(value); 36], vec![Vec3::splat(se); 36])
}

#[test]
fn furnace_check_flags_gains_and_non_finite_pixels() {
    // At the bound, or one pixel above it within noise: no gain.
    let (p, e) = film(1.0, 0.0);
    assert_eq!(furnace_check(&p, &e, 1.0).energy_gains, 0);
    let (mut p, e) = film(0.9, 0.01);
    p[3] = Vec3::splat(1.02);
    let check = furnace_check(&p, &e, 1.0);
    assert_eq!(check.energy_gains, 0, "{check:?}");
    // Every pixel 2 sigma above: no single pixel is a gain, but the image mean
    // (36 pixels: 12 sigma) is, once per channel.
    let (p, e) = film(1.02, 0.01);
    let check = furnace_check(&p, &e, 1.0);
    assert_eq!(check.energy_gains, 3, "{check:?}");
    assert_eq!(check.mean, f64::from(1.02f32));
    // One pixel far above: that pixel's three channels.
    let (mut p, e) = film(0.9, 0.01);
    p[7] = Vec3::splat(1.0 + 0.01 * (GAIN_SIGMAS as f32 + 1.0) + 0.002);
    let check = furnace_check(&p, &e, 1.0);
    assert_eq!(check.energy_gains, 3, "{check:?}");
    assert!(check.max_pixel > 1.0);
    // A film of pixels well above 1 everywhere: every pixel channel plus the means.
    let (p, e) = film(1.5, 0.01);
    assert_eq!(furnace_check(&p, &e, 1.0).energy_gains, 36 * 3 + 3);
    // NaN and Inf pixels, and an infinite standard error, are counted, not averaged.
    let (mut p, mut e) = film(0.5, 0.01);
    p[0].x = f32::NAN;
    p[1].y = f32::INFINITY;
    e[2].z = f32::INFINITY;
    let check = furnace_check(&p, &e, 1.0);
    assert_eq!(check.non_finite, 3);
    assert_eq!(check.energy_gains, 0);
    assert_eq!(check.mean, f64::from(0.5f32));
}

/// A flagged run is judged by its confirming render: a chance gain that the
/// second render does not show is dropped (with the first count kept), a real
/// one persists, and a clean first render, or one with a NaN, is never re-rendered.
#[test]
fn gains_count_only_when_a_second_render_confirms_them() {
    let clean = || furnace_check(&film(0.9, 0.01).0, &film(0.9, 0.01).1, 1.0);
    let (mut p, e) = film(0.9, 0.01);
    p[7] = Vec3::splat(1.2);
    let gain = furnace_check(&p, &e, 1.0);
    assert_eq!(gain.energy_gains, 3);

    let (check, run, first) = confirmed(gain, "first", || Ok((clean(), "again"))).unwrap();
    assert_eq!((check.energy_gains, run, first), (0, "again", Some(3)));
    let (check, run, first) = confirmed(gain, "first", || Ok((gain, "again"))).unwrap();
    assert_eq!((check.energy_gains, run, first), (3, "again", Some(3)));
    let (check, run, first) = confirmed(clean(), "first", || -> sss::Result<_> { panic!("re-rendered") }).unwrap();
    assert_eq!((check.energy_gains, run, first), (0, "first", None));
    // A gain beside a NaN pixel: the run fails as it is, not on a second render.
    p[0].x = f32::NAN;
    let broken = furnace_check(&p, &e, 1.0);
    assert_eq!((broken.energy_gains, broken.non_finite), (3, 1));
    let (check, run, first) = confirmed(broken, "first", || -> sss::Result<_> { panic!("re-rendered") }).unwrap();
    assert_eq!((check.non_finite, run, first), (1, "first", None));
}
