//! The one triangle-mesh type every stage works on, and its validation.

use std::collections::HashMap;

use glam::{Affine3A, Vec3};

use crate::error::{Error, Result};

/// An indexed triangle mesh with unit per-vertex normals.
///
/// Built only through [`TriangleMesh::new`], which rejects non-finite or huge
/// ([`MAX_COORDINATE`]) coordinates and out-of-range indices, drops degenerate (zero-area) triangles, and computes
/// area-weighted vertex normals when the source has none.
#[derive(Clone, Debug)]
pub struct TriangleMesh {
    /// Name used in every message about this mesh (usually the file name).
    pub name: String,
    pub positions: Vec<Vec3>,
    pub normals: Vec<Vec3>,
    pub indices: Vec<[u32; 3]>,
    /// Degenerate triangles dropped at construction.
    pub dropped_degenerate: usize,
}

/// Edge-use counts behind the watertightness check.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Topology {
    /// Edges used by exactly one triangle.
    pub boundary_edges: usize,
    /// Edges used by more than two triangles.
    pub non_manifold_edges: usize,
    /// Edges shared by two triangles that traverse it in the same direction.
    pub inconsistent_edges: usize,
}

impl Topology {
    /// Every edge is shared by exactly two consistently oriented triangles.
    pub fn is_closed(&self) -> bool {
        self.boundary_edges == 0 && self.non_manifold_edges == 0 && self.inconsistent_edges == 0
    }
}

/// Largest coordinate magnitude accepted. A unit normal in f32 squares an edge
/// cross product, a product of four coordinates, and f32 overflows at 3.4e38:
/// past ~1e9 the normals come out zero. 1e8 leaves room for the sums of
/// area-weighted vertex normals.
pub const MAX_COORDINATE: f32 = 1e8;

/// Relative area below which a triangle counts as degenerate: |e1 x e2| <= eps * |e1| |e2|.
const DEGENERATE_SINE: f32 = 1e-7;

impl TriangleMesh {
    /// Validates and builds a mesh. `normals`, when given, must have one entry per
    /// position; zero or non-finite ones are replaced by the computed normal.
    pub fn new(
        name: impl Into<String>,
        positions: Vec<Vec3>,
        indices: Vec<[u32; 3]>,
        normals: Option<Vec<Vec3>>,
    ) -> Result<Self> {
        let name = name.into();
        if let Some(vertex) = positions.iter().position(|p| !p.is_finite()) {
            return Err(Error::NonFinite {
                mesh: name,
                vertex,
                value: positions[vertex].to_array(),
            });
        }
        if let Some(vertex) = positions.iter().position(|p| p.abs().max_element() > MAX_COORDINATE) {
            return Err(Error::HugeCoordinate {
                mesh: name,
                vertex,
                value: positions[vertex].to_array(),
                limit: MAX_COORDINATE,
            });
        }
        let count = positions.len();
        for (face, tri) in indices.iter().enumerate() {
            if let Some(&index) = tri.iter().find(|&&i| i as usize >= count) {
                return Err(Error::BadIndex {
                    mesh: name,
                    face,
                    index,
                    count,
                });
            }
        }
        let before = indices.len();
        let indices: Vec<[u32; 3]> = indices
            .into_iter()
            .filter(|t| {
                let [a, b, c] = t.map(|i| positions[i as usize]);
                let (e1, e2) = (b - a, c - a);
                let cross = e1.cross(e2).length();
                cross > DEGENERATE_SINE * e1.length() * e2.length() && cross > 0.0
            })
            .collect();
        if indices.is_empty() {
            return Err(Error::EmptyMesh { mesh: name });
        }
        let dropped_degenerate = before - indices.len();
        let computed = vertex_normals(&positions, &indices);
        let normals = match normals {
            Some(given) if given.len() == count => given
                .into_iter()
                .zip(computed)
                .map(|(n, c)| {
                    let n = n.normalize_or_zero();
                    if n == Vec3::ZERO || !n.is_finite() {
                        c
                    } else {
                        n
                    }
                })
                .collect(),
            _ => computed,
        };
        Ok(TriangleMesh {
            name,
            positions,
            normals,
            indices,
            dropped_degenerate,
        })
    }

    /// Vertices that no (non-degenerate) triangle uses.
    pub fn unused_vertices(&self) -> usize {
        let mut used = vec![false; self.positions.len()];
        for &i in self.indices.iter().flatten() {
            used[i as usize] = true;
        }
        used.iter().filter(|&&u| !u).count()
    }

    pub fn triangle(&self, face: usize) -> [Vec3; 3] {
        self.indices[face].map(|i| self.positions[i as usize])
    }

    /// Geometric (face) normal, unit length, oriented by the winding (CCW = outward).
    pub fn face_normal(&self, face: usize) -> Vec3 {
        let [a, b, c] = self.triangle(face);
        (b - a).cross(c - a).normalize()
    }

    pub fn triangle_area(&self, face: usize) -> f64 {
        let [a, b, c] = self.triangle(face).map(|p| p.as_dvec3());
        0.5 * (b - a).cross(c - a).length()
    }

    /// Total surface area A(dOmega).
    pub fn area(&self) -> f64 {
        (0..self.indices.len()).map(|f| self.triangle_area(f)).sum()
    }

    /// Axis-aligned bounds (min, max).
    pub fn bounds(&self) -> (Vec3, Vec3) {
        let used = self.indices.iter().flatten().map(|&i| self.positions[i as usize]);
        used.fold((Vec3::INFINITY, Vec3::NEG_INFINITY), |(lo, hi), p| {
            (lo.min(p), hi.max(p))
        })
    }

    /// Edge-use counts over all triangles. Vertices at bit-identical positions are
    /// welded first: formats duplicate vertices along normal and UV seams, and
    /// such a seam is closed for light even though its indices differ.
    pub fn topology(&self) -> Topology {
        let mut canonical: HashMap<[u32; 3], u32> = HashMap::with_capacity(self.positions.len());
        let weld: Vec<u32> = (0..self.positions.len() as u32)
            .map(|i| {
                *canonical
                    .entry(self.positions[i as usize].to_array().map(f32::to_bits))
                    .or_insert(i)
            })
            .collect();
        // Key: undirected edge; value: (uses a->b with a < b, uses b->a).
        let mut edges: HashMap<(u32, u32), (u32, u32)> = HashMap::with_capacity(self.indices.len() * 2);
        for tri in &self.indices {
            let tri = tri.map(|i| weld[i as usize]);
            for k in 0..3 {
                let (a, b) = (tri[k], tri[(k + 1) % 3]);
                let entry = edges.entry((a.min(b), a.max(b))).or_default();
                if a < b {
                    entry.0 += 1;
                } else {
                    entry.1 += 1;
                }
            }
        }
        let mut topology = Topology::default();
        for &(forward, backward) in edges.values() {
            match forward + backward {
                1 => topology.boundary_edges += 1,
                2 if forward != 1 => topology.inconsistent_edges += 1,
                2 => {}
                _ => topology.non_manifold_edges += 1,
            }
        }
        topology
    }

    /// Errors with the edge counts unless the mesh bounds a closed volume.
    pub fn require_closed(&self) -> Result<()> {
        let t = self.topology();
        if t.is_closed() {
            Ok(())
        } else {
            Err(Error::OpenMesh {
                mesh: self.name.clone(),
                boundary_edges: t.boundary_edges,
                non_manifold_edges: t.non_manifold_edges,
                inconsistent_edges: t.inconsistent_edges,
            })
        }
    }

    /// A copy with positions mapped by `world_from_object` and normals by its inverse transpose.
    /// A transform with negative determinant flips the winding so that outward stays outward.
    pub fn transformed(&self, world_from_object: Affine3A) -> TriangleMesh {
        let normal_matrix = world_from_object.matrix3.inverse().transpose();
        let flip = world_from_object.matrix3.determinant() < 0.0;
        TriangleMesh {
            name: self.name.clone(),
            positions: self
                .positions
                .iter()
                .map(|&p| world_from_object.transform_point3(p))
                .collect(),
            normals: self
                .normals
                .iter()
                .map(|&n| Vec3::from(normal_matrix * glam::Vec3A::from(n)).normalize_or_zero())
                .collect(),
            indices: if flip {
                self.indices.iter().map(|&[a, b, c]| [a, c, b]).collect()
            } else {
                self.indices.clone()
            },
            dropped_degenerate: self.dropped_degenerate,
        }
    }
}

/// Area-weighted vertex normals (the cross product's length is twice the area).
fn vertex_normals(positions: &[Vec3], indices: &[[u32; 3]]) -> Vec<Vec3> {
    let mut normals = vec![Vec3::ZERO; positions.len()];
    for tri in indices {
        let [a, b, c] = tri.map(|i| positions[i as usize]);
        let n = (b - a).cross(c - a);
        for &i in tri {
            normals[i as usize] += n;
        }
    }
    normals.iter().map(|n| n.normalize_or_zero()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tetrahedron() -> (Vec<Vec3>, Vec<[u32; 3]>) {
        let p = vec![Vec3::ZERO, Vec3::X, Vec3::Y, Vec3::Z];
        let i = vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]];
        (p, i)
    }

    #[test]
    fn tetrahedron_is_closed_with_outward_normals() {
        let (p, i) = tetrahedron();
        let mesh = TriangleMesh::new("tet", p, i, None).unwrap();
        assert!(mesh.topology().is_closed());
        assert!((mesh.area() - (1.5 + 3f64.sqrt() / 2.0)).abs() < 1e-6);
        let centre = Vec3::splat(0.25);
        for f in 0..4 {
            let [a, _, _] = mesh.triangle(f);
            assert!(mesh.face_normal(f).dot(a - centre) > 0.0, "face {f} points inward");
        }
    }

    #[test]
    fn open_and_flipped_faces_are_counted() {
        let (p, mut i) = tetrahedron();
        i.pop();
        let open = TriangleMesh::new("open", p.clone(), i.clone(), None).unwrap();
        assert_eq!(open.topology().boundary_edges, 3);
        assert!(matches!(
            open.require_closed(),
            Err(Error::OpenMesh { boundary_edges: 3, .. })
        ));
        i.push([1, 3, 2]);
        let flipped = TriangleMesh::new("flipped", p, i, None).unwrap();
        assert_eq!(flipped.topology().inconsistent_edges, 3);
    }

    #[test]
    fn nan_and_degenerate_input() {
        let (mut p, mut i) = tetrahedron();
        i.push([0, 1, 1]);
        let mesh = TriangleMesh::new("deg", p.clone(), i.clone(), None).unwrap();
        assert_eq!(mesh.dropped_degenerate, 1);
        assert_eq!(mesh.indices.len(), 4);
        p[2].y = f32::NAN;
        let err = TriangleMesh::new("nan.obj", p, i, None).unwrap_err().to_string();
        assert!(err.contains("nan.obj") && err.contains("vertex 2"), "{err}");
    }

    #[test]
    fn coordinates_near_the_f32_limit_are_refused_not_dropped() {
        let (p, i) = tetrahedron();
        let large: Vec<Vec3> = p.iter().map(|&v| v * MAX_COORDINATE).collect();
        let mesh = TriangleMesh::new("large", large, i.clone(), None).unwrap();
        assert_eq!(mesh.dropped_degenerate, 0);
        assert!(mesh.area().is_finite() && mesh.area() > 0.0);
        for (f, n) in (0..4)
            .map(|f| mesh.face_normal(f))
            .chain(mesh.normals.iter().copied())
            .enumerate()
        {
            assert!((n.length() - 1.0).abs() < 1e-5, "normal {f}: {n}");
        }
        // At 1e10 the f32 normals were zero; at 1e38 every cross product
        // overflowed ("no non-degenerate triangles").
        for scale in [1e10, 1e38] {
            let huge: Vec<Vec3> = p.iter().map(|&v| v * scale).collect();
            let err = TriangleMesh::new("huge.obj", huge, i.clone(), None)
                .unwrap_err()
                .to_string();
            assert!(err.contains("huge.obj") && err.contains("overflow"), "{err}");
        }
    }

    #[test]
    fn mirror_transform_keeps_normals_outward() {
        let (p, i) = tetrahedron();
        let mesh = TriangleMesh::new("tet", p, i, None).unwrap();
        let m = mesh.transformed(Affine3A::from_scale(Vec3::new(-2.0, 1.0, 1.0)));
        assert!(m.topology().is_closed());
        let centre = m.positions.iter().copied().sum::<Vec3>() / 4.0;
        for f in 0..4 {
            let [a, _, _] = m.triangle(f);
            assert!(m.face_normal(f).dot(a - centre) > 0.0);
        }
    }
}
