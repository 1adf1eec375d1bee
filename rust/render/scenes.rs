//! The project's scenes, built from procedural shapes so that a fresh clone
//! renders without downloads. `sss scenes` writes them to scenes/, and a test
//! checks that the committed files are exactly what this code writes.
//!
//! glTF is y-up; one unit is about a metre, the objects are 0.1-0.3 across.

use std::f32::consts::PI;

use glam::{Affine3A, Quat, Vec3};

use super::scene::SubsurfaceMedium;
use super::scene_writer::{MaterialSpec, SceneBuilder, SurfaceSpec, VolumeSpec};
use crate::error::Result;
use crate::geometry::procedural::Shape;

/// Every scene with its file stem, in the order `sss scenes` writes them.
pub fn all() -> Result<Vec<(&'static str, SceneBuilder)>> {
    Ok(vec![
        ("default", default()?),
        ("furnace", furnace()?),
        ("sphere", sphere()?),
        ("no-sss", no_sss()?),
        ("tiny", tiny()?),
    ])
}

/// Figure 1 of the paper, loosely: three soap bars and a torus of dense,
/// forward-scattering media on a grey floor under an area light.
pub fn default() -> Result<SceneBuilder> {
    let mut scene = SceneBuilder::new();
    floor_and_light(&mut scene)?;
    let soap = |attenuation_color: Vec3, attenuation_distance: f32, multiscatter_color: Vec3, ior: f32| MaterialSpec {
        surface: SurfaceSpec::Volume(VolumeSpec {
            attenuation_color,
            attenuation_distance,
            multiscatter_color,
            scatter_anisotropy: 0.9,
            ior,
        }),
        emission: Vec3::ZERO,
    };
    let bars = [
        (
            "soap-amber",
            soap(Vec3::new(0.3, 0.25, 0.2), 0.0005, Vec3::new(0.97, 0.8, 0.6), 1.4),
            Vec3::new(0.09, 0.045, 0.06),
            0.03,
            Vec3::new(-0.2, 0.0, 0.02),
            20.0,
        ),
        (
            "soap-blue",
            soap(Vec3::new(0.25, 0.22, 0.2), 0.0004, Vec3::new(0.7, 0.92, 0.98), 1.5),
            Vec3::new(0.08, 0.04, 0.055),
            0.025,
            Vec3::new(0.02, 0.0, -0.12),
            -15.0,
        ),
        (
            "soap-green",
            soap(Vec3::new(0.28, 0.24, 0.3), 0.0005, Vec3::new(0.8, 0.97, 0.75), 1.33),
            Vec3::new(0.07, 0.035, 0.05),
            0.03,
            Vec3::new(0.2, 0.0, 0.05),
            40.0,
        ),
    ];
    for (name, material, half_extents, radius, at, yaw) in bars {
        let material = scene.material(name, &material);
        let mesh = Shape::RoundedBox { half_extents, radius }.mesh(8)?;
        scene.object(name, &mesh, material, on_floor(at, half_extents.y, yaw));
    }
    let milk = scene.material(
        "milk",
        &soap(Vec3::new(0.22, 0.22, 0.25), 0.0004, Vec3::new(0.99, 0.97, 0.93), 1.45),
    );
    let (major, minor) = (0.07, 0.03);
    let torus = Shape::Torus { major, minor }.mesh(6)?;
    // The torus's axis is z; lying flat puts it along y.
    let flat = Affine3A::from_quat(Quat::from_rotation_x(-PI / 2.0));
    scene.object(
        "torus",
        &torus,
        milk,
        on_floor(Vec3::new(0.0, 0.0, 0.14), minor, 0.0) * flat,
    );
    scene.environment_constant(Vec3::splat(0.08));
    overview_camera(&mut scene);
    Ok(scene)
}

/// A white furnace: a non-absorbing, index-matched sphere in a uniform white
/// environment must vanish (radiance 1 everywhere).
pub fn furnace() -> Result<SceneBuilder> {
    sphere_scene(
        SubsurfaceMedium {
            sigma_t: [10.0; 3],
            albedo: [1.0; 3],
            g: 0.0,
            eta: 1.0,
        },
        false,
    )
}

/// A unit sphere of a monochrome medium, lit by the environment and a sun.
pub fn sphere() -> Result<SceneBuilder> {
    sphere_scene(
        SubsurfaceMedium {
            sigma_t: [20.0; 3],
            albedo: [0.95; 3],
            g: 0.5,
            eta: 1.33,
        },
        true,
    )
}

/// Diffuse and glass only: nothing in it may need the SSS machinery.
pub fn no_sss() -> Result<SceneBuilder> {
    let mut scene = SceneBuilder::new();
    floor_and_light(&mut scene)?;
    let clay = scene.material("clay", &MaterialSpec::diffuse(Vec3::new(0.7, 0.3, 0.2)));
    let half = Vec3::splat(0.08);
    let cube = Shape::RoundedBox {
        half_extents: half,
        radius: 0.01,
    }
    .mesh(3)?;
    scene.object("box", &cube, clay, on_floor(Vec3::new(-0.12, 0.0, 0.0), half.y, 30.0));
    let glass = scene.material(
        "glass",
        &MaterialSpec {
            surface: SurfaceSpec::Dielectric { ior: 1.5 },
            emission: Vec3::ZERO,
        },
    );
    let ball = Shape::Sphere { radius: 0.08 }.mesh(8)?;
    scene.object(
        "glass-sphere",
        &ball,
        glass,
        on_floor(Vec3::new(0.12, 0.0, 0.02), 0.08, 0.0),
    );
    overview_camera(&mut scene);
    Ok(scene)
}

/// A few hundred triangles for regression images: one chromatic SSS box of
/// size 1 (sigma_t about 20) on a floor under an area light.
pub fn tiny() -> Result<SceneBuilder> {
    let mut scene = SceneBuilder::new();
    let floor = scene.material("floor", &MaterialSpec::diffuse(Vec3::splat(0.5)));
    let slab = Vec3::new(3.0, 0.05, 3.0);
    scene.object("floor", &sharp_box(slab)?, floor, on_floor(Vec3::ZERO, -slab.y, 0.0));
    let jade = scene.material(
        "jade",
        &MaterialSpec {
            surface: SurfaceSpec::Volume(VolumeSpec {
                attenuation_color: Vec3::new(0.15, 0.13, 0.11),
                attenuation_distance: 0.1,
                multiscatter_color: Vec3::new(0.8, 0.6, 0.5),
                scatter_anisotropy: 0.3,
                ior: 1.3,
            }),
            emission: Vec3::ZERO,
        },
    );
    let half = Vec3::splat(0.5);
    let cube = Shape::RoundedBox {
        half_extents: half,
        radius: 0.15,
    }
    .mesh(2)?;
    scene.object("box", &cube, jade, on_floor(Vec3::ZERO, half.y, 30.0));
    let light = scene.material("light", &MaterialSpec::emitter(Vec3::splat(12.0)));
    let panel = sharp_box(Vec3::new(0.6, 0.02, 0.6))?;
    scene.object(
        "light",
        &panel,
        light,
        Affine3A::from_translation(Vec3::new(0.0, 3.0, 0.0)),
    );
    scene.camera(
        Vec3::new(0.0, 1.8, 3.2),
        Vec3::new(0.0, 0.4, 0.0),
        Vec3::Y,
        35.0,
        4.0 / 3.0,
    );
    Ok(scene)
}

/// The unit sphere of [`furnace`] and [`sphere`] in a white environment.
fn sphere_scene(medium: SubsurfaceMedium, sun: bool) -> Result<SceneBuilder> {
    let mut scene = SceneBuilder::new();
    let material = scene.material(
        "medium",
        &MaterialSpec {
            surface: SurfaceSpec::Medium(medium),
            emission: Vec3::ZERO,
        },
    );
    let ball = Shape::Sphere { radius: 1.0 }.mesh(12)?;
    scene.object("sphere", &ball, material, Affine3A::IDENTITY);
    scene.environment_constant(Vec3::ONE);
    if sun {
        scene.directional_light("sun", Vec3::new(-0.5, -1.0, -0.3), Vec3::ONE, 2.0);
    }
    scene.camera(Vec3::new(0.0, 0.0, 4.0), Vec3::ZERO, Vec3::Y, 40.0, 1.0);
    Ok(scene)
}

/// A grey floor with its top at y = 0 and an area light 0.7 above it.
fn floor_and_light(scene: &mut SceneBuilder) -> Result<()> {
    let grey = scene.material("floor", &MaterialSpec::diffuse(Vec3::splat(0.5)));
    let slab = Vec3::new(0.8, 0.01, 0.8);
    let floor = Shape::RoundedBox {
        half_extents: slab,
        radius: 0.005,
    }
    .mesh(2)?;
    scene.object("floor", &floor, grey, on_floor(Vec3::ZERO, -slab.y, 0.0));
    let light = scene.material("light", &MaterialSpec::emitter(Vec3::new(1.0, 0.95, 0.88) * 15.0));
    let panel = sharp_box(Vec3::new(0.2, 0.005, 0.2))?;
    scene.object(
        "light",
        &panel,
        light,
        Affine3A::from_translation(Vec3::new(0.0, 0.7, 0.0)),
    );
    Ok(())
}

/// Looking down at 30 degrees onto the middle of the floor, 4:3.
fn overview_camera(scene: &mut SceneBuilder) {
    let target = Vec3::new(0.0, 0.04, 0.02);
    let (sin, cos) = (PI / 6.0).sin_cos();
    scene.camera(
        target + 0.85 * Vec3::new(0.0, sin, cos),
        target,
        Vec3::Y,
        35.0,
        4.0 / 3.0,
    );
}

fn sharp_box(half_extents: Vec3) -> Result<crate::geometry::TriangleMesh> {
    Shape::RoundedBox {
        half_extents,
        radius: 0.0,
    }
    .mesh(1)
}

/// Turned by `yaw_degrees` about y and lifted by `half_height`, so that a shape
/// centred on the origin rests on the floor at `at`.
fn on_floor(at: Vec3, half_height: f32, yaw_degrees: f32) -> Affine3A {
    Affine3A::from_rotation_translation(
        Quat::from_rotation_y(yaw_degrees.to_radians()),
        at + Vec3::Y * half_height,
    )
}
