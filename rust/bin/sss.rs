//! `sss`: the command-line front end of the library's pipeline stages.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Args, Parser, Subcommand};
use sss::descriptor::{FitOptions, VertexDescriptors};
use sss::geometry::{load::load_mesh, procedural::Shape, TriangleMesh};
use sss::medium::Medium;
use sss::{Error, Result};

#[derive(Parser)]
#[command(
    name = "sss",
    version,
    about = "Learned shape-adaptive subsurface scattering"
)]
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

#[derive(Args)]
struct FitArgs {
    #[command(flatten)]
    mesh: MeshArg,
    /// Extinction coefficient sigma_t (inverse scene units).
    #[arg(long)]
    sigma_t: f64,
    /// Single-scattering albedo in [0, 1].
    #[arg(long)]
    albedo: f64,
    /// Henyey-Greenstein anisotropy in (-1, 1).
    #[arg(long, default_value_t = 0.0)]
    g: f64,
    /// Seed of the point sampling.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Write the coefficients (vertices x 20, f32) to this .npy file.
    #[arg(long)]
    out: Option<PathBuf>,
}

fn fit(args: &FitArgs) -> Result<()> {
    let mesh = args.mesh.load()?;
    let topology = mesh.topology();
    if !topology.is_closed() {
        eprintln!(
            "warning: {}: open mesh ({} boundary edges); its descriptors describe a surface, not a volume",
            mesh.name, topology.boundary_edges
        );
    }
    let medium = Medium::new(args.sigma_t, args.albedo, args.g)?;
    let sigma_n = medium.sigma_n();
    let descriptors = VertexDescriptors::precompute(&mesh, sigma_n, &FitOptions::PAPER, args.seed)?;
    let s = &descriptors.stats;
    println!(
        "mesh             {} ({} vertices, {} triangles)",
        mesh.name,
        s.vertices,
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
        s.vertices as f64 / s.seconds
    );
    println!(
        "mean |P|         {:.3e} sigma_n (kernel-weighted, at the sampled points)",
        s.mean_abs_value
    );
    println!(
        "mean angle       {:.3} degrees between grad P and the normal (kernel-weighted)",
        s.mean_normal_angle
    );
    println!(
        "sparse kernels   {} vertices with < 20 points in the kernel",
        s.sparse_fits
    );
    println!("max pivot ratio  {:.3e}", s.max_pivot_ratio);
    if let Some(out) = &args.out {
        descriptors.write_npy(out)?;
        println!("wrote            {}", out.display());
    }
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    if let Some(threads) = cli.threads {
        if let Err(e) = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build_global()
        {
            eprintln!("error: --threads {threads}: {e}");
            return ExitCode::FAILURE;
        }
    }
    let result = match &cli.command {
        Command::Fit(args) => fit(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}
