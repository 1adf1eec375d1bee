//! `sss`: the command-line front end of the library's pipeline stages.

#[path = "names.rs"]
mod names;

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Args, Parser, Subcommand};
use names::one_of;
use sss::dataset::Frame;
use sss::descriptor::{FitOptions, VertexDescriptors};
use sss::eval::trace::{BoundaryKind, Incidence, TraceConfig, TraceShape, TraceStats};
use sss::geometry::{load::load_mesh, procedural::Shape, TriangleMesh};
use sss::inference::{BackendChoice, ModelFiles, ModelSource};
use sss::medium::Medium;
use sss::{Error, Result};

#[derive(Parser)]
#[command(name = "sss", version, about = "Learned shape-adaptive subsurface scattering")]
struct Cli {
    /// Worker threads (default: all cores).
    #[arg(long, global = true)]
    threads: Option<usize>,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Per-vertex polynomial shape descriptors of a mesh for one medium.
    Fit(FitArgs),
    /// Run the volumetric random walk for one configuration and report what happened.
    Trace(TraceArgs),
    /// Generate the training set: polynomial-tracer exits and absorption per config.
    GenData(GenDataArgs),
    /// Measure inference throughput of both backends on this machine.
    BenchInfer(BenchInferArgs),
    /// (Re)write the project's glTF scenes (.gltf + .bin) into a folder.
    Scenes(ScenesArgs),
    /// (Re)compute the GGX albedo table that the renderer compiles in.
    Tables(TablesArgs),
    /// Numerical-stability sweep of every method in a white furnace; fails on
    /// any non-finite value or energy gain.
    Stress(StressArgs),
    /// Agreement of learned, auto and PT [poly] with the walk inside the mesh, per
    /// solid, tessellation and medium, in a white furnace.
    Agree(AgreeArgs),
}

#[derive(Args)]
struct AgreeArgs {
    /// The reduced suite (the one the test runs).
    #[arg(long)]
    reduced: bool,
    /// Model directory of the `learned` method (default: the compiled-in model).
    #[arg(long, value_name = "DIR")]
    model: Option<PathBuf>,
    /// Samples per pixel of every render.
    #[arg(long, default_value_t = 4096, value_parser = clap::value_parser!(u32).range(2..))]
    spp: u32,
    /// Run only the cells whose label or shape contains this (e.g. `torus`, `eta`).
    #[arg(long)]
    cells: Option<String>,
    /// JSON report, rewritten after every cell.
    #[arg(long, default_value = "bench/results/agreement.json")]
    out: PathBuf,
    /// Markdown table, rewritten after every cell.
    #[arg(long, default_value = "bench/results/agreement.md")]
    markdown: PathBuf,
}

fn agree(args: &AgreeArgs, threads: usize) -> Result<()> {
    use indicatif::{ProgressBar, ProgressStyle};
    // Every cell is an extreme on purpose: its warnings are expected.
    log::set_max_level(log::LevelFilter::Error);
    let mut cells = sss::eval::agreement::suite(args.reduced);
    if let Some(filter) = &args.cells {
        cells.retain(|c| c.label.contains(filter.as_str()) || c.shape.name().contains(filter.as_str()));
        if cells.is_empty() {
            return Err(Error::Other(format!("--cells '{filter}' matches no cell of the suite")));
        }
    }
    let bar = ProgressBar::new(cells.len() as u64).with_style(
        ProgressStyle::with_template("agree {bar:40} {pos}/{len} cells {msg} eta {eta}").expect("valid template"),
    );
    let mut reports = Vec::with_capacity(cells.len());
    for cell in &cells {
        bar.set_message(format!("{} {}", cell.label, cell.shape.name()));
        reports.push(sss::eval::agreement::run(
            cell,
            args.spp,
            &model_source(&args.model),
            threads,
        )?);
        let json = serde_json::to_string(&reports).map_err(|e| Error::Other(e.to_string()))?;
        sss::io::write_atomically(&args.out, |tmp| {
            std::fs::write(tmp, &json).map_err(|e| Error::io(tmp, e))
        })?;
        let table = sss::eval::agreement::markdown(&reports);
        sss::io::write_atomically(&args.markdown, |tmp| {
            std::fs::write(tmp, &table).map_err(|e| Error::io(tmp, e))
        })?;
        bar.inc(1);
    }
    bar.finish_and_clear();
    print!("{}", sss::eval::agreement::markdown(&reports));
    println!("wrote {} and {}", args.out.display(), args.markdown.display());
    Ok(())
}

#[derive(Args)]
struct StressArgs {
    /// The reduced sweep (the one the test runs).
    #[arg(long)]
    reduced: bool,
    /// Model directory of the `learned` method (default: the compiled-in model).
    #[arg(long, value_name = "DIR")]
    model: Option<PathBuf>,
    /// JSON report.
    #[arg(long, default_value = "bench/results/stress.json")]
    out: PathBuf,
    /// Markdown table.
    #[arg(long, default_value = "bench/results/stress.md")]
    markdown: PathBuf,
    /// Run only the cells whose label contains this (e.g. `scale`, `random 7`).
    #[arg(long)]
    cells: Option<String>,
    /// Samples per pixel of every run, instead of each cell's own choice (at
    /// least 2: the energy check needs a standard error).
    #[arg(long, value_parser = clap::value_parser!(u32).range(2..))]
    spp: Option<u32>,
    /// Run only these methods (comma-separated; default: all).
    #[arg(long, value_delimiter = ',')]
    methods: Vec<sss::render::Method>,
}

fn stress(args: &StressArgs) -> Result<()> {
    use indicatif::{ProgressBar, ProgressStyle};
    // The table counts what the renders would warn about.
    log::set_max_level(log::LevelFilter::Error);
    use sss::render::Method;
    let mut cells = sss::eval::stress::sweep(args.reduced);
    if let Some(filter) = &args.cells {
        cells.retain(|c| c.label.contains(filter.as_str()));
        if cells.is_empty() {
            return Err(Error::Other(format!("--cells '{filter}' matches no cell of the sweep")));
        }
    }
    let methods = if args.methods.is_empty() {
        Method::ALL.to_vec()
    } else {
        args.methods.clone()
    };
    let bar = ProgressBar::new((cells.len() * methods.len()) as u64).with_style(
        ProgressStyle::with_template("stress {bar:40} {pos}/{len} runs {msg} eta {eta}").expect("valid template"),
    );
    let mut reports = Vec::with_capacity(cells.len() * methods.len());
    let source = model_source(&args.model);
    for cell in &cells {
        for &method in &methods {
            bar.set_message(format!("{} {method}", cell.label));
            let report = bar
                .suspend(|| sss::eval::stress::run_cell(cell, method, args.spp.unwrap_or(cell.spp(method)), &source))?;
            if !report.passed() {
                // Not bar.println: a hidden bar (no terminal) drops its lines.
                bar.suspend(|| {
                    eprintln!(
                        "FAIL {} {method}: {} non-finite, {} energy gains",
                        cell.label,
                        report.non_finite(),
                        report.check.energy_gains
                    )
                });
            }
            reports.push(report);
            bar.inc(1);
        }
    }
    bar.finish_and_clear();
    let json = sss::eval::stress::json(&reports).to_string();
    sss::io::write_atomically(&args.out, |tmp| {
        std::fs::write(tmp, &json).map_err(|e| Error::io(tmp, e))
    })?;
    let table = sss::eval::stress::markdown(&reports);
    sss::io::write_atomically(&args.markdown, |tmp| {
        std::fs::write(tmp, &table).map_err(|e| Error::io(tmp, e))
    })?;
    let summary = sss::eval::stress::Summary::new(&reports);
    println!("{}", summary.line());
    println!("wrote {} and {}", args.out.display(), args.markdown.display());
    if summary.passed() {
        Ok(())
    } else {
        Err(Error::Other(format!(
            "stress: {} non-finite values and {} energy gains",
            summary.non_finite, summary.energy_gains
        )))
    }
}

#[derive(Args)]
struct ScenesArgs {
    /// Output folder.
    #[arg(long, default_value = "scenes")]
    out: PathBuf,
}

fn scenes(args: &ScenesArgs) -> Result<()> {
    for (name, scene) in sss::scenes::all()? {
        let path = args.out.join(format!("{name}.gltf"));
        scene.write(&path)?;
        let bytes = std::fs::metadata(path.with_extension("bin")).map_or(0, |m| m.len());
        println!("{:<24} {:>8.1} KiB of geometry", path.display(), bytes as f64 / 1024.0);
    }
    Ok(())
}

#[derive(Args)]
struct TablesArgs {
    /// Output file.
    #[arg(long, default_value = "rust/render/tables/ggx_albedo.bin")]
    out: PathBuf,
}

fn tables(args: &TablesArgs) -> Result<()> {
    sss::render::metallic_roughness::AlbedoTable::compute().write(&args.out)?;
    println!("wrote {}", args.out.display());
    Ok(())
}

/// A mesh file (.obj, .gltf, .glb) or a procedural shape such as `sphere:r=1`.
#[derive(Args)]
struct MeshArg {
    /// Mesh file or procedural shape spec (sphere, rounded-box, cylinder, torus,
    /// slab, wedge, superquadric, blobby; e.g. `torus:R=1,r=0.3`).
    mesh: String,
    /// Tessellation of procedural shapes.
    #[arg(long, default_value_t = 64)]
    resolution: u32,
}

impl MeshArg {
    fn load(&self) -> Result<TriangleMesh> {
        let path = PathBuf::from(&self.mesh);
        if path.exists() {
            return load_mesh(&path);
        }
        match self.mesh.parse::<Shape>() {
            Ok(shape) => shape.mesh(self.resolution),
            Err(shape_error) => Err(Error::Other(format!(
                "{}: no such file, and not a procedural shape ({shape_error})",
                self.mesh
            ))),
        }
    }
}

/// A homogeneous medium.
#[derive(Args)]
struct MediumArgs {
    /// Extinction coefficient sigma_t (inverse scene units).
    #[arg(long)]
    sigma_t: f64,
    /// Single-scattering albedo in [0, 1].
    #[arg(long)]
    albedo: f64,
    /// Henyey-Greenstein anisotropy in (-1, 1).
    #[arg(long, default_value_t = 0.0)]
    g: f64,
}

impl MediumArgs {
    fn medium(&self) -> Result<Medium> {
        Medium::new(self.sigma_t, self.albedo, self.g)
    }
}

#[derive(Args)]
struct FitArgs {
    #[command(flatten)]
    mesh: MeshArg,
    #[command(flatten)]
    medium: MediumArgs,
    /// Seed of the point sampling.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Write the fits: `.npy`, the coefficients alone (vertices x 20, f32);
    /// `.npz`, arrays `coeffs` (vertices x 20), `positions` and `normals`
    /// (vertices x 3, the vertices the rows belong to, in the file's units).
    /// Row i is the file's vertex i (OBJ: its i-th `v` line; glTF: the
    /// POSITION accessors of the default scene's mesh instances in node
    /// order, each in accessor order). A row is the cubic P(b') of Eq. 17 in
    /// b' = (b - x_i) / sigma_n: world axes, scaled by 1/sigma_n, centred at
    /// vertex i, P = 0 on the surface and grad P the outward normal. Its 20
    /// monomials: 1, x, y, z, x^2, xy, xz, y^2, yz, z^2, x^3, x^2y, x^2z,
    /// xy^2, xyz, xz^2, y^3, y^2z, yz^2, z^3.
    #[arg(long, verbatim_doc_comment)]
    out: Option<PathBuf>,
}

fn fit(args: &FitArgs) -> Result<()> {
    let mesh = args.mesh.load()?;
    let topology = mesh.topology();
    if !topology.is_closed() {
        log::warn!(
            "{}: not a closed volume ({} boundary, {} non-manifold, {} inconsistently oriented edges); \
             its descriptors describe a surface, not a volume",
            mesh.name,
            topology.boundary_edges,
            topology.non_manifold_edges,
            topology.inconsistent_edges
        );
    }
    let medium = args.medium.medium()?;
    let sigma_n = medium.sigma_n();
    let descriptors = VertexDescriptors::precompute(&mesh, sigma_n, &FitOptions::PAPER, args.seed)?;
    let s = &descriptors.stats;
    println!(
        "mesh             {} ({} vertices, {} triangles)",
        mesh.name,
        s.fits,
        mesh.indices.len()
    );
    println!(
        "medium           sigma_t {} albedo {} g {}",
        medium.sigma_t, medium.albedo, medium.g
    );
    println!(
        "kernel           sigma_n {sigma_n:.6} (alpha' {:.4}, alpha_eff' {:.4}, sigma_t' {:.6})",
        medium.reduced_albedo(),
        medium.effective_albedo(),
        medium.reduced_sigma_t()
    );
    println!("point cloud      {} points", s.cloud_points);
    println!(
        "wall time        {:.3} s ({:.0} fits/s)",
        s.seconds,
        s.fits as f64 / s.seconds
    );
    if let Some(quality) = s.quality {
        println!(
            "mean |P|         {:.3e} sigma_n (kernel-weighted, at the sampled points)",
            quality.mean_abs_value
        );
        println!(
            "mean angle       {:.3} degrees between grad P and the normal (kernel-weighted)",
            quality.mean_normal_angle
        );
    }
    println!(
        "sparse kernels   {} vertices with < 20 points in the kernel",
        s.sparse_fits
    );
    println!("max pivot ratio  {:.3e}", s.max_pivot_ratio);
    for warning in s.warnings() {
        log::warn!("{}: {warning}", mesh.name);
    }
    let unused = mesh.unused_vertices();
    if unused > 0 {
        println!(
            "unused vertices  {unused} in no triangle (repeated positions, whose triangles the first \
             keeps, or vertices of dropped degenerate triangles only): their rows are fits at their positions"
        );
    }
    if let Some(out) = &args.out {
        if out.extension().is_some_and(|e| e.eq_ignore_ascii_case("npz")) {
            descriptors.write_npz(&mesh, out)?;
        } else {
            descriptors.write_npy(out)?;
        }
        println!("wrote            {} (row i: vertex i of the file)", out.display());
    }
    Ok(())
}

#[derive(Args)]
struct TraceArgs {
    /// Infinite slab of this thickness (top face z = 0).
    #[arg(long, group = "geometry")]
    slab: Option<f64>,
    /// Sphere of this radius (top point at the origin).
    #[arg(long, group = "geometry")]
    sphere: Option<f64>,
    /// A procedural shape spec (see `sss fit --help`).
    #[arg(long, group = "geometry")]
    shape: Option<String>,
    /// A closed mesh file (.obj, .gltf, .glb).
    #[arg(long, group = "geometry")]
    mesh: Option<PathBuf>,
    /// Boundary the walk runs inside: the exact or fitted polynomial, or the mesh.
    #[arg(long, value_enum, default_value_t = BoundaryArg::Poly)]
    boundary: BoundaryArg,
    #[command(flatten)]
    medium: MediumArgs,
    /// Relative index of refraction (medium / outside).
    #[arg(long, default_value_t = 1.0)]
    eta: f64,
    /// Beam angle from the -z axis, degrees.
    #[arg(long, default_value_t = 0.0)]
    theta: f64,
    /// Spread entry points uniformly over the lit surface instead of one point.
    #[arg(long)]
    uniform: bool,
    #[arg(long, default_value_t = 100_000)]
    paths: usize,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Tessellation of slab, sphere and procedural meshes.
    #[arg(long, default_value_t = 128)]
    resolution: u32,
    /// Write exits (x, y, z, dx, dy, dz, bounces) as an n x 7 f32 .npy; with
    /// --model, (x, y, z, weight) as n x 4.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Print the numbers as JSON.
    #[arg(long)]
    json: bool,
    /// Draw the exits from the learned model in this folder (without DIR: the
    /// compiled-in model) instead of the walk (same configuration, weighted by
    /// one minus its absorption).
    #[arg(long, num_args = 0..=1, value_name = "DIR")]
    model: Option<Option<PathBuf>>,
    /// Inference backend for --model.
    #[arg(long, value_parser = one_of::<BackendChoice>(BackendChoice::ALL.map(BackendChoice::name)), default_value = "auto")]
    backend: BackendChoice,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum BoundaryArg {
    Poly,
    Mesh,
}

fn trace(args: &TraceArgs) -> Result<()> {
    let shape = match (&args.slab, &args.sphere, &args.shape, &args.mesh) {
        (Some(t), ..) => TraceShape::Slab {
            thickness: positive("--slab", *t)?,
        },
        (_, Some(r), ..) => TraceShape::Sphere {
            radius: positive("--sphere", *r)?,
        },
        (_, _, Some(spec), _) => TraceShape::Mesh(
            MeshArg {
                mesh: spec.clone(),
                resolution: args.resolution,
            }
            .load()?,
        ),
        (_, _, _, Some(path)) => TraceShape::Mesh(load_mesh(path)?),
        _ => return Err(Error::Other("give a shape: --slab, --sphere, --shape or --mesh".into())),
    };
    if !(args.theta.is_finite() && args.theta.abs() < 90.0) {
        return Err(Error::InvalidParameter {
            name: "theta",
            value: args.theta,
            expected: "degrees in (-90, 90)",
        });
    }
    let config = TraceConfig {
        shape,
        boundary: match args.boundary {
            BoundaryArg::Poly => BoundaryKind::Poly,
            BoundaryArg::Mesh => BoundaryKind::Mesh,
        },
        medium: args.medium.medium()?,
        eta: args.eta,
        incidence: Incidence {
            theta: args.theta.to_radians(),
            uniform: args.uniform,
        },
        paths: args.paths,
        seed: args.seed,
        resolution: args.resolution,
    };
    if let Some(dir) = &args.model {
        let threads = rayon::current_num_threads();
        let mut model = sss::inference::load(&ModelFiles::load(model_source(dir))?, args.backend, threads)?;
        return trace_model(args, &sss::eval::trace::run_model(&config, model.as_mut())?);
    }
    let stats = sss::eval::trace::run(&config)?;
    if args.json {
        println!("{}", trace_json(&stats));
    } else {
        print_trace(&stats);
    }
    if let Some(out) = &args.out {
        let data = stats
            .exits
            .iter()
            .flat_map(|e| {
                let (p, d) = (e.position.as_vec3(), e.direction.as_vec3());
                [p.x, p.y, p.z, d.x, d.y, d.z, e.bounces as f32]
            })
            .collect();
        sss::io::write_npy_f32(out, stats.exits.len(), 7, data)?;
        if !args.json {
            println!("wrote        {} ({} exits)", out.display(), stats.exits.len());
        }
    }
    Ok(())
}

/// Reports the model's answer in the tracer's terms.
fn trace_model(args: &TraceArgs, stats: &sss::eval::trace::ModelTraceStats) -> Result<()> {
    let rows = [
        ("reflected", &stats.reflected),
        ("transmitted", &stats.transmitted),
        ("absorbed", &stats.absorbed),
        ("missed", &stats.missed),
    ];
    if args.json {
        let mut fractions = serde_json::Map::new();
        for (name, m) in rows {
            fractions.insert(
                name.into(),
                serde_json::json!({ "fraction": m.mean(), "stderr": m.stderr() }),
            );
        }
        let json = serde_json::json!({
            "model": args.model.as_ref().map(|dir| model_source(dir).path("").display().to_string()),
            "paths": stats.paths,
            "fractions": fractions,
            "rejected_entries": stats.rejected_entries,
            "seconds": stats.seconds,
        });
        println!("{json}");
    } else {
        println!("paths        {} (model; fractions of scattered light)", stats.paths);
        for (name, m) in rows {
            println!("{name:<12} {:.6} +- {:.6}", m.mean(), m.stderr());
        }
        if stats.rejected_entries > 0 {
            println!("rejected     {} entries", stats.rejected_entries);
        }
        println!("wall time    {:.3} s", stats.seconds);
    }
    if let Some(out) = &args.out {
        let data = stats
            .exits
            .iter()
            .flat_map(|e| {
                let p = e.position.as_vec3();
                [p.x, p.y, p.z, e.weight as f32]
            })
            .collect();
        sss::io::write_npy_f32(out, stats.exits.len(), 4, data)?;
        if !args.json {
            println!("wrote        {} ({} exits)", out.display(), stats.exits.len());
        }
    }
    Ok(())
}

fn positive(name: &'static str, value: f64) -> Result<f64> {
    if value.is_finite() && value > 0.0 {
        Ok(value)
    } else {
        Err(Error::InvalidParameter {
            name,
            value,
            expected: "a finite value > 0",
        })
    }
}

fn trace_rows(stats: &TraceStats) -> [(&'static str, usize); 6] {
    [
        ("reflected", stats.reflected),
        ("transmitted", stats.transmitted),
        ("absorbed", stats.absorbed),
        ("unscattered", stats.unscattered),
        ("capped", stats.capped),
        ("leaked", stats.leaked),
    ]
}

fn print_trace(stats: &TraceStats) {
    println!("paths        {}", stats.paths);
    for (name, count) in trace_rows(stats) {
        let (p, se) = stats.fraction(count);
        println!("{name:<12} {p:.6} +- {se:.6}  ({count})");
    }
    if stats.side_exits > 0 {
        println!("side exits   {} (slab box sides)", stats.side_exits);
    }
    if stats.rejected_entries > 0 {
        println!(
            "rejected     {} entries (beam met the back of the polynomial)",
            stats.rejected_entries
        );
    }
    let (r, r_se) = stats.scattered_fraction(stats.reflected);
    let (t, t_se) = stats.scattered_fraction(stats.transmitted);
    let (a, a_se) = stats.scattered_fraction(stats.absorbed);
    println!(
        "of scattered reflected {r:.6} +- {r_se:.6}, transmitted {t:.6} +- {t_se:.6}, absorbed {a:.6} +- {a_se:.6}"
    );
    println!("mean bounces {:.3}", stats.mean_bounces());
    println!(
        "wall time    {:.3} s ({:.0} paths/s)",
        stats.seconds,
        stats.paths as f64 / stats.seconds
    );
}

fn trace_json(stats: &TraceStats) -> String {
    let mut fractions = serde_json::Map::new();
    for (name, count) in trace_rows(stats) {
        let (p, se) = stats.fraction(count);
        fractions.insert(
            name.into(),
            serde_json::json!({ "count": count, "fraction": p, "stderr": se }),
        );
    }
    let scattered = |count| {
        let (p, se) = stats.scattered_fraction(count);
        serde_json::json!({ "fraction": p, "stderr": se })
    };
    serde_json::json!({
        "paths": stats.paths,
        "fractions": fractions,
        "of_scattered": {
            "reflected": scattered(stats.reflected),
            "transmitted": scattered(stats.transmitted),
            "absorbed": scattered(stats.absorbed),
        },
        "side_exits": stats.side_exits,
        "rejected_entries": stats.rejected_entries,
        "mean_bounces": stats.mean_bounces(),
        "seconds": stats.seconds,
        "paths_per_second": stats.paths as f64 / stats.seconds,
    })
    .to_string()
}

#[derive(Args)]
struct GenDataArgs {
    /// Number of incident configurations.
    #[arg(long)]
    configs: usize,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output folder (resumes: finished shards are kept).
    #[arg(long)]
    out: PathBuf,
    /// Add the closed meshes of this folder (OBJ/glTF) to the procedural shapes.
    #[arg(long)]
    meshes: Option<PathBuf>,
    /// Exits recorded per config (K).
    #[arg(long, default_value_t = 16)]
    exits: usize,
    /// Paths of the absorption estimate per config (N).
    #[arg(long, default_value_t = 64)]
    absorption_paths: usize,
    /// Configs per shape instance.
    #[arg(long, default_value_t = 64)]
    configs_per_instance: usize,
    /// Configs per shard (a multiple of --configs-per-instance).
    #[arg(long, default_value_t = 8192)]
    shard_configs: usize,
    /// Write an evaluation set: all instances held out, evaluation meshes allowed.
    #[arg(long)]
    evaluation: bool,
    /// Incident frame of features and exits: normal (format 2) or the authors'
    /// frame of z alone (format 1, the frame of data/v2 and models up to v6).
    #[arg(long, value_parser = one_of::<Frame>(Frame::ALL.map(Frame::name)), default_value = "normal")]
    frame: Frame,
}

fn gen_data(args: &GenDataArgs) -> Result<()> {
    let mut params = sss::dataset::GenParams::new(args.configs, args.seed);
    params.exits_per_config = args.exits;
    params.absorption_paths = args.absorption_paths;
    params.configs_per_instance = args.configs_per_instance;
    params.shard_configs = args.shard_configs;
    params.evaluation = args.evaluation;
    params.frame = args.frame;
    if let Some(dir) = &args.meshes {
        sss::dataset::add_mesh_dir(&mut params, dir)?;
        for reason in &params.skipped_meshes {
            log::warn!("skipped mesh: {reason}");
        }
        if params.meshes.is_empty() {
            log::warn!("{}: no usable closed mesh; procedural shapes only", dir.display());
        }
    }
    let start = std::time::Instant::now();
    let shards = sss::dataset::generate(&params, &args.out)?;
    let samples: usize = shards.iter().map(|s| s.samples).sum();
    let configs: usize = shards.iter().map(|s| s.configs).sum();
    let skipped: usize = shards.iter().map(|s| s.skipped_configs).sum();
    println!(
        "{}: {} shards, {configs} configs ({skipped} skipped), {samples} samples, {:.1} s",
        args.out.display(),
        shards.len(),
        start.elapsed().as_secs_f64()
    );
    Ok(())
}

#[derive(Args)]
struct BenchInferArgs {
    /// Model directory (model.json, features.onnx, decoder.onnx); default:
    /// the compiled-in model.
    #[arg(long, value_name = "DIR")]
    model: Option<PathBuf>,
    /// Seconds of timing per table cell.
    #[arg(long, default_value_t = 0.2)]
    seconds: f64,
    /// Print the table as JSON.
    #[arg(long)]
    json: bool,
    /// Measure one backend (auto: ONNX Runtime if its library is found, else
    /// native) instead of both.
    #[arg(long, value_parser = one_of::<BackendChoice>(BackendChoice::ALL.map(BackendChoice::name)))]
    backend: Option<BackendChoice>,
}

fn bench_infer(args: &BenchInferArgs) -> Result<()> {
    use sss::eval::throughput::{peak_flops_per_core, samples_per_second, Mode};
    use sss::inference::{NativeBackend, OrtBackend};
    sss::error::check_range(
        "seconds",
        args.seconds,
        1e-3,
        3600.0,
        "seconds per cell in [0.001, 3600]",
    )?;
    let budget = std::time::Duration::from_secs_f64(args.seconds);
    let (peak, isa) = peak_flops_per_core();
    // Resolved once, so the fallback is said once and not per thread count.
    let choice = args.backend.map(BackendChoice::resolve);
    let files = ModelFiles::load(model_source(&args.model))?;
    let mut rows = Vec::new();
    for threads in [1usize, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| Error::Other(e.to_string()))?;
        let mut backends: Vec<Box<dyn sss::inference::BssrdfModel>> = match choice {
            Some(choice) => vec![sss::inference::load(&files, choice, threads)?],
            None => {
                let mut both: Vec<Box<dyn sss::inference::BssrdfModel>> = vec![Box::new(NativeBackend::new(&files)?)];
                match OrtBackend::new(&files, threads) {
                    Ok(ort) => both.push(Box::new(ort)),
                    Err(e) if threads == 1 => log::warn!("{e}; measuring the native backend only"),
                    Err(_) => {}
                }
                both
            }
        };
        for backend in &mut backends {
            let macs = backend.macs();
            for mode in [Mode::Full, Mode::Shared] {
                for batch in [1usize, 16, 256, 4096, 65_536] {
                    let rate = pool.install(|| samples_per_second(backend.as_mut(), mode, batch, budget))?;
                    let flops = rate * mode.flops_per_sample(macs);
                    rows.push(serde_json::json!({
                        "backend": backend.name(), "threads": threads, "mode": mode.name(), "batch": batch,
                        "samples_per_second": rate, "gflops": flops / 1e9,
                    }));
                }
            }
        }
    }
    // Measured again after the cells, and the better kept: a peak taken while
    // another job held the core would make fractions above one.
    let peak = peak.max(peak_flops_per_core().0);
    for r in &mut rows {
        let threads = r["threads"].as_f64().unwrap_or(1.0);
        r["fraction_of_peak"] = (r["gflops"].as_f64().unwrap_or(0.0) * 1e9 / (peak * threads)).into();
    }
    if args.json {
        println!(
            "{}",
            serde_json::json!({ "peak_gflops_per_core": peak / 1e9, "peak_isa": isa, "rows": rows })
        );
        return Ok(());
    }
    println!(
        "peak {:.1} GFLOP/s per core ({isa}, measured with an FMA loop)",
        peak / 1e9
    );
    println!(
        "{:<8} {:>7} {:<7} {:>6} {:>14} {:>8} {:>7}",
        "backend", "threads", "mode", "batch", "samples/s", "GFLOP/s", "peak"
    );
    for r in &rows {
        println!(
            "{:<8} {:>7} {:<7} {:>6} {:>14.0} {:>8.1} {:>6.1}%",
            r["backend"].as_str().unwrap_or(""),
            r["threads"],
            r["mode"].as_str().unwrap_or(""),
            r["batch"],
            r["samples_per_second"].as_f64().unwrap_or(0.0),
            r["gflops"].as_f64().unwrap_or(0.0),
            100.0 * r["fraction_of_peak"].as_f64().unwrap_or(0.0)
        );
    }
    Ok(())
}

/// `--model DIR`, or the compiled-in model without one.
fn model_source(dir: &Option<PathBuf>) -> ModelSource {
    dir.clone().map_or(ModelSource::Shipped, ModelSource::Dir)
}

fn main() -> ExitCode {
    sss::init_logging();
    let cli = Cli::parse();
    if let Some(Err(e)) = cli.threads.map(sss::init_threads) {
        eprintln!("error: {e}");
        return ExitCode::FAILURE;
    }
    let result = match &cli.command {
        Command::Fit(args) => fit(args),
        Command::Agree(args) => agree(args, rayon::current_num_threads()),
        Command::Trace(args) => trace(args),
        Command::GenData(args) => gen_data(args),
        Command::BenchInfer(args) => bench_infer(args),
        Command::Scenes(args) => scenes(args),
        Command::Tables(args) => tables(args),
        Command::Stress(args) => stress(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
