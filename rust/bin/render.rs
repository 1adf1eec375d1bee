//! `render`: the project's main job. Renders a glTF scene (by default
//! `scenes/default.gltf` with the shipped model) to linear EXR and sRGB PNG.

#[path = "names.rs"]
mod names;

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use clap::Parser;
use names::one_of;
use sss::inference::{BackendChoice, ModelSource};
use sss::render::gltf_scene::{self, EnvironmentOverride, EnvironmentSource, LoadOptions};
use sss::render::sampler::SamplerKind;
use sss::render::{Method, RenderOptions, Renderer};
use sss::{Error, Result};

/// Longest `--time-budget` (about four months): past it `Duration` arithmetic
/// would overflow, and no render is meant to run that long.
const MAX_TIME_BUDGET: f64 = 1e7;

#[derive(Parser)]
#[command(
    name = "render",
    version,
    about = "Render a glTF scene with learned or reference subsurface scattering"
)]
struct Cli {
    /// Scene file (.gltf or .glb).
    #[arg(default_value = "scenes/default.gltf")]
    scene: PathBuf,
    /// Samples per pixel (default 64 unless a time budget is given).
    #[arg(long, value_parser = clap::value_parser!(u32).range(1..))]
    spp: Option<u32>,
    /// Render for this many seconds (whole samples per pixel, at least one).
    #[arg(long, value_name = "SECONDS")]
    time_budget: Option<f64>,
    /// Image size; the height defaults to the camera's aspect ratio.
    #[arg(long, num_args = 1..=2, value_names = ["W", "H"], default_values_t = [400])]
    res: Vec<u32>,
    /// Subsurface method for every SSS material (auto: per query, the learned model where it is
    /// in its domain and cheaper than the walk, else volpath; diffusion and pbd: the classical
    /// Christensen-Burley and photon beam diffusion baselines)
    #[arg(long, value_parser = one_of::<Method>(Method::ALL.map(Method::name)), default_value = "auto")]
    sss: Method,
    /// Inference backend of the learned model: native (the default, the faster
    /// at every batch size), onnx (ONNX Runtime), or auto (ONNX Runtime when its
    /// library is found, else native).
    #[arg(long, value_parser = one_of::<BackendChoice>(BackendChoice::ALL.map(BackendChoice::name)), default_value = "native")]
    backend: BackendChoice,
    /// Model folder (model.json and its ONNX graphs); default: the model
    /// compiled into this binary (models/ when it was built).
    #[arg(long, value_name = "DIR")]
    model: Option<PathBuf>,
    /// Worker threads (default: all cores).
    #[arg(long)]
    threads: Option<usize>,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Where each path's random numbers come from: zsobol (Owen-scrambled
    /// Sobol points, stratified per pixel) or independent (a PCG stream).
    #[arg(long, value_parser = one_of::<SamplerKind>(SamplerKind::ALL.map(SamplerKind::name)), default_value = "zsobol")]
    sampler: SamplerKind,
    /// Longest path, in scattering events.
    #[arg(long, default_value_t = 64)]
    max_depth: u32,
    /// Output image: PATH.exr and PATH.png, or FOLDER/<scene>.exr and .png for a folder (default out/<scene>.exr)
    #[arg(long)]
    out: Option<PathBuf>,
    /// Accept open meshes with a subsurface material (with a warning).
    #[arg(long)]
    allow_open: bool,
    /// Render through the file's Nth perspective camera, from 0 in node order
    /// (default: the first; a file without one is framed from +z).
    #[arg(long, value_name = "N")]
    camera: Option<usize>,
    /// Light the scene with this environment instead of the file's: a radiance
    /// map (.exr or .hdr, equirectangular) or a colour R,G,B.
    #[arg(long, value_name = "FILE|R,G,B")]
    env: Option<String>,
    /// Scale of --env.
    #[arg(long, value_name = "S", default_value_t = 1.0, requires = "env")]
    env_strength: f32,
    /// Print the statistics as one JSON object instead of the summary line.
    #[arg(long)]
    json: bool,
}

fn main() -> ExitCode {
    sss::init_logging();
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::FAILURE
        }
    }
}

/// `--env SPEC`: a file when one exists by that name, else three
/// comma-separated numbers are a colour (the loader checks the values).
fn environment(spec: &str, strength: f32) -> Result<EnvironmentOverride> {
    let source = if spec.contains(',') && !Path::new(spec).exists() {
        let values: Vec<f32> = spec
            .split(',')
            .map(|v| v.trim().parse::<f32>())
            .collect::<std::result::Result<_, _>>()
            .ok()
            .filter(|v: &Vec<f32>| v.len() == 3)
            .ok_or_else(|| Error::Other(format!("--env {spec}: expected a file or R,G,B")))?;
        EnvironmentSource::Color(glam::Vec3::from_slice(&values))
    } else {
        EnvironmentSource::Map(PathBuf::from(spec))
    };
    Ok(EnvironmentOverride { source, strength })
}

fn run(cli: Cli) -> Result<()> {
    let threads = cli
        .threads
        .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    sss::init_threads(threads)?;
    let environment = cli
        .env
        .as_deref()
        .map(|spec| environment(spec, cli.env_strength))
        .transpose()?;
    let scene = gltf_scene::load(
        &cli.scene,
        &LoadOptions {
            allow_open_sss: cli.allow_open,
            camera: cli.camera,
            environment,
        },
    )?;
    let width = cli.res[0];
    let height = match cli.res.get(1) {
        Some(&h) => h,
        None => (width as f32 / scene.camera.aspect_ratio.unwrap_or(4.0 / 3.0)).round() as u32,
    };
    if width == 0 || height == 0 || width.checked_mul(height).is_none_or(|p| p > 1 << 26) {
        return Err(Error::Other(format!(
            "--res {width} {height}: expected 1..8192 pixels a side"
        )));
    }
    let time_budget = match cli.time_budget {
        Some(s) if s > 0.0 && s <= MAX_TIME_BUDGET => Some(Duration::from_secs_f64(s)),
        Some(s) => {
            return Err(Error::Other(format!(
                "--time-budget {s:?}: expected a positive number of seconds, at most {MAX_TIME_BUDGET:e}"
            )))
        }
        None => None,
    };
    let method = cli.sss;
    let options = RenderOptions {
        width,
        height,
        spp: cli.spp.or(if time_budget.is_some() { None } else { Some(64) }),
        time_budget,
        max_depth: cli.max_depth,
        seed: cli.seed,
        sampler: cli.sampler,
        method,
        model: cli.model.map_or(ModelSource::Shipped, ModelSource::Dir),
        backend: cli.backend,
        threads,
        progress: true,
    };
    let mut renderer = Renderer::new(&scene, options)?;
    let (film, stats) = renderer.render()?;
    for warning in renderer.subsurface().fit_warnings() {
        log::warn!("{warning}");
    }
    let stem = cli.scene.file_stem().unwrap_or_default();
    let (exr, png) = image_paths(cli.out.as_deref().unwrap_or(Path::new("out/")), stem);
    film.write_exr(&exr)?;
    film.write_png(&png)?;
    if cli.json {
        let seconds = |d: Duration| d.as_secs_f64();
        let json = serde_json::json!({
            "scene": cli.scene,
            "method": method.name(),
            "sampler": cli.sampler.name(),
            "backend": stats.backend,
            "width": width,
            "height": height,
            "spp": stats.spp,
            "threads": threads,
            "seconds": seconds(stats.wall),
            "setup_seconds": seconds(stats.setup),
            "samples_per_second": stats.pixel_samples as f64 / seconds(stats.wall),
            "fit_seconds": seconds(stats.sss.fits),
            "inference_seconds": seconds(stats.sss.inference),
            "projection_seconds": seconds(stats.sss.projection),
            "walk_seconds": seconds(stats.sss.walks),
            "bssrdf_queries": stats.sss.queries,
            "projection_misses": stats.sss.projection_misses,
            "walk_failures": stats.sss.walk_failures,
            "walk_events": stats.sss.walk_events,
            "descriptor_fits": renderer.subsurface().precompute_stats().iter().map(|s| s.fits).sum::<usize>(),
            "non_finite": stats.sss.non_finite,
            "clamped_features": stats.sss.clamped_features,
            "auto_learned_share": stats.sss.learned_share(),
            "choice_seconds": seconds(stats.sss.choice),
            "exr": exr,
        });
        println!("{json}");
    } else {
        println!(
            "{} {width}x{height} --sss {method} -> {} (+ .png)\n{}",
            cli.scene.display(),
            exr.display(),
            stats.summary()
        );
    }
    Ok(())
}

/// PATH.exr and PATH.png for `--out PATH`: a trailing .exr or .png (in any
/// case) is dropped first, and any other dot belongs to the name (`--out
/// cell-0.25` writes cell-0.25.exr, not cell-0.exr). A folder, existing or
/// written with a trailing separator, gets the scene's name inside it.
fn image_paths(out: &Path, scene_stem: &std::ffi::OsStr) -> (PathBuf, PathBuf) {
    let folder = out.is_dir() || out.as_os_str().to_string_lossy().ends_with(std::path::is_separator);
    let base = if folder {
        out.join(scene_stem)
    } else {
        match out.extension().and_then(|e| e.to_str()) {
            Some(e) if e.eq_ignore_ascii_case("exr") || e.eq_ignore_ascii_case("png") => out.with_extension(""),
            _ => out.to_path_buf(),
        }
    };
    let with = |extension: &str| {
        let mut name = base.clone().into_os_string();
        name.push(extension);
        PathBuf::from(name)
    };
    (with(".exr"), with(".png"))
}
