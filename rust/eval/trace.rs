//! A tracing experiment: a shape, a boundary, a medium and a beam, run for N
//! paths and tallied. `sss trace` and the tracer's tests share this code, so
//! what a user inspects is what is tested.

use std::time::Instant;

use glam::{DMat3, DVec3};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;
use rayon::prelude::*;

use crate::descriptor::fit::{fit_or_plane, FitOptions, PointCloud};
use crate::descriptor::{incident_frame, Cubic};
use crate::error::{Error, Result};
use crate::geometry::procedural::Shape;
use crate::geometry::{Bvh, SurfaceSampler, TriangleMesh};
use crate::medium::Medium;
use crate::volpath::walk::enter;
use crate::volpath::{trace_path, MeshBoundary, PathOutcome, PolyBoundary, WalkMedium};

/// What the light enters. Slab and sphere have their top point at the origin
/// with outward normal +z; the slab spans -thickness < z < 0.
pub enum TraceShape {
    /// An infinite slab: exact as the polynomial z (z + T) / T, and a box of
    /// half-width [`SLAB_HALF_WIDTH`] thicknesses as a mesh.
    Slab { thickness: f64 },
    /// A sphere centred at (0, 0, -R): exact as the quadric (|p - c|^2 - R^2) / 2R.
    Sphere { radius: f64 },
    /// A closed mesh; as a polynomial, the descriptor fitted at each entry point.
    Mesh(TriangleMesh),
}

/// Half-width of the slab's box mesh, in slab thicknesses: wide enough that a
/// negligible fraction of paths reaches the sides (reported as `side_exits`).
pub const SLAB_HALF_WIDTH: f64 = 50.0;

/// Which boundary the walk runs inside.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BoundaryKind {
    Poly,
    Mesh,
}

/// A collimated beam at `theta` radians from -z (in the xz-plane), entering at
/// the shape's top point or uniformly by area over the beam-facing surface
/// (for the slab: its top face).
#[derive(Clone, Copy, Debug)]
pub struct Incidence {
    pub theta: f64,
    pub uniform: bool,
}

impl Incidence {
    pub fn direction(&self) -> DVec3 {
        DVec3::new(self.theta.sin(), 0.0, -self.theta.cos())
    }
}

pub struct TraceConfig {
    pub shape: TraceShape,
    pub boundary: BoundaryKind,
    pub medium: Medium,
    pub eta: f64,
    pub incidence: Incidence,
    pub paths: usize,
    pub seed: u64,
    /// Tessellation of the slab and sphere meshes.
    pub resolution: u32,
}

/// One recorded exit, in world space.
#[derive(Clone, Copy, Debug)]
pub struct ExitRecord {
    pub entry: DVec3,
    pub position: DVec3,
    pub direction: DVec3,
    pub bounces: u32,
}

/// Counts over all paths. Every path lands in exactly one of reflected,
/// transmitted, absorbed, unscattered, capped, leaked.
#[derive(Clone, Debug, Default)]
pub struct TraceStats {
    pub paths: usize,
    pub reflected: usize,
    pub transmitted: usize,
    pub absorbed: usize,
    pub unscattered: usize,
    pub capped: usize,
    pub leaked: usize,
    /// Slab mesh only: exits through the box's sides (also counted by height).
    pub side_exits: usize,
    /// Entries skipped because the beam met the back of the (exact or fitted) polynomial.
    pub rejected_entries: usize,
    /// Scattering vertices summed over all paths.
    pub bounces: u64,
    pub exits: Vec<ExitRecord>,
    pub seconds: f64,
}

impl TraceStats {
    /// Fraction of paths and its standard error sqrt(p (1 - p) / N).
    pub fn fraction(&self, count: usize) -> (f64, f64) {
        let n = self.paths.max(1) as f64;
        let p = count as f64 / n;
        (p, (p * (1.0 - p) / n).sqrt())
    }

    pub fn mean_bounces(&self) -> f64 {
        self.bounces as f64 / self.paths.max(1) as f64
    }

    fn merge(mut self, other: TraceStats) -> TraceStats {
        self.paths += other.paths;
        self.reflected += other.reflected;
        self.transmitted += other.transmitted;
        self.absorbed += other.absorbed;
        self.unscattered += other.unscattered;
        self.capped += other.capped;
        self.leaked += other.leaked;
        self.side_exits += other.side_exits;
        self.rejected_entries += other.rejected_entries;
        self.bounces += other.bounces;
        self.exits.extend(other.exits);
        self
    }
}

/// Paths per independently seeded chunk: results do not depend on thread count.
const CHUNK: usize = 1024;

/// Where a path starts: world entry point, and the walk's boundary, start point,
/// direction and the map of its coordinates back to world space.
#[derive(Clone, Copy)]
struct Entry {
    world_point: DVec3,
    start: DVec3,
    direction: DVec3,
    /// world = origin + scale * rotation * local
    origin: DVec3,
    scale: f64,
    rotation: DMat3,
    poly: Option<Cubic>,
}

/// Everything built once per experiment.
struct Prepared {
    /// Radius of the sphere shape (its exact quadric is re-centred per entry).
    sphere_radius: Option<f64>,
    mesh: TriangleMesh,
    bvh: Bvh,
    sampler: SurfaceSampler,
    /// Analytic polynomial (slab, sphere) in world coordinates.
    exact_poly: Option<Cubic>,
    /// Point cloud for descriptor fits (mesh shapes with the poly boundary).
    cloud: Option<(PointCloud, f64)>,
    slab_thickness: Option<f64>,
}

/// `fit_meshes`: build the point cloud of a mesh shape even when the walk
/// runs in the mesh (the model always needs the fitted descriptor).
fn prepare(config: &TraceConfig, fit_meshes: bool) -> Result<Prepared> {
    let (mesh, exact_poly, slab_thickness) = match &config.shape {
        TraceShape::Slab { thickness } => {
            let t = *thickness;
            let mut c = [0.0; 20];
            c[3] = 1.0;
            c[9] = 1.0 / t;
            let mesh = Shape::Slab {
                thickness: t as f32,
                half_width: (SLAB_HALF_WIDTH * t) as f32,
            }
            .mesh(config.resolution.min(8))?;
            (mesh, Some(Cubic(c)), Some(t))
        }
        TraceShape::Sphere { radius } => {
            let r = *radius;
            let mut c = [0.0; 20];
            c[3] = 1.0;
            for k in [4, 7, 9] {
                c[k] = 0.5 / r;
            }
            let mesh = Shape::Sphere { radius: r as f32 }
                .mesh(config.resolution)?
                .transformed(glam::Affine3A::from_translation(glam::Vec3::new(0.0, 0.0, -r as f32)));
            (mesh, Some(Cubic(c)), None)
        }
        TraceShape::Mesh(mesh) => (mesh.clone(), None, None),
    };
    mesh.require_closed()?;
    let cloud = match (config.boundary == BoundaryKind::Poly || fit_meshes, exact_poly) {
        (true, None) => {
            let sigma_n = config.medium.sigma_n();
            Some((PointCloud::sample(&mesh, sigma_n, config.seed)?, sigma_n))
        }
        _ => None,
    };
    Ok(Prepared {
        sphere_radius: match config.shape {
            TraceShape::Sphere { radius } => Some(radius),
            _ => None,
        },
        bvh: Bvh::new(&mesh),
        sampler: SurfaceSampler::new(&mesh),
        mesh,
        exact_poly,
        cloud,
        slab_thickness,
    })
}

impl Prepared {
    /// A world entry point and outward normal for the beam, or None (rejected).
    fn entry_point(&self, incidence: &Incidence, rng: &mut Pcg64Mcg) -> Option<(DVec3, DVec3)> {
        let d = incidence.direction();
        if !incidence.uniform {
            if self.exact_poly.is_some() {
                return Some((DVec3::ZERO, DVec3::Z));
            }
            let (lo, hi) = self.bvh.bounds();
            let centre = ((lo + hi) * 0.5).as_dvec3();
            let reach = f64::from((hi - lo).length()) * 2.0;
            let hit = self
                .bvh
                .closest_hit((centre - d * reach).as_vec3(), d.as_vec3(), 0.0, f32::INFINITY)?;
            let n = self.mesh.face_normal(hit.face as usize).as_dvec3();
            return Some((hit.point.as_dvec3(), n));
        }
        for _ in 0..1000 {
            if let Some(t) = self.slab_thickness {
                let w = SLAB_HALF_WIDTH * t * 0.5;
                return Some((
                    DVec3::new(rng.random_range(-w..w), rng.random_range(-w..w), 0.0),
                    DVec3::Z,
                ));
            }
            let s = self
                .sampler
                .sample(&self.mesh, [rng.random(), rng.random(), rng.random()]);
            let n = self.mesh.face_normal(s.face as usize).as_dvec3();
            if n.dot(d) < 0.0 {
                // Unoccluded from the beam's side: nothing between the point and the source.
                let p = s.position.as_dvec3();
                let (lo, hi) = self.bvh.bounds();
                let far = p - d * f64::from((hi - lo).length() + 1.0) * 2.0;
                if !self.bvh.segment_occluded(p.as_vec3(), far.as_vec3(), 1e-4) {
                    return Some((p, n));
                }
            }
        }
        None
    }

    fn entry(&self, config: &TraceConfig, rng: &mut Pcg64Mcg) -> Result<Option<Entry>> {
        let d = config.incidence.direction();
        let Some((x, n)) = self.entry_point(&config.incidence, rng) else {
            return Ok(None);
        };
        match (config.boundary, self.exact_at(x), &self.cloud) {
            (BoundaryKind::Mesh, _, _) => {
                let direction = enter(d, n, config.eta)?;
                Ok(Some(Entry {
                    world_point: x,
                    start: MeshBoundary::new(&self.mesh, &self.bvh, config.medium.sigma_t).entry_point(x, n),
                    direction,
                    origin: DVec3::ZERO,
                    scale: 1.0,
                    rotation: DMat3::IDENTITY,
                    poly: None,
                }))
            }
            (BoundaryKind::Poly, Some((x, exact)), _) => {
                // Re-centred at the entry and in units of sigma_n, as a fitted
                // descriptor is: the walk starts exactly on P = 0, and its
                // precision no longer depends on sigma_t times the shape's size
                // (a start offset fixed in world units biased it past sigma_t R ~ 1e7).
                let sigma_n = config.medium.sigma_n();
                let poly = exact.scaled(sigma_n);
                let Some(n_poly) = poly.gradient(DVec3::ZERO).try_normalize() else {
                    return Ok(None);
                };
                if d.dot(n_poly) >= 0.0 {
                    return Ok(None);
                }
                Ok(Some(Entry {
                    world_point: x,
                    start: DVec3::ZERO,
                    direction: enter(d, n_poly, config.eta)?,
                    origin: x,
                    scale: sigma_n,
                    rotation: DMat3::IDENTITY,
                    poly: Some(poly),
                }))
            }
            (BoundaryKind::Poly, None, Some((cloud, sigma_n))) => {
                // Fit in world orientation, refract about the polynomial's own
                // normal, then rotate the fit into the frame whose z is the
                // refracted direction: the walk starts exactly on P = 0 going in.
                let world = fit_or_plane(cloud, x, n, *sigma_n, DMat3::IDENTITY, &FitOptions::PAPER)?.poly;
                let Some(n_poly) = world.gradient(DVec3::ZERO).try_normalize() else {
                    return Ok(None);
                };
                if d.dot(n_poly) >= 0.0 {
                    return Ok(None);
                }
                let refracted = enter(d, n_poly, config.eta)?;
                let world_from_local = incident_frame(refracted, n_poly);
                Ok(Some(Entry {
                    world_point: x,
                    start: DVec3::Z * 1e-9,
                    direction: DVec3::Z,
                    origin: x,
                    scale: *sigma_n,
                    rotation: world_from_local,
                    poly: Some(world.rotated(world_from_local)),
                }))
            }
            (BoundaryKind::Poly, None, None) => {
                unreachable!("a point cloud is built for fitted polynomials")
            }
        }
    }
}

/// Most paths one run traces: their exits are kept in memory.
pub const MAX_PATHS: usize = 1 << 24;

fn check(config: &TraceConfig) -> Result<()> {
    if !(1..=MAX_PATHS).contains(&config.paths) {
        return Err(Error::Other(format!(
            "--paths {}: expected 1 to {MAX_PATHS}",
            config.paths
        )));
    }
    crate::error::check_range("eta", config.eta, 1.0, 4.0, "a relative index of refraction in [1, 4]")?;
    Ok(())
}

/// A run in which no entry was accepted has nothing to report: an error, not
/// zeros. `remedies`: the options that would enter elsewhere or otherwise.
fn all_rejected(rejected: usize, remedies: &str) -> Error {
    Error::Other(format!(
        "all {rejected} entries rejected (the beam met the back of the polynomial): try {remedies}"
    ))
}

/// Runs the experiment.
pub fn run(config: &TraceConfig) -> Result<TraceStats> {
    check(config)?;
    let start = Instant::now();
    let prepared = prepare(config, false)?;
    if config.boundary == BoundaryKind::Mesh {
        MeshBoundary::check_resolves(&prepared.mesh, config.medium.sigma_t)?;
    }
    // A beam at one point enters the same way every time: fit and refract once.
    let fixed = match config.incidence.uniform {
        false => Some(prepared.entry(config, &mut Pcg64Mcg::seed_from_u64(config.seed))?),
        true => None,
    };
    let chunks = config.paths.div_ceil(CHUNK);
    let mut stats = (0..chunks)
        .into_par_iter()
        .map(|c| {
            let mut rng = Pcg64Mcg::seed_from_u64(config.seed ^ (c as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15));
            let n = CHUNK.min(config.paths - c * CHUNK);
            run_chunk(config, &prepared, fixed, n, &mut rng)
        })
        .try_reduce(TraceStats::default, |a, b| Ok(a.merge(b)))?;
    if stats.paths == 0 {
        return Err(all_rejected(
            stats.rejected_entries,
            "--boundary mesh, another --theta or --uniform",
        ));
    }
    stats.seconds = start.elapsed().as_secs_f64();
    Ok(stats)
}

fn run_chunk(
    config: &TraceConfig,
    prepared: &Prepared,
    fixed: Option<Option<Entry>>,
    n: usize,
    rng: &mut Pcg64Mcg,
) -> Result<TraceStats> {
    let mut stats = TraceStats::default();
    let mesh_boundary = MeshBoundary::new(&prepared.mesh, &prepared.bvh, config.medium.sigma_t);
    for _ in 0..n {
        let entry = match fixed {
            Some(entry) => entry,
            None => prepared.entry(config, rng)?,
        };
        let Some(entry) = entry else {
            stats.rejected_entries += 1;
            continue;
        };
        stats.paths += 1;
        let outcome = match entry.poly {
            Some(poly) => {
                let medium = walk_medium(config, entry.scale)?;
                trace_path(&PolyBoundary { poly }, &medium, entry.start, entry.direction, rng)
            }
            None => trace_path(
                &mesh_boundary,
                &walk_medium(config, 1.0)?,
                entry.start,
                entry.direction,
                rng,
            ),
        };
        tally(&mut stats, outcome, &entry, prepared.slab_thickness, config.boundary);
    }
    Ok(stats)
}

fn walk_medium(config: &TraceConfig, scale: f64) -> Result<WalkMedium> {
    WalkMedium::new(
        config.medium.sigma_t * scale,
        config.medium.albedo,
        config.medium.g,
        config.eta,
    )
}

fn tally(stats: &mut TraceStats, outcome: PathOutcome, entry: &Entry, slab: Option<f64>, boundary: BoundaryKind) {
    match outcome {
        PathOutcome::Exit {
            position,
            direction,
            bounces,
            ..
        } => {
            stats.bounces += u64::from(bounces);
            let position = entry.origin + entry.scale * (entry.rotation * position);
            let direction = entry.rotation * direction;
            match slab {
                Some(t) if position.z < -0.5 * t => stats.transmitted += 1,
                _ => stats.reflected += 1,
            }
            if let (Some(t), BoundaryKind::Mesh) = (slab, boundary) {
                if position.z > -t * (1.0 - 1e-3) && position.z < -t * 1e-3 {
                    stats.side_exits += 1;
                }
            }
            stats.exits.push(ExitRecord {
                entry: entry.world_point,
                position,
                direction,
                bounces,
            });
        }
        PathOutcome::Absorbed { bounces } => {
            stats.bounces += u64::from(bounces);
            stats.absorbed += 1;
        }
        PathOutcome::Unscattered { .. } => stats.unscattered += 1,
        PathOutcome::Capped => {
            stats.bounces += u64::from(crate::volpath::MAX_BOUNCES);
            stats.capped += 1;
        }
        PathOutcome::Leaked => stats.leaked += 1,
    }
}

/// A mean and its standard error, accumulated sample by sample.
#[derive(Clone, Copy, Debug, Default)]
pub struct Moments {
    sum: f64,
    sum_sq: f64,
    n: usize,
}

impl Moments {
    fn push(&mut self, x: f64) {
        self.sum += x;
        self.sum_sq += x * x;
        self.n += 1;
    }

    pub fn mean(&self) -> f64 {
        self.sum / self.n.max(1) as f64
    }

    pub fn stderr(&self) -> f64 {
        let n = self.n.max(1) as f64;
        let mean = self.mean();
        ((self.sum_sq / n - mean * mean).max(0.0) / n).sqrt()
    }
}

/// One exit drawn from the model and projected onto the shape.
#[derive(Clone, Copy, Debug)]
pub struct ModelExit {
    pub entry: DVec3,
    pub position: DVec3,
    /// One minus the model's absorption at the entry.
    pub weight: f64,
}

/// The learned model's answer to the same experiment as [`run`]: every entry
/// draws one exit, weighted by one minus the absorption output. The model is
/// conditioned on scattering (its training set drops unscattered paths), so
/// its fractions compare with the tracer's among scattered paths
/// ([`TraceStats::scattered_fraction`]).
#[derive(Clone, Debug, Default)]
pub struct ModelTraceStats {
    pub paths: usize,
    pub rejected_entries: usize,
    pub reflected: Moments,
    pub transmitted: Moments,
    pub absorbed: Moments,
    /// Weight lost because neither projection ray found the surface.
    pub missed: Moments,
    pub exits: Vec<ModelExit>,
    pub seconds: f64,
}

impl TraceStats {
    /// `count` as a fraction of the paths that scattered at least once, with
    /// its standard error: what the model's fractions estimate.
    pub fn scattered_fraction(&self, count: usize) -> (f64, f64) {
        let n = (self.paths - self.unscattered).max(1) as f64;
        let p = count as f64 / n;
        (p, (p * (1.0 - p) / n).sqrt())
    }
}

/// What the model needs of an entry: the point, the incident frame (z along
/// the refracted direction) and the descriptor in it, in units of sigma_n.
#[derive(Clone, Copy)]
struct ModelEntry {
    point: DVec3,
    frame: DMat3,
    poly: Cubic,
}

/// Rows of the model per batch.
const MODEL_BATCH: usize = 1 << 16;

impl Prepared {
    /// For an analytic shape, the point of its surface nearest the entry `x`
    /// (sampled on the tessellation, just inside a sphere) and the polynomial
    /// centred there, world units.
    fn exact_at(&self, x: DVec3) -> Option<(DVec3, Cubic)> {
        match self.sphere_radius {
            // (|x + p - c|^2 - R^2) / 2R with |x - c| = R: (|p|^2 + 2 p.(x - c)) / 2R.
            Some(r) => {
                let centre = DVec3::new(0.0, 0.0, -r);
                let to_x = (x - centre).normalize();
                let mut c = [0.0; 20];
                c[1..4].copy_from_slice(&to_x.to_array());
                for k in [4, 7, 9] {
                    c[k] = 0.5 / r;
                }
                Some((centre + r * to_x, Cubic(c)))
            }
            // The slab's polynomial depends on z only, and entries lie on z = 0.
            None => self.exact_poly.map(|poly| (x, poly)),
        }
    }

    fn model_entry(&self, config: &TraceConfig, rng: &mut Pcg64Mcg) -> Result<Option<ModelEntry>> {
        let d = config.incidence.direction();
        let Some((x, n)) = self.entry_point(&config.incidence, rng) else {
            return Ok(None);
        };
        let sigma_n = config.medium.sigma_n();
        // The model's exits are projected onto the mesh, so the entry stays the
        // mesh's point; an analytic shape lends only its polynomial.
        let world = match (self.exact_at(x), &self.cloud) {
            (Some((_, exact)), _) => exact.scaled(sigma_n),
            (None, Some((cloud, sigma_n))) => {
                fit_or_plane(cloud, x, n, *sigma_n, DMat3::IDENTITY, &FitOptions::PAPER)?.poly
            }
            (None, None) => unreachable!("a point cloud is built for mesh shapes"),
        };
        let Some(n) = world.gradient(DVec3::ZERO).try_normalize() else {
            return Ok(None);
        };
        if d.dot(n) >= 0.0 {
            return Ok(None);
        }
        let frame = incident_frame(enter(d, n, config.eta)?, n);
        Ok(Some(ModelEntry {
            point: x,
            frame,
            poly: world.rotated(frame),
        }))
    }
}

/// Runs the experiment of `config` with the learned model in place of the
/// walk: features -> model -> exit in the scaled incident frame -> projection
/// onto the shape's mesh along +/-grad P, as the renderer does (each entry
/// asks about the shape or its mirror image, [`crate::inference::ask`]), but
/// without the renderer's clamp to the training range: this reports what the
/// model itself does with the experiment.
pub fn run_model(config: &TraceConfig, model: &mut dyn crate::inference::BssrdfModel) -> Result<ModelTraceStats> {
    use crate::inference::ask::{self, Ask};
    check(config)?;
    let start = Instant::now();
    let prepared = prepare(config, true)?;
    let entries: Vec<Option<ModelEntry>> = if config.incidence.uniform {
        let chunks = config.paths.div_ceil(CHUNK);
        let per_chunk: Vec<Vec<Option<ModelEntry>>> = (0..chunks)
            .into_par_iter()
            .map(|c| {
                let mut rng = Pcg64Mcg::seed_from_u64(config.seed ^ (c as u64).wrapping_mul(0x9e37_79b9_7f4a_7c15));
                (0..CHUNK.min(config.paths - c * CHUNK))
                    .map(|_| prepared.model_entry(config, &mut rng))
                    .collect()
            })
            .collect::<Result<_>>()?;
        per_chunk.concat()
    } else {
        vec![prepared.model_entry(config, &mut Pcg64Mcg::seed_from_u64(config.seed))?; config.paths]
    };
    let mut stats = ModelTraceStats {
        rejected_entries: entries.iter().filter(|e| e.is_none()).count(),
        ..ModelTraceStats::default()
    };
    let entries: Vec<ModelEntry> = entries.into_iter().flatten().collect();
    stats.paths = entries.len();
    if stats.paths == 0 {
        // The model reads the fitted polynomial whatever --boundary says.
        return Err(all_rejected(stats.rejected_entries, "another --theta or --uniform"));
    }
    let medium = &config.medium;
    let material = [
        medium.effective_albedo() as f32,
        medium.g as f32,
        (2.0 * (config.eta - 1.25)) as f32,
    ];
    let sigma_n = medium.sigma_n();
    let (lo, hi) = prepared.bvh.bounds();
    let reach = (hi - lo).length();
    let mut z_rng = Pcg64Mcg::seed_from_u64(config.seed ^ 0x5eed_2000_0000_0001);
    for batch in entries.chunks(MODEL_BATCH) {
        let asks: Vec<Ask> = batch.iter().map(|e| Ask::draw(e.poly, material, &mut z_rng)).collect();
        let answers = ask::answer(model, &asks, None)?;
        let projected: Vec<Option<DVec3>> = batch
            .par_iter()
            .zip(&answers.local)
            .map(|(e, &local)| {
                crate::descriptor::project_local(&prepared.bvh, e.point, &e.frame, sigma_n, &e.poly, local, reach)
                    .map(|hit| hit.point.as_dvec3())
            })
            .collect();
        for ((e, &a), position) in batch.iter().zip(&answers.absorption).zip(projected) {
            let a = f64::from(a).clamp(0.0, 1.0);
            let weight = 1.0 - a;
            stats.absorbed.push(a);
            let transmitted = match (position, prepared.slab_thickness) {
                (Some(p), Some(t)) => p.z < -0.5 * t,
                _ => false,
            };
            stats.reflected.push(if position.is_some() && !transmitted {
                weight
            } else {
                0.0
            });
            stats.transmitted.push(if transmitted { weight } else { 0.0 });
            stats.missed.push(if position.is_none() { weight } else { 0.0 });
            if let Some(position) = position {
                stats.exits.push(ModelExit {
                    entry: e.point,
                    position,
                    weight,
                });
            }
        }
    }
    stats.seconds = start.elapsed().as_secs_f64();
    Ok(stats)
}
