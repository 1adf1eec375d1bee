//! Procedural closed shapes: the default geometry of a fresh clone's scenes and of
//! the training-data generator, so that nothing needs a mesh file to get started.
//!
//! Every [`Shape::mesh`] is watertight (each edge shared by exactly two triangles in
//! opposite directions), wound counter-clockwise seen from outside, built on shared
//! vertices and free of degenerate triangles, and this is checked before it is returned.
//! Most shapes are one injective, orientation-preserving map of the surface of an
//! integer lattice box, which makes closedness hold by construction; the torus is a
//! periodic grid; [`Shape::Blobby`] is a marching-tetrahedra polygonisation.
//!
//! Shapes are also written as CLI specs such as `torus:R=1,r=0.3` (see the
//! [`FromStr`] implementation), and [`Display`](fmt::Display) writes that spec back.

use std::collections::HashMap;
use std::f32::consts::FRAC_PI_4;
use std::fmt;
use std::str::FromStr;

use glam::{DVec3, UVec3, Vec2, Vec3};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;

use super::mesh::TriangleMesh;
use crate::error::{check_range, Error, Result};

/// Largest accepted tessellation resolution (a sphere then has ~50 M triangles).
const MAX_RESOLUTION: u32 = 1024;

/// Longest side of the blobby polygonisation grid, in cells, whatever the resolution,
/// so that a tiny sphere far from the others cannot blow up time and memory.
const MAX_GRID_CELLS: f32 = 256.0;

/// Most spheres of a blobby shape: its field sums every sphere at every grid
/// point, ~3.5 s per sphere at the default grid (the families draw 2 to 6).
pub const MAX_BLOBBY_SPHERES: usize = 64;

/// Relative size below which a rounded-box radius counts as 0 (or as the full half
/// extent): a sliver of rounding that thin would only make f32-degenerate triangles.
const SNAP: f32 = 1e-4;

/// A parametric closed solid. All sizes are in scene units and must be positive.
#[derive(Debug, Clone, PartialEq)]
pub enum Shape {
    /// Sphere of `radius` about the origin, tessellated as an equal-angle cube sphere
    /// (no poles, so no fans of slivers).
    Sphere { radius: f32 },
    /// Axis-aligned box `±half_extents` whose edges and corners are rounded with
    /// `radius` (0 = sharp box; at most the smallest half extent).
    RoundedBox { half_extents: Vec3, radius: f32 },
    /// Capped cylinder of `radius` along z, from `-half_height` to `half_height`.
    Cylinder { radius: f32, half_height: f32 },
    /// Torus about the z axis: tube centre-line radius `major`, tube radius
    /// `minor < major`.
    Torus { major: f32, minor: f32 },
    /// Thin wide slab: top face at z = 0, bottom at z = -`thickness`, x and y within
    /// `±half_width` (a semi-infinite medium seen from above).
    Slab { thickness: f32, half_width: f32 },
    /// Tapered block along x in `[-length/2, length/2]`, its thickness in z (centred
    /// on z = 0) going linearly from `base` at -x to `tip` at +x; its width in y is
    /// `base`, so the thick end is square. Probes thin-feature behaviour.
    Wedge { length: f32, base: f32, tip: f32 },
    /// Superellipsoid `(|x/a|^(2/e2) + |y/b|^(2/e2))^(e2/e1) + |z/c|^(2/e1) = 1` with
    /// `exponents = (e1, e2)` and `half_extents = (a, b, c)`: 1 is an ellipsoid, small
    /// values are boxy, 2 is an octahedron, larger ones are pinched.
    Superquadric { exponents: (f32, f32), half_extents: Vec3 },
    /// Union of spheres `(centre, radius)` as one closed surface (creases where they
    /// meet), e.g. from [`blobby_random`].
    Blobby { spheres: Vec<(Vec3, f32)> },
}

impl Shape {
    /// The shape's spec keyword, also used as the mesh name.
    pub fn name(&self) -> &'static str {
        match self {
            Shape::Sphere { .. } => "sphere",
            Shape::RoundedBox { .. } => "rounded-box",
            Shape::Cylinder { .. } => "cylinder",
            Shape::Torus { .. } => "torus",
            Shape::Slab { .. } => "slab",
            Shape::Wedge { .. } => "wedge",
            Shape::Superquadric { .. } => "superquadric",
            Shape::Blobby { .. } => "blobby",
        }
    }

    /// Rejects parameters that do not describe a proper solid (non-positive or
    /// non-finite sizes, a rounding radius beyond the box, a self-intersecting torus).
    pub fn validate(&self) -> Result<()> {
        match self {
            Shape::Sphere { radius } => positive("sphere r", *radius),
            Shape::RoundedBox {
                half_extents: h,
                radius,
            } => {
                positive("rounded-box x", h.x)?;
                positive("rounded-box y", h.y)?;
                positive("rounded-box z", h.z)?;
                check_range(
                    "rounded-box r",
                    shortest(*radius),
                    0.0,
                    shortest(h.min_element()),
                    "between 0 and the smallest half extent",
                )
                .map(drop)
            }
            Shape::Cylinder { radius, half_height } => {
                positive("cylinder r", *radius)?;
                positive("cylinder h", *half_height)
            }
            Shape::Torus { major, minor } => {
                positive("torus R", *major)?;
                positive("torus r", *minor)?;
                if minor < major {
                    Ok(())
                } else {
                    Err(Error::InvalidParameter {
                        name: "torus r",
                        value: shortest(*minor),
                        expected: "less than the major radius R",
                    })
                }
            }
            Shape::Slab { thickness, half_width } => {
                positive("slab t", *thickness)?;
                positive("slab w", *half_width)
            }
            Shape::Wedge { length, base, tip } => {
                positive("wedge l", *length)?;
                positive("wedge base", *base)?;
                positive("wedge tip", *tip)
            }
            Shape::Superquadric {
                exponents: (e1, e2),
                half_extents: h,
            } => {
                for (name, e) in [("superquadric e1", e1), ("superquadric e2", e2)] {
                    check_range(name, shortest(*e), 0.02, 10.0, "between 0.02 and 10")?;
                }
                positive("superquadric x", h.x)?;
                positive("superquadric y", h.y)?;
                positive("superquadric z", h.z)
            }
            Shape::Blobby { spheres } => {
                if !(1..=MAX_BLOBBY_SPHERES).contains(&spheres.len()) {
                    return Err(Error::InvalidParameter {
                        name: "blobby sphere count",
                        value: spheres.len() as f64,
                        expected: "1 to 64 spheres",
                    });
                }
                for &(centre, radius) in spheres {
                    positive("blobby sphere radius", radius)?;
                    if let Some(&c) = centre.to_array().iter().find(|c| !c.is_finite()) {
                        return Err(Error::InvalidParameter {
                            name: "blobby sphere centre",
                            value: shortest(c),
                            expected: "finite coordinates",
                        });
                    }
                }
                Ok(())
            }
        }
    }

    /// Tessellates the shape, named after it (e.g. "sphere").
    ///
    /// `resolution` (1..=1024) sets the density: curved surfaces get `8 * resolution`
    /// segments per full turn (the torus `16 * resolution` around its axis), flat spans
    /// `resolution` segments; a blobby grid cell is `0.75 / resolution` of the smallest
    /// radius (capped at 256 cells along the longest side). Errors on invalid
    /// parameters, and (never expected) if the result is not closed.
    pub fn mesh(&self, resolution: u32) -> Result<TriangleMesh> {
        self.validate()?;
        let res = check_range(
            "resolution",
            f64::from(resolution),
            1.0,
            f64::from(MAX_RESOLUTION),
            "between 1 and 1024",
        )? as u32;
        let (positions, indices) = match self {
            Shape::Sphere { radius } => rounded_box(Vec3::splat(*radius), *radius, res),
            Shape::RoundedBox { half_extents, radius } => rounded_box(*half_extents, *radius, res),
            Shape::Cylinder { radius, half_height } => lattice_surface([2 * res, 2 * res, res], |[i, j, k]| {
                let disk = *radius * square_to_disk(signed(i, res), signed(j, res));
                disk.extend(*half_height * (2.0 * k as f32 / res as f32 - 1.0))
            }),
            Shape::Torus { major, minor } => torus(*major, *minor, 16 * res, 8 * res),
            Shape::Slab { thickness, half_width } => lattice_surface([res; 3], |[i, j, k]| {
                let t = UVec3::new(i, j, k).as_vec3() / res as f32;
                let xy = *half_width * (2.0 * t.truncate() - Vec2::ONE);
                xy.extend(*thickness * (t.z - 1.0))
            }),
            Shape::Wedge { length, base, tip } => lattice_surface([res; 3], |[i, j, k]| {
                let t = UVec3::new(i, j, k).as_vec3() / res as f32 - Vec3::splat(0.5);
                let thickness = *base + (*tip - *base) * (t.x + 0.5);
                Vec3::new(*length * t.x, *base * t.y, thickness * t.z)
            }),
            Shape::Superquadric {
                exponents,
                half_extents,
            } => lattice_surface([2 * res; 3], |[i, j, k]| {
                let cube = Vec3::new(signed(i, res), signed(j, res), signed(k, res)).map(warp);
                *half_extents * superquadric_scale(cube, *exponents) * cube
            }),
            Shape::Blobby { spheres } => marching_tetrahedra(spheres, res),
        };
        let mesh = TriangleMesh::new(self.name(), positions, indices, None)?;
        mesh.require_closed()?;
        Ok(mesh)
    }
}

/// A connected union of `count` (at least one) overlapping spheres, reproducible from
/// `seed`: each new sphere hangs off a random earlier one, somewhere between mostly
/// inside it and barely touching it, so the union has lumps, narrow necks and small
/// thin protrusions — varied local geometry for training data.
pub fn blobby_random(seed: u64, count: usize) -> Shape {
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    let mut spheres = vec![(Vec3::ZERO, rng.random_range(0.35..0.6))];
    while spheres.len() < count {
        let (parent, parent_radius) = spheres[rng.random_range(0..spheres.len())];
        let radius: f32 = rng.random_range(0.12..0.45);
        let z: f32 = rng.random_range(-1.0..1.0);
        let phi = rng.random::<f32>() * std::f32::consts::TAU;
        let direction = Vec2::from_angle(phi).extend(0.0) * (1.0 - z * z).sqrt() + Vec3::Z * z;
        // Never swallowed by the parent, always overlapping it (a neck at the far end).
        let near = (parent_radius - radius).abs() + 0.3 * parent_radius.min(radius);
        let far = 0.9 * (parent_radius + radius);
        let distance = rng.random_range(near..far);
        spheres.push((parent + distance * direction, radius));
    }
    Shape::Blobby { spheres }
}

/// Errors unless `value` is finite and strictly positive.
fn positive(name: &'static str, value: f32) -> Result<()> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(Error::InvalidParameter {
            name,
            value: shortest(value),
            expected: "a positive number",
        })
    }
}

/// `value` widened to the f64 that prints the same, so that messages say 0.1 rather
/// than 0.10000000149011612 and f64 bounds such as 0.02 compare as written.
fn shortest(value: f32) -> f64 {
    value.to_string().parse().unwrap_or(f64::NAN)
}

/// Lattice index `i` in `0..=2 * half` as a coordinate in [-1, 1].
fn signed(i: u32, half: u32) -> f32 {
    i as f32 / half as f32 - 1.0
}

/// Equal-angle warp of a cube-face coordinate in [-1, 1]: with it, lattice steps on a
/// cube face subtend equal angles from the centre.
fn warp(t: f32) -> f32 {
    (FRAC_PI_4 * t).tan()
}

/// Maps the square [-1, 1]^2 onto the unit disk: concentric squares go to concentric
/// circles at the same (linear) radius, each walked at a uniform angle.
fn square_to_disk(u: f32, v: f32) -> Vec2 {
    let rho = u.abs().max(v.abs());
    if rho == 0.0 {
        return Vec2::ZERO;
    }
    rho * Vec2::new(warp(u / rho), warp(v / rho)).normalize()
}

/// Radial scale that moves `q` onto the unit superellipsoid with `exponents`. With `q`
/// on the unit cube's surface the inside-outside function is at least 1, so no power
/// under- or overflows (computed in f64 for small exponents).
fn superquadric_scale(q: Vec3, (e1, e2): (f32, f32)) -> f32 {
    let (e1, e2) = (f64::from(e1), f64::from(e2));
    let q = q.as_dvec3().abs();
    let f = (q.x.powf(2.0 / e2) + q.y.powf(2.0 / e2)).powf(e2 / e1) + q.z.powf(2.0 / e1);
    f.powf(-e1 / 2.0) as f32
}

/// Rounded box (a sphere when `radius` equals every half extent) as the Minkowski sum
/// of the inner box `half - radius` and a ball: per axis, `res` lattice steps walk each
/// rounded end and `res` more the flat middle (dropped when it is empty); a lattice
/// point goes to its inner-box point plus `radius` along the equal-angle cube-sphere
/// direction, which lies in that point's normal cone.
fn rounded_box(half: Vec3, radius: f32, res: u32) -> (Vec<Vec3>, Vec<[u32; 3]>) {
    let (radius, ends) = if radius <= SNAP * half.min_element() {
        (0.0, 0)
    } else {
        (radius, res)
    };
    let axes = half.to_array().map(|h| {
        let inner = h - radius;
        if inner <= SNAP * h {
            (0.0, 0)
        } else {
            (inner, res)
        }
    });
    let n = axes.map(|(_, flat)| 2 * ends + flat);
    lattice_surface(n, |p| {
        let mut inner = [0.0; 3];
        let mut direction = [0.0; 3];
        for axis in 0..3 {
            let (half_inner, flat) = axes[axis];
            let i = p[axis];
            (inner[axis], direction[axis]) = if i < ends {
                (-half_inner, signed(i, ends))
            } else if i > ends + flat {
                (half_inner, (i - ends - flat) as f32 / ends as f32)
            } else if flat == 0 {
                (0.0, 0.0)
            } else {
                let s = (i - ends) as f32 / flat as f32;
                (half_inner * (2.0 * s - 1.0), 0.0)
            };
        }
        let direction = Vec3::from(direction).map(warp).normalize_or_zero();
        Vec3::from(inner) + radius * direction
    })
}

/// The surface of the lattice box `{0..=n[0]} x {0..=n[1]} x {0..=n[2]}`: one shared
/// vertex per boundary lattice point, placed by `place`, and two triangles per boundary
/// unit square, wound counter-clockwise seen from outside the box. Any injective,
/// orientation-preserving `place` thus gives a closed, outward-wound mesh.
fn lattice_surface(n: [u32; 3], place: impl Fn([u32; 3]) -> Vec3) -> (Vec<Vec3>, Vec<[u32; 3]>) {
    let mut ids: HashMap<[u32; 3], u32> = HashMap::new();
    let mut positions = Vec::new();
    let mut indices = Vec::new();
    for a in 0..3 {
        // (b, c) cyclic after a, so e_b x e_c = e_a: the max face's (u, v) square is CCW.
        let (b, c) = ((a + 1) % 3, (a + 2) % 3);
        for side in [0, n[a]] {
            for u in 0..n[b] {
                for v in 0..n[c] {
                    let mut square = [(u, v), (u + 1, v), (u + 1, v + 1), (u, v + 1)];
                    if side == 0 {
                        square.reverse();
                    }
                    let quad = square.map(|(u, v)| {
                        let mut p = [0; 3];
                        (p[a], p[b], p[c]) = (side, u, v);
                        *ids.entry(p).or_insert_with(|| {
                            positions.push(place(p));
                            (positions.len() - 1) as u32
                        })
                    });
                    push_quad(&mut indices, &positions, quad);
                }
            }
        }
    }
    (positions, indices)
}

/// Torus as a periodic `around x tube` grid (u around z, v around the tube; the
/// (u, v) square is CCW seen from outside).
fn torus(major: f32, minor: f32, around: u32, tube: u32) -> (Vec<Vec3>, Vec<[u32; 3]>) {
    let angle = |k: u32, n: u32| std::f32::consts::TAU * k as f32 / n as f32;
    let mut positions = Vec::with_capacity((around * tube) as usize);
    for u in 0..around {
        let radial = Vec2::from_angle(angle(u, around)).extend(0.0);
        for v in 0..tube {
            let (sin, cos) = angle(v, tube).sin_cos();
            positions.push((major + minor * cos) * radial + minor * sin * Vec3::Z);
        }
    }
    let id = |u: u32, v: u32| (u % around) * tube + v % tube;
    let mut indices = Vec::with_capacity(2 * positions.len());
    for u in 0..around {
        for v in 0..tube {
            let quad = [id(u, v), id(u + 1, v), id(u + 1, v + 1), id(u, v + 1)];
            push_quad(&mut indices, &positions, quad);
        }
    }
    (positions, indices)
}

/// Splits the quad `a b c d` (in winding order) along its shorter diagonal.
fn push_quad(indices: &mut Vec<[u32; 3]>, positions: &[Vec3], [a, b, c, d]: [u32; 4]) {
    let p = |i: u32| positions[i as usize];
    if p(a).distance_squared(p(c)) <= p(b).distance_squared(p(d)) {
        indices.extend([[a, b, c], [a, c, d]]);
    } else {
        indices.extend([[a, b, d], [b, c, d]]);
    }
}

/// The six tetrahedra of the Kuhn (Freudenthal) split of a unit cube, as corner codes
/// (bit k = +1 along axis k). Each is a monotone path from corner 0 to corner 7, so a
/// tetrahedron edge always runs from a corner to a superset corner, and neighbouring
/// cubes split their common face along the same diagonal.
const KUHN: [[u8; 4]; 6] = [
    [0, 1, 3, 7],
    [0, 1, 5, 7],
    [0, 2, 3, 7],
    [0, 2, 6, 7],
    [0, 4, 5, 7],
    [0, 4, 6, 7],
];

/// Polygonises the union of `spheres` (signed distance `min |p - c| - r`) by marching
/// tetrahedra on a Kuhn-split grid, two z-layers of samples at a time.
///
/// Marching tetrahedra is manifold by construction (one triangle or planar quad per
/// tetrahedron, matching on shared faces); vertices are keyed by grid edge so
/// neighbours share them; the grid is padded so that its boundary is outside. A sample
/// within `0.01 h` of zero is pushed to `+0.01 h`, which keeps every vertex at least
/// ~0.6 % of an edge away from grid points, so no triangle degenerates.
fn marching_tetrahedra(spheres: &[(Vec3, f32)], res: u32) -> (Vec<Vec3>, Vec<[u32; 3]>) {
    let lo = spheres.iter().fold(Vec3::INFINITY, |m, &(c, r)| m.min(c - r));
    let hi = spheres.iter().fold(Vec3::NEG_INFINITY, |m, &(c, r)| m.max(c + r));
    let smallest = spheres.iter().fold(f32::INFINITY, |m, s| m.min(s.1));
    let h = (0.75 * smallest / res as f32).max((hi - lo).max_element() / MAX_GRID_CELLS);
    let h = f64::from(h);
    let origin = lo.as_dvec3() - 2.0 * h;
    let cells = ((hi - lo).as_dvec3() / h).ceil().as_uvec3() + 4;
    let (nx, ny) = (cells.x as usize + 1, cells.y as usize + 1);
    let eps = 0.01 * h;
    let layer = |k: u32| -> Vec<f64> {
        let mut values = Vec::with_capacity(nx * ny);
        for j in 0..ny {
            for i in 0..nx {
                let p = origin + h * DVec3::new(i as f64, j as f64, f64::from(k));
                let d = spheres.iter().fold(f64::INFINITY, |m, &(c, r)| {
                    m.min(p.distance(c.as_dvec3()) - f64::from(r))
                });
                values.push(if d.abs() < eps { eps } else { d });
            }
        }
        values
    };
    let corner = |code: u8| DVec3::new(f64::from(code & 1), f64::from((code >> 1) & 1), f64::from(code >> 2));

    let mut edge_vertex: HashMap<u64, u32> = HashMap::new();
    let mut positions = Vec::new();
    let mut indices = Vec::new();
    let mut below = layer(0);
    for k in 0..cells.z {
        let above = layer(k + 1);
        for j in 0..cells.y as usize {
            for i in 0..cells.x as usize {
                let value = |code: u8| {
                    let layer = if code & 4 == 0 { &below } else { &above };
                    layer[(j + usize::from((code >> 1) & 1)) * nx + i + usize::from(code & 1)]
                };
                let values: [f64; 8] = std::array::from_fn(|c| value(c as u8));
                if values.iter().all(|&v| v < 0.0) || values.iter().all(|&v| v > 0.0) {
                    continue;
                }
                let cube = DVec3::new(i as f64, j as f64, f64::from(k));
                let id = ((u64::from(k) * ny as u64 + j as u64) * nx as u64 + i as u64) * 8;
                for tet in KUHN {
                    let inside = tet.map(|c| values[usize::from(c)] < 0.0);
                    let count = inside.iter().filter(|&&x| x).count();
                    if count == 0 || count == 4 {
                        continue;
                    }
                    // Vertex on tet edge (a, b): keyed by its lower corner and offset.
                    let mut vertex = |a: usize, b: usize| -> (u32, DVec3) {
                        let (lo, hi) = (tet[a.min(b)], tet[a.max(b)]);
                        let (f_lo, f_hi) = (values[usize::from(lo)], values[usize::from(hi)]);
                        let at = corner(lo) + f_lo / (f_lo - f_hi) * corner(hi ^ lo);
                        let lo_id = id
                            + 8 * (u64::from(lo & 1)
                                + u64::from((lo >> 1) & 1) * nx as u64
                                + u64::from(lo >> 2) * (nx * ny) as u64);
                        let index = *edge_vertex.entry(lo_id + u64::from(hi ^ lo)).or_insert_with(|| {
                            positions.push((origin + h * (cube + at)).as_vec3());
                            (positions.len() - 1) as u32
                        });
                        (index, at)
                    };
                    let (ins, outs): (Vec<usize>, Vec<usize>) = (0..4).partition(|&v| inside[v]);
                    let centroid = |vs: &[usize]| vs.iter().map(|&v| corner(tet[v])).sum::<DVec3>() / vs.len() as f64;
                    let outward = centroid(&outs) - centroid(&ins);
                    let mut emit = |tri: [(u32, DVec3); 3]| {
                        let [(a, pa), (b, pb), (c, pc)] = tri;
                        let flip = (pb - pa).cross(pc - pa).dot(outward) < 0.0;
                        indices.push(if flip { [a, c, b] } else { [a, b, c] });
                    };
                    match (ins.as_slice(), outs.as_slice()) {
                        (&[lone], others) | (others, &[lone]) => {
                            emit([
                                vertex(lone, others[0]),
                                vertex(lone, others[1]),
                                vertex(lone, others[2]),
                            ]);
                        }
                        (&[a, b], &[c, d]) => {
                            let q = [vertex(a, c), vertex(a, d), vertex(b, d), vertex(b, c)];
                            if q[0].1.distance_squared(q[2].1) <= q[1].1.distance_squared(q[3].1) {
                                emit([q[0], q[1], q[2]]);
                                emit([q[0], q[2], q[3]]);
                            } else {
                                emit([q[0], q[1], q[3]]);
                                emit([q[1], q[2], q[3]]);
                            }
                        }
                        _ => unreachable!("a tetrahedron with both signs has 1, 2 or 3 inside"),
                    }
                }
            }
        }
        below = above;
    }
    (positions, indices)
}

/// The `key=value` list of a shape spec; remembers which keys the parser asked for so
/// that anything else is reported as unknown.
struct Params<'a> {
    kind: &'a str,
    pairs: Vec<(&'a str, &'a str)>,
    known: Vec<&'static str>,
}

impl<'a> Params<'a> {
    fn parse(kind: &'a str, list: &'a str) -> std::result::Result<Self, String> {
        let mut pairs = Vec::new();
        for item in list.split(',').map(str::trim).filter(|item| !item.is_empty()) {
            let (key, value) = item
                .split_once('=')
                .ok_or_else(|| format!("{kind}: '{item}' is not key=value"))?;
            pairs.push((key.trim(), value.trim()));
        }
        Ok(Params {
            kind,
            pairs,
            known: Vec::new(),
        })
    }

    /// Every value given for `key` (which may repeat).
    fn all(&mut self, key: &'static str) -> Vec<&'a str> {
        self.known.push(key);
        self.pairs.iter().filter(|p| p.0 == key).map(|p| p.1).collect()
    }

    /// The value of `key` (at most once), or `default` when omitted.
    fn get<T: FromStr>(&mut self, key: &'static str, default: T) -> std::result::Result<T, String> {
        match self.all(key).as_slice() {
            [] => Ok(default),
            [value] => value
                .parse()
                .map_err(|_| format!("{}: bad value '{value}' for key '{key}'", self.kind)),
            _ => Err(format!("{}: key '{key}' given more than once", self.kind)),
        }
    }

    /// Errors on the first key nobody asked for.
    fn finish(&self) -> std::result::Result<(), String> {
        match self.pairs.iter().find(|p| !self.known.contains(&p.0)) {
            Some((key, _)) => Err(format!(
                "{}: unknown key '{key}' (expected {})",
                self.kind,
                self.known.join(", ")
            )),
            None => Ok(()),
        }
    }
}

/// Parses `kind:key=value,...`. Kinds and keys (defaults in brackets; x/y/z are half
/// extents, h a half height, w a half width):
/// `sphere:r[1]`, `rounded-box:x[1],y[1],z[1],r[a fifth of the smallest]`,
/// `cylinder:r[1],h[1]`, `torus:R[1],r[0.3]`, `slab:t[1],w[10]`,
/// `wedge:l[2],base[1],tip[0.1]`, `superquadric:e1[0.5],e2[0.5],x[1],y[1],z[1]`,
/// `blobby:seed[0],n[6]` (see [`blobby_random`]) or `blobby:s=x/y/z/r,s=...` (explicit
/// spheres). Errors name the bad key or value; invalid sizes are rejected as by
/// [`Shape::validate`].
impl FromStr for Shape {
    type Err = String;

    fn from_str(spec: &str) -> std::result::Result<Self, String> {
        let (kind, list) = spec.split_once(':').unwrap_or((spec, ""));
        let mut p = Params::parse(kind.trim(), list)?;
        let shape = match p.kind {
            "sphere" => Shape::Sphere {
                radius: p.get("r", 1.0)?,
            },
            "rounded-box" => {
                let half_extents = Vec3::new(p.get("x", 1.0)?, p.get("y", 1.0)?, p.get("z", 1.0)?);
                let radius = p.get("r", 0.2 * half_extents.min_element())?;
                Shape::RoundedBox { half_extents, radius }
            }
            "cylinder" => Shape::Cylinder {
                radius: p.get("r", 1.0)?,
                half_height: p.get("h", 1.0)?,
            },
            "torus" => Shape::Torus {
                major: p.get("R", 1.0)?,
                minor: p.get("r", 0.3)?,
            },
            "slab" => Shape::Slab {
                thickness: p.get("t", 1.0)?,
                half_width: p.get("w", 10.0)?,
            },
            "wedge" => Shape::Wedge {
                length: p.get("l", 2.0)?,
                base: p.get("base", 1.0)?,
                tip: p.get("tip", 0.1)?,
            },
            "superquadric" => Shape::Superquadric {
                exponents: (p.get("e1", 0.5)?, p.get("e2", 0.5)?),
                half_extents: Vec3::new(p.get("x", 1.0)?, p.get("y", 1.0)?, p.get("z", 1.0)?),
            },
            "blobby" => {
                let listed = p.all("s");
                let seeded = p.pairs.iter().any(|q| q.0 == "seed" || q.0 == "n");
                let seed = p.get("seed", 0u64)?;
                let count = p.get("n", 6usize)?;
                if listed.is_empty() {
                    if !(1..=MAX_BLOBBY_SPHERES).contains(&count) {
                        return Err(format!(
                            "blobby: n = {count}, expected 1 to {MAX_BLOBBY_SPHERES} spheres"
                        ));
                    }
                    blobby_random(seed, count)
                } else if seeded {
                    return Err("blobby: give either s=x/y/z/r spheres or seed/n, not both".into());
                } else {
                    let spheres = listed
                        .iter()
                        .map(|s| parse_sphere(s))
                        .collect::<std::result::Result<_, _>>()?;
                    Shape::Blobby { spheres }
                }
            }
            other => {
                return Err(format!(
                    "unknown shape '{other}' (expected sphere, rounded-box, cylinder, torus, slab, \
                     wedge, superquadric or blobby)"
                ))
            }
        };
        p.finish()?;
        shape.validate().map_err(|e| format!("{spec}: {e}"))?;
        Ok(shape)
    }
}

/// One blobby `s=x/y/z/r` sphere.
fn parse_sphere(text: &str) -> std::result::Result<(Vec3, f32), String> {
    let numbers: Vec<f32> = text
        .split('/')
        .map(|n| n.trim().parse())
        .collect::<std::result::Result<_, _>>()
        .map_err(|_| format!("blobby: bad value '{text}' for key 's' (expected x/y/z/r)"))?;
    match numbers[..] {
        [x, y, z, r] => Ok((Vec3::new(x, y, z), r)),
        _ => Err(format!("blobby: bad value '{text}' for key 's' (expected x/y/z/r)")),
    }
}

/// Writes the spec that [`FromStr`] reads back to an equal shape (a blobby as its
/// explicit sphere list), for logs and reproducible command lines.
impl fmt::Display for Shape {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:", self.name())?;
        match self {
            Shape::Sphere { radius } => write!(f, "r={radius}"),
            Shape::RoundedBox {
                half_extents: h,
                radius,
            } => write!(f, "x={},y={},z={},r={radius}", h.x, h.y, h.z),
            Shape::Cylinder { radius, half_height } => write!(f, "r={radius},h={half_height}"),
            Shape::Torus { major, minor } => write!(f, "R={major},r={minor}"),
            Shape::Slab { thickness, half_width } => write!(f, "t={thickness},w={half_width}"),
            Shape::Wedge { length, base, tip } => write!(f, "l={length},base={base},tip={tip}"),
            Shape::Superquadric {
                exponents: (e1, e2),
                half_extents: h,
            } => write!(f, "e1={e1},e2={e2},x={},y={},z={}", h.x, h.y, h.z),
            Shape::Blobby { spheres } => {
                for (k, (c, r)) in spheres.iter().enumerate() {
                    let sep = if k == 0 { "" } else { "," };
                    write!(f, "{sep}s={}/{}/{}/{r}", c.x, c.y, c.z)?;
                }
                Ok(())
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use std::f64::consts::PI;

    use super::*;

    /// Signed volume by the divergence theorem: positive iff wound outward.
    fn volume(mesh: &TriangleMesh) -> f64 {
        (0..mesh.indices.len())
            .map(|f| {
                let [a, b, c] = mesh.triangle(f).map(|p| p.as_dvec3());
                a.dot(b.cross(c)) / 6.0
            })
            .sum()
    }

    fn clean_mesh(shape: &Shape, resolution: u32) -> TriangleMesh {
        let mesh = shape
            .mesh(resolution)
            .unwrap_or_else(|e| panic!("{shape} @ {resolution}: {e}"));
        assert!(
            mesh.topology().is_closed(),
            "{shape} @ {resolution}: {:?}",
            mesh.topology()
        );
        assert_eq!(mesh.dropped_degenerate, 0, "{shape} @ {resolution}");
        assert_eq!(mesh.name, shape.name());
        assert!(mesh.positions.iter().all(|p| p.is_finite()));
        assert!(volume(&mesh) > 0.0, "{shape} @ {resolution} is wound inward");
        mesh
    }

    fn close(actual: f64, expected: f64, relative: f64, what: &str) {
        let error = (actual / expected - 1.0).abs();
        assert!(
            error <= relative,
            "{what}: {actual} vs {expected} (relative error {error:.2e})"
        );
    }

    fn all_shapes() -> Vec<Shape> {
        let specs = [
            "sphere",
            "rounded-box",
            "rounded-box:x=1,y=0.5,z=0.2,r=0",
            "rounded-box:x=1,y=0.5,z=0.2,r=0.2",
            "rounded-box:x=0.5,y=0.5,z=0.5,r=0.5",
            "cylinder:r=0.5,h=1",
            "torus:R=1,r=0.3",
            "torus:R=1,r=0.9",
            "slab:t=1,w=20",
            "wedge:l=2,base=1,tip=0.1",
            "superquadric:e1=0.3,e2=0.3,x=1,y=1,z=1",
            "superquadric:e1=1,e2=1,x=1,y=0.5,z=2",
            "superquadric:e1=2,e2=2",
            "superquadric:e1=0.1,e2=3,x=1,y=2,z=0.5",
            "blobby:seed=3,n=6",
            "blobby:s=0/0/0/1,s=1/0/0/1",
        ];
        specs.iter().map(|s| s.parse().unwrap()).collect()
    }

    #[test]
    fn every_shape_is_closed_outward_and_non_degenerate() {
        for shape in all_shapes() {
            let coarse = clean_mesh(&shape, 1);
            let fine = clean_mesh(&shape, 4);
            assert!(fine.indices.len() > coarse.indices.len(), "{shape}");
        }
    }

    #[test]
    fn sphere_volume_and_area_converge() {
        let radius = 1.5;
        let shape = Shape::Sphere { radius };
        let mesh = clean_mesh(&shape, 16);
        let r = f64::from(radius);
        close(volume(&mesh), 4.0 / 3.0 * PI * r.powi(3), 0.01, "sphere volume");
        close(mesh.area(), 4.0 * PI * r * r, 0.01, "sphere area");
        let (lo, hi) = mesh.bounds();
        assert!((hi - Vec3::splat(radius)).abs().max_element() < 1e-5 && (lo + hi).length() < 1e-5);
        let coarse = clean_mesh(&shape, 2);
        assert!(
            volume(&coarse) < volume(&mesh),
            "an inscribed mesh grows with resolution"
        );
    }

    #[test]
    fn boxes_are_exact_and_rounded_boxes_converge() {
        let h = Vec3::new(1.0, 0.5, 0.25);
        let (a, b, c) = (1.0, 0.5, 0.25);
        let sharp = clean_mesh(
            &Shape::RoundedBox {
                half_extents: h,
                radius: 0.0,
            },
            3,
        );
        close(volume(&sharp), 8.0 * a * b * c, 1e-5, "box volume");
        close(sharp.area(), 8.0 * (a * b + b * c + c * a), 1e-5, "box area");
        assert_eq!(sharp.bounds(), (-h, h));

        let radius = 0.2;
        let rounded = clean_mesh(
            &Shape::RoundedBox {
                half_extents: h,
                radius,
            },
            12,
        );
        let r = f64::from(radius);
        let (a, b, c) = (a - r, b - r, c - r);
        // Steiner: box + faces * r + quarter cylinders on edges + sphere.
        let v = 8.0 * a * b * c
            + 8.0 * (a * b + b * c + c * a) * r
            + 2.0 * PI * (a + b + c) * r * r
            + 4.0 / 3.0 * PI * r.powi(3);
        let s = 8.0 * (a * b + b * c + c * a) + 4.0 * PI * (a + b + c) * r + 4.0 * PI * r * r;
        close(volume(&rounded), v, 0.01, "rounded box volume");
        close(rounded.area(), s, 0.01, "rounded box area");
        let (lo, hi) = rounded.bounds();
        assert!((hi - h).abs().max_element() < 1e-5 && (lo + h).abs().max_element() < 1e-5);
    }

    #[test]
    fn slab_and_wedge_are_exact() {
        let slab = clean_mesh(&"slab:t=1,w=20".parse().unwrap(), 2);
        close(volume(&slab), 1600.0, 1e-5, "slab volume");
        close(slab.area(), 2.0 * 1600.0 + 4.0 * 40.0, 1e-5, "slab area");
        assert_eq!(
            slab.bounds(),
            (Vec3::new(-20.0, -20.0, -1.0), Vec3::new(20.0, 20.0, 0.0))
        );

        let wedge = clean_mesh(&"wedge:l=2,base=1,tip=0.1".parse().unwrap(), 3);
        close(volume(&wedge), 2.0 * 1.0 * (1.0 + 0.1) / 2.0, 1e-5, "wedge volume");
        let (lo, hi) = wedge.bounds();
        assert!((lo - Vec3::new(-1.0, -0.5, -0.5)).abs().max_element() < 1e-6);
        assert!((hi - Vec3::new(1.0, 0.5, 0.5)).abs().max_element() < 1e-6);
        // The thin end really is thin.
        let tip_z = wedge
            .positions
            .iter()
            .filter(|p| p.x > 0.999)
            .map(|p| p.z.abs())
            .fold(0.0, f32::max);
        assert!((tip_z - 0.05).abs() < 1e-6);
    }

    #[test]
    fn cylinder_is_the_inscribed_prism_and_converges() {
        let (radius, half_height) = (0.5, 1.0);
        let shape = Shape::Cylinder { radius, half_height };
        for res in [2, 12] {
            let mesh = clean_mesh(&shape, res);
            let (r, h, n) = (f64::from(radius), f64::from(half_height), f64::from(8 * res));
            let prism = n / 2.0 * (2.0 * PI / n).sin() * r * r * 2.0 * h;
            close(volume(&mesh), prism, 1e-5, "cylinder = inscribed prism");
            if res == 12 {
                close(volume(&mesh), PI * r * r * 2.0 * h, 0.01, "cylinder volume");
                close(
                    mesh.area(),
                    2.0 * PI * r * r + 2.0 * PI * r * 2.0 * h,
                    0.01,
                    "cylinder area",
                );
            }
        }
    }

    #[test]
    fn torus_volume_and_area_converge() {
        let (major, minor) = (1.0, 0.3);
        let mesh = clean_mesh(&Shape::Torus { major, minor }, 8);
        let (big, small) = (f64::from(major), f64::from(minor));
        close(volume(&mesh), 2.0 * PI * PI * big * small * small, 0.01, "torus volume");
        close(mesh.area(), 4.0 * PI * PI * big * small, 0.01, "torus area");
    }

    /// Gamma function by Lanczos (g = 7), enough for the superquadric volume.
    fn gamma(x: f64) -> f64 {
        const C: [f64; 9] = [
            0.999_999_999_999_809_9,
            676.520_368_121_885_1,
            -1_259.139_216_722_402_8,
            771.323_428_777_653_1,
            -176.615_029_162_140_6,
            12.507_343_278_686_905,
            -0.138_571_095_265_720_12,
            9.984_369_578_019_572e-6,
            1.505_632_735_149_311_6e-7,
        ];
        let x = x - 1.0;
        let t = x + 7.5;
        let sum = C[0] + (1..9).map(|k| C[k] / (x + k as f64)).sum::<f64>();
        (2.0 * PI).sqrt() * t.powf(x + 0.5) * (-t).exp() * sum
    }

    #[test]
    fn superquadric_volume_matches_the_beta_formula() {
        let beta = |a: f64, b: f64| gamma(a) * gamma(b) / gamma(a + b);
        assert!((gamma(5.0) - 24.0).abs() < 1e-9 && (gamma(0.5) - PI.sqrt()).abs() < 1e-9);
        for (e1, e2, tolerance) in [(1.0, 1.0, 0.01), (2.0, 2.0, 0.01), (0.5, 0.5, 0.01), (0.3, 1.5, 0.03)] {
            let half_extents = Vec3::new(1.0, 0.5, 2.0);
            let shape = Shape::Superquadric {
                exponents: (e1, e2),
                half_extents,
            };
            let mesh = clean_mesh(&shape, 16);
            let (e1, e2) = (f64::from(e1), f64::from(e2));
            let v = 2.0 * 1.0 * 0.5 * 2.0 * e1 * e2 * beta(e1 / 2.0 + 1.0, e1) * beta(e2 / 2.0, e2 / 2.0);
            close(volume(&mesh), v, tolerance, &format!("superquadric {e1},{e2} volume"));
        }
    }

    #[test]
    fn blobby_union_volume() {
        // Two unit spheres one radius apart: union = two balls minus their lens.
        let pair: Shape = "blobby:s=0/0/0/1,s=1/0/0/1".parse().unwrap();
        let mesh = clean_mesh(&pair, 4);
        let lens = PI * (4.0 + 1.0) * 1.0 / 12.0;
        close(
            volume(&mesh),
            2.0 * 4.0 / 3.0 * PI - lens,
            0.02,
            "two-sphere union volume",
        );

        // Cell 0.125 on a grid through the origin: samples lie exactly on the surface,
        // and the tangent pair's contact point is a sample too.
        let ball: Shape = "blobby:s=0/0/0/1".parse().unwrap();
        close(
            volume(&clean_mesh(&ball, 6)),
            4.0 / 3.0 * PI,
            0.02,
            "one-sphere blobby volume",
        );
        let tangent: Shape = "blobby:s=0/0/0/1,s=2/0/0/1".parse().unwrap();
        close(
            volume(&clean_mesh(&tangent, 6)),
            8.0 / 3.0 * PI,
            0.02,
            "tangent pair volume",
        );

        for seed in 0..4 {
            let shape = blobby_random(seed, 7);
            let Shape::Blobby { spheres } = &shape else {
                unreachable!()
            };
            assert_eq!(spheres.len(), 7);
            let ball = |r: f32| 4.0 / 3.0 * PI * f64::from(r).powi(3);
            let largest = spheres.iter().map(|s| ball(s.1)).fold(0.0, f64::max);
            let sum: f64 = spheres.iter().map(|s| ball(s.1)).sum();
            let v = volume(&clean_mesh(&shape, 3));
            assert!(largest < v && v < sum, "seed {seed}: {largest} < {v} < {sum}");
        }
    }

    #[test]
    fn blobby_random_is_reproducible_and_connected() {
        assert_eq!(blobby_random(5, 6), blobby_random(5, 6));
        assert_ne!(blobby_random(5, 6), blobby_random(6, 6));
        assert!(matches!(blobby_random(1, 0), Shape::Blobby { spheres } if spheres.len() == 1));
        let Shape::Blobby { spheres } = blobby_random(11, 12) else {
            unreachable!()
        };
        for (k, &(c, r)) in spheres.iter().enumerate().skip(1) {
            let touches = spheres[..k].iter().any(|&(d, s)| c.distance(d) < 0.9 * (r + s) + 1e-5);
            let inside = spheres[..k].iter().any(|&(d, s)| c.distance(d) + r <= s);
            assert!(touches && !inside, "sphere {k} is detached or swallowed");
        }
    }

    #[test]
    fn specs_round_trip() {
        for shape in all_shapes() {
            let text = shape.to_string();
            assert_eq!(text.parse::<Shape>(), Ok(shape.clone()), "{text}");
        }
        assert_eq!(
            "rounded-box:x=1,y=0.5,z=0.5,r=0.1".parse(),
            Ok(Shape::RoundedBox {
                half_extents: Vec3::new(1.0, 0.5, 0.5),
                radius: 0.1
            })
        );
        assert_eq!("torus:R=2, r=0.5".parse(), Ok(Shape::Torus { major: 2.0, minor: 0.5 }));
        assert_eq!(
            "cylinder:h=3".parse(),
            Ok(Shape::Cylinder {
                radius: 1.0,
                half_height: 3.0
            })
        );
        assert_eq!("blobby:seed=3,n=6".parse(), Ok(blobby_random(3, 6)));
        assert_eq!("blobby".parse(), Ok(blobby_random(0, 6)));
        assert_eq!(
            "wedge:l=2,base=1,tip=0.1".parse(),
            Ok(Shape::Wedge {
                length: 2.0,
                base: 1.0,
                tip: 0.1
            })
        );
    }

    #[test]
    fn bad_specs_are_rejected_with_the_culprit_named() {
        for (spec, needle) in [
            ("cube:r=1", "cube"),
            ("sphere:r=-1", "sphere r"),
            ("sphere:r=0", "sphere r"),
            ("sphere:r=abc", "'abc'"),
            ("sphere:r=inf", "sphere r"),
            ("sphere:q=1", "'q'"),
            ("sphere:r", "'r'"),
            ("sphere:r=1,r=2", "'r'"),
            ("torus:R=1,r=1.5", "torus r"),
            ("rounded-box:x=1,y=0.5,z=0.5,r=0.6", "rounded-box r"),
            ("rounded-box:r=-0.1", "rounded-box r"),
            ("cylinder:h=0", "cylinder h"),
            ("slab:t=0,w=20", "slab t"),
            ("wedge:tip=-1", "wedge tip"),
            ("superquadric:e1=0", "superquadric e1"),
            ("blobby:n=0", "n = 0"),
            ("blobby:n=65", "n = 65, expected 1 to 64"),
            ("blobby:n=4294967295", "n = 4294967295"),
            ("blobby:seed=-1", "'-1'"),
            ("blobby:s=0/0/1", "'0/0/1'"),
            ("blobby:s=0/0/0/-1", "blobby sphere radius"),
            ("blobby:s=0/0/0/1,seed=2", "not both"),
        ] {
            let err = spec.parse::<Shape>().expect_err(spec);
            assert!(err.contains(needle), "{spec}: {err}");
        }
    }

    #[test]
    fn invalid_shapes_and_resolutions_do_not_mesh() {
        assert!(matches!(
            Shape::Sphere { radius: 1.0 }.mesh(0),
            Err(Error::InvalidParameter { name: "resolution", .. })
        ));
        assert!(Shape::Sphere { radius: f32::NAN }.mesh(2).is_err());
        assert!(Shape::Blobby { spheres: vec![] }.mesh(2).is_err());
        assert!(Shape::Torus { major: 1.0, minor: 1.0 }.mesh(2).is_err());
    }
}
