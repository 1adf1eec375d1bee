//! Tangent frames for normal maps, where the file gives none: MikkTSpace
//! (Mikkelsen 2008), the algorithm glTF names and the one that bakers use,
//! so that a baked normal map reads back as it was baked.
//!
//! glTF's v runs down the image while a normal map's +Y is up, so the frame
//! is computed on (u, 1 - v), as the bakers that export glTF do: the
//! bitangent w cross(n, t) then points up the image.

use glam::{Vec2, Vec4};

use super::TriangleMesh;

/// Per corner of each face (face * 3 + k), the tangent (xyz) and the
/// bitangent's sign (w) of `mesh` under texture coordinates `uv` (one per
/// vertex), or the algorithm's complaint.
pub fn mikktspace(mesh: &TriangleMesh, uv: &[Vec2]) -> Result<Vec<Vec4>, String> {
    struct Corners<'a> {
        mesh: &'a TriangleMesh,
        uv: &'a [Vec2],
        tangents: Vec<Vec4>,
    }
    impl bevy_mikktspace::Geometry for Corners<'_> {
        fn num_faces(&self) -> usize {
            self.mesh.indices.len()
        }
        fn num_vertices_of_face(&self, _face: usize) -> usize {
            3
        }
        fn position(&self, face: usize, vert: usize) -> [f32; 3] {
            self.mesh.positions[self.mesh.indices[face][vert] as usize].to_array()
        }
        fn normal(&self, face: usize, vert: usize) -> [f32; 3] {
            self.mesh.normals[self.mesh.indices[face][vert] as usize].to_array()
        }
        fn tex_coord(&self, face: usize, vert: usize) -> [f32; 2] {
            let uv = self.uv[self.mesh.indices[face][vert] as usize];
            [uv.x, 1.0 - uv.y]
        }
        fn set_tangent(&mut self, tangent: Option<bevy_mikktspace::TangentSpace>, face: usize, vert: usize) {
            // A face without a usable uv parametrisation keeps the zero tangent,
            // and its normal map is not applied.
            if let Some(t) = tangent {
                self.tangents[3 * face + vert] = Vec4::from(t.tangent_encoded());
            }
        }
    }
    let mut corners = Corners {
        mesh,
        uv,
        tangents: vec![Vec4::ZERO; 3 * mesh.indices.len()],
    };
    bevy_mikktspace::generate_tangents(&mut corners).map_err(|e| e.to_string())?;
    Ok(corners.tangents)
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec3;

    /// On a flat quad whose u runs along +x and v down the image (-y), the
    /// tangent is +x and the bitangent, w cross(n, t), is +y: up the image.
    #[test]
    fn a_flat_quad_gets_its_uv_axes() {
        let positions = vec![
            Vec3::new(-1.0, 1.0, 0.0),
            Vec3::new(-1.0, -1.0, 0.0),
            Vec3::new(1.0, -1.0, 0.0),
            Vec3::new(1.0, 1.0, 0.0),
        ];
        let uv: Vec<Vec2> = positions
            .iter()
            .map(|p| Vec2::new(0.5 + 0.5 * p.x, 0.5 - 0.5 * p.y))
            .collect();
        let mesh = TriangleMesh::new("quad", positions, vec![[0, 1, 2], [0, 2, 3]], Some(vec![Vec3::Z; 4])).unwrap();
        for t in mikktspace(&mesh, &uv).unwrap() {
            assert!((t.truncate() - Vec3::X).length() < 1e-5, "{t}");
            let bitangent = t.w * Vec3::Z.cross(t.truncate());
            assert!((bitangent - Vec3::Y).length() < 1e-5, "{bitangent}");
        }
    }
}
