//! Mesh loaders: Wavefront OBJ (tobj) and glTF 2.0 (.gltf/.glb, gltf crate).
//!
//! Every loader ends in [`TriangleMesh::new`], so all meshes get the same checks:
//! finite coordinates, valid indices, degenerate triangles dropped and counted.

use std::collections::HashMap;
use std::path::Path;

use glam::{Mat4, Vec2, Vec3, Vec4};
use gltf::accessor::{DataType, Dimensions};

use super::mesh::TriangleMesh;
use crate::error::{Error, Result};

/// Loads a mesh file by extension, merging all its objects (for glTF: every mesh
/// instance of the default scene, in world space) into one mesh.
pub fn load_mesh(path: &Path) -> Result<TriangleMesh> {
    // tobj says only "open file failed" for a missing file.
    if std::fs::metadata(path).map_err(|e| Error::io(path, e))?.is_dir() {
        return Err(Error::file(path, "a folder, not a mesh file"));
    }
    let extension = path
        .extension()
        .and_then(|e| e.to_str())
        .map(str::to_ascii_lowercase)
        .unwrap_or_default();
    let mesh = match extension.as_str() {
        "obj" => load_obj(path)?,
        "gltf" | "glb" => load_gltf(path)?,
        _ => {
            return Err(Error::file(
                path,
                "unsupported mesh format (expected .obj, .gltf or .glb)",
            ))
        }
    };
    if mesh.dropped_degenerate > 0 {
        log::warn!(
            "{}: dropped {} degenerate triangles",
            path.display(),
            mesh.dropped_degenerate
        );
    }
    Ok(mesh)
}

fn name_of(path: &Path) -> String {
    path.display().to_string()
}

/// OBJ by position indices only: normal and texture indices would split vertices
/// along seams. File normals are used when they are per position.
///
/// Vertex i of the mesh is the file's i-th `v` line, whatever the order in
/// which faces use them (tobj numbers each object's vertices by first use), so
/// per-vertex outputs such as `sss fit`'s rows line up with the file. A vertex
/// that repeats an earlier one's exact position takes no triangles: they are
/// joined at the earlier one, as the same point of the surface.
pub fn load_obj(path: &Path) -> Result<TriangleMesh> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let options = tobj::LoadOptions {
        triangulate: true,
        single_index: false,
        ignore_points: true,
        ignore_lines: true,
    };
    // Materials are not used: no .mtl file is opened.
    let (models, _) = tobj::load_obj_buf(&mut text.as_bytes(), &options, |_| Err(tobj::LoadError::OpenFileFailed))
        .map_err(|e| Error::file(path, e.to_string()))?;
    let positions = obj_positions(path, &text)?;
    let mut first_at: HashMap<[u32; 3], u32> = HashMap::with_capacity(positions.len());
    for (i, p) in positions.iter().enumerate().rev() {
        first_at.insert(p.to_array().map(f32::to_bits), i as u32);
    }
    let mut indices = Vec::new();
    let mut file_normals = vec![None; positions.len()];
    let mut all_have_normals = true;
    for model in &models {
        let m = &model.mesh;
        let file_index = m
            .positions
            .chunks_exact(3)
            .map(|p| {
                first_at
                    .get(&[p[0], p[1], p[2]].map(f32::to_bits))
                    .copied()
                    .ok_or_else(|| Error::file(path, "a face uses a position that no `v` line holds"))
            })
            .collect::<Result<Vec<u32>>>()?;
        indices.extend(
            m.indices
                .chunks_exact(3)
                .map(|t| [t[0], t[1], t[2]].map(|i| file_index[i as usize])),
        );
        // Normals are per position only when their index stream equals the position's.
        let per_position = !m.normals.is_empty() && m.normal_indices == m.indices;
        all_have_normals &= per_position;
        if per_position {
            for (&i, n) in file_index.iter().zip(m.normals.chunks_exact(3)) {
                file_normals[i as usize] = Some(Vec3::new(n[0], n[1], n[2]));
            }
        }
    }
    if indices.is_empty() {
        return Err(Error::file(path, "no triangles"));
    }
    let normals = all_have_normals.then(|| file_normals.into_iter().map(|n| n.unwrap_or(Vec3::ZERO)).collect());
    let mut mesh = TriangleMesh::new(name_of(path), positions, indices, normals)?;
    // A repeated position is the same point of the surface, with its normal.
    for i in 0..mesh.positions.len() {
        let first = first_at[&mesh.positions[i].to_array().map(f32::to_bits)] as usize;
        mesh.normals[i] = mesh.normals[first];
    }
    Ok(mesh)
}

/// The positions of the file's `v` lines in order, parsed as tobj parses them
/// (three f32 coordinates, divided by an optional fourth, w).
fn obj_positions(path: &Path, text: &str) -> Result<Vec<Vec3>> {
    let mut positions = Vec::new();
    for line in text.lines() {
        let mut words = line.split_whitespace();
        if words.next() != Some("v") {
            continue;
        }
        let values: Vec<f32> = words
            .map(str::parse)
            .collect::<std::result::Result<_, _>>()
            .unwrap_or_default();
        let p = match values[..] {
            [x, y, z, w] => Vec3::new(x / w, y / w, z / w),
            [x, y, z] | [x, y, z, _, _, _] => Vec3::new(x, y, z),
            _ => return Err(Error::file(path, format!("unreadable `v` line '{line}'"))),
        };
        positions.push(p);
    }
    Ok(positions)
}

/// Every triangle primitive of the default (or first) scene, transformed to world space.
pub fn load_gltf(path: &Path) -> Result<TriangleMesh> {
    let (document, buffers) = import_gltf(path)?;
    let mut positions = Vec::new();
    let mut normals = Vec::new();
    let mut indices = Vec::new();
    for (node, world_from_node) in world_nodes(path, &default_scene(path, &document)?)? {
        let Some(mesh) = node.mesh() else { continue };
        for primitive in mesh.primitives() {
            let triangles = world_triangles(path, &mesh, &primitive, &buffers, world_from_node)?;
            let base = positions.len() as u32;
            positions.extend(triangles.positions);
            normals.extend(triangles.normals);
            indices.extend(triangles.indices.iter().map(|t| t.map(|i| i + base)));
        }
    }
    if indices.is_empty() {
        return Err(Error::file(path, "no triangles in the scene"));
    }
    TriangleMesh::new(name_of(path), positions, indices, Some(normals))
}

/// A glTF document and its buffers. Images are not decoded (no loader here uses
/// textures), and a buffer that cannot be read is named by its URI.
pub fn import_gltf(path: &Path) -> Result<(gltf::Document, Vec<gltf::buffer::Data>)> {
    let parse = |e: gltf::Error| Error::file(path, e.to_string());
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    check_glb_length(path, &bytes)?;
    let gltf::Gltf { document, mut blob } = gltf::Gltf::from_slice_without_validation(&bytes).map_err(parse)?;
    check_position_accessors(path, document.as_json())?;
    let document = gltf::Document::from_json(document.into_json()).map_err(parse)?;
    let base = path.parent().unwrap_or(Path::new("."));
    let mut buffers = Vec::new();
    for buffer in document.buffers() {
        let name = match buffer.source() {
            gltf::buffer::Source::Uri(uri) if !uri.starts_with("data:") => format!("buffer '{uri}'"),
            _ => format!("buffer {}", buffer.index()),
        };
        let data = gltf::buffer::Data::from_source_and_blob(buffer.source(), Some(base), &mut blob)
            .map_err(|e| Error::file(path, format!("{name}: {e}")))?;
        if data.len() < buffer.length() {
            return Err(Error::file(
                path,
                format!(
                    "{name}: {} bytes, but the file declares {}",
                    data.len(),
                    buffer.length()
                ),
            ));
        }
        buffers.push(data);
    }
    Ok((document, buffers))
}

/// A binary glTF's header declares the file's length; the gltf crate reads
/// chunks without comparing it and reports a cut-off file as "failed to fill
/// whole buffer", which names neither the cause nor the file's state.
fn check_glb_length(path: &Path, bytes: &[u8]) -> Result<()> {
    if !bytes.starts_with(b"glTF") {
        return Ok(());
    }
    let declared = bytes.get(8..12).and_then(|b| b.try_into().ok()).map(u32::from_le_bytes);
    match declared {
        Some(declared) if declared as usize <= bytes.len() => Ok(()),
        Some(declared) => Err(Error::file(
            path,
            format!(
                "truncated binary glTF: its header declares {declared} bytes, the file has {}",
                bytes.len()
            ),
        )),
        None => Err(Error::file(
            path,
            format!(
                "truncated binary glTF: {} bytes, shorter than its 12-byte header",
                bytes.len()
            ),
        )),
    }
}

/// gltf-json 1.4.1 validates a primitive's POSITION accessor by indexing the
/// accessor list before it checks the index, so an index out of range would
/// panic inside `validate`: it is checked here first.
fn check_position_accessors(path: &Path, root: &gltf::json::Root) -> Result<()> {
    let position = gltf::json::validation::Checked::Valid(gltf::json::mesh::Semantic::Positions);
    for (m, mesh) in root.meshes.iter().enumerate() {
        for (p, primitive) in mesh.primitives.iter().enumerate() {
            if let Some(index) = primitive.attributes.get(&position) {
                if index.value() >= root.accessors.len() {
                    return Err(Error::file(
                        path,
                        format!(
                            "invalid glTF: meshes[{m}].primitives[{p}].attributes.POSITION: accessor {} \
                             does not exist ({} accessors)",
                            index.value(),
                            root.accessors.len()
                        ),
                    ));
                }
            }
        }
    }
    Ok(())
}

/// The scene a file shows: its default scene, else its first.
pub fn default_scene<'a>(path: &Path, document: &'a gltf::Document) -> Result<gltf::Scene<'a>> {
    document
        .default_scene()
        .or_else(|| document.scenes().next())
        .ok_or_else(|| Error::file(path, "no scene"))
}

/// Every node of `scene` with its world transform, depth first in file order
/// (parents before children). glTF's nodes form disjoint trees, which its
/// validation does not check: a node reached twice (a cycle, which would
/// never end, or a shared child) is refused.
pub fn world_nodes<'a>(path: &Path, scene: &gltf::Scene<'a>) -> Result<Vec<(gltf::Node<'a>, Mat4)>> {
    let mut nodes = Vec::new();
    let mut reached = std::collections::HashSet::new();
    let mut stack: Vec<(gltf::Node, Mat4)> = scene.nodes().map(|n| (n, Mat4::IDENTITY)).collect();
    stack.reverse();
    while let Some((node, parent)) = stack.pop() {
        if !reached.insert(node.index()) {
            return Err(Error::file(
                path,
                format!(
                    "node {} is reached twice from the scene's roots (a cycle or a node with two parents; \
                     glTF's nodes form trees)",
                    node.index()
                ),
            ));
        }
        let world_from_node = parent * Mat4::from_cols_array_2d(&node.transform().matrix());
        let first_child = stack.len();
        stack.extend(node.children().map(|c| (c, world_from_node)));
        stack[first_child..].reverse();
        nodes.push((node, world_from_node));
    }
    Ok(nodes)
}

/// One primitive's triangles in world space, not yet validated.
pub struct WorldTriangles {
    pub positions: Vec<Vec3>,
    /// Per position; zero where the file has no normals (computed later).
    pub normals: Vec<Vec3>,
    pub indices: Vec<[u32; 3]>,
    /// Per position, each TEXCOORD_n set the file has, in order of n.
    pub texcoords: Vec<Vec<Vec2>>,
    /// Per position, COLOR_0 as linear RGBA, where the file has it.
    pub colors: Option<Vec<Vec4>>,
    /// Per position, TANGENT (xyz in world space, w the bitangent's sign),
    /// where the file has it.
    pub tangents: Option<Vec<Vec4>>,
}

/// Reads a triangle primitive under `world_from_node`: normals by the inverse
/// transpose, and the winding flipped when the transform mirrors, so that
/// outward stays outward.
pub fn world_triangles(
    path: &Path,
    mesh: &gltf::Mesh,
    primitive: &gltf::Primitive,
    buffers: &[gltf::buffer::Data],
    world_from_node: Mat4,
) -> Result<WorldTriangles> {
    let mesh_name = mesh
        .name()
        .map_or_else(|| format!("mesh {}", mesh.index()), |n| format!("mesh '{n}'"));
    if primitive.mode() != gltf::mesh::Mode::Triangles {
        return Err(Error::file(
            path,
            format!("{mesh_name}: only triangle primitives are supported"),
        ));
    }
    let float3 = [(DataType::F32, Dimensions::Vec3)];
    let Some(position) = primitive.get(&gltf::Semantic::Positions) else {
        return Err(Error::file(path, format!("{mesh_name}: primitive without POSITION")));
    };
    let at = |what: &str| format!("{mesh_name}: {what}");
    check_accessor(path, &at("POSITION"), &position, buffers, &float3)?;
    if let Some(normal) = primitive.get(&gltf::Semantic::Normals) {
        check_accessor(path, &at("NORMAL"), &normal, buffers, &float3)?;
    }
    if let Some(indices) = primitive.indices() {
        let unsigned = [DataType::U8, DataType::U16, DataType::U32].map(|t| (t, Dimensions::Scalar));
        check_accessor(path, &at("indices"), &indices, buffers, &unsigned)?;
    }
    // glTF's texture coordinates and colours: float or normalised integers.
    let sets = (0..)
        .take_while(|&n| primitive.get(&gltf::Semantic::TexCoords(n)).is_some())
        .count() as u32;
    for n in 0..sets {
        let accessor = primitive.get(&gltf::Semantic::TexCoords(n)).expect("counted above");
        let kinds = [DataType::F32, DataType::U8, DataType::U16].map(|t| (t, Dimensions::Vec2));
        check_accessor(path, &at(&format!("TEXCOORD_{n}")), &accessor, buffers, &kinds)?;
    }
    if let Some(tangent) = primitive.get(&gltf::Semantic::Tangents) {
        check_accessor(
            path,
            &at("TANGENT"),
            &tangent,
            buffers,
            &[(DataType::F32, Dimensions::Vec4)],
        )?;
    }
    if let Some(color) = primitive.get(&gltf::Semantic::Colors(0)) {
        let kinds = [DataType::F32, DataType::U8, DataType::U16]
            .into_iter()
            .flat_map(|t| [(t, Dimensions::Vec3), (t, Dimensions::Vec4)])
            .collect::<Vec<_>>();
        check_accessor(path, &at("COLOR_0"), &color, buffers, &kinds)?;
    }
    let reader = primitive.reader(|b| Some(&buffers[b.index()]));
    let Some(p) = reader.read_positions() else {
        return Err(Error::file(path, at("POSITION could not be read")));
    };
    let positions: Vec<Vec3> = p.map(|p| world_from_node.transform_point3(Vec3::from(p))).collect();
    let normal_matrix = world_from_node.inverse().transpose();
    let normals = match reader.read_normals() {
        Some(n) => n.map(|n| normal_matrix.transform_vector3(Vec3::from(n))).collect(),
        None => vec![Vec3::ZERO; positions.len()],
    };
    let local: Vec<u32> = match reader.read_indices() {
        Some(i) => i.into_u32().collect(),
        None => (0..positions.len() as u32).collect(),
    };
    if !local.len().is_multiple_of(3) {
        return Err(Error::file(
            path,
            format!("{mesh_name}: index count is not a multiple of 3"),
        ));
    }
    let texcoords: Vec<Vec<Vec2>> = (0..sets)
        .map(|n| match reader.read_tex_coords(n) {
            Some(t) => Ok(t.into_f32().map(Vec2::from).collect()),
            None => Err(Error::file(path, at(&format!("TEXCOORD_{n} could not be read")))),
        })
        .collect::<Result<_>>()?;
    let colors: Option<Vec<Vec4>> = reader
        .read_colors(0)
        .map(|c| c.into_rgba_f32().map(Vec4::from).collect());
    // A mirroring transform flips the winding (so that outward stays
    // outward) and the bitangent w n x t with the normal.
    let mirrored = world_from_node.determinant() < 0.0;
    let tangents: Option<Vec<Vec4>> = reader.read_tangents().map(|t| {
        t.map(|[x, y, z, w]| {
            let t = world_from_node.transform_vector3(Vec3::new(x, y, z));
            t.extend(if mirrored { -w } else { w })
        })
        .collect()
    });
    let counts = texcoords
        .iter()
        .map(Vec::len)
        .chain(colors.as_ref().map(Vec::len))
        .chain(tangents.as_ref().map(Vec::len));
    if let Some(count) = counts.into_iter().find(|&c| c != positions.len()) {
        return Err(Error::file(
            path,
            format!(
                "{mesh_name}: a vertex attribute has {count} elements for {} positions",
                positions.len()
            ),
        ));
    }
    if let Some(c) = colors.iter().flatten().find(|c| !c.is_finite()) {
        return Err(Error::file(path, format!("{mesh_name}: COLOR_0 holds {c}")));
    }
    let indices = local
        .chunks_exact(3)
        .map(|t| {
            if mirrored {
                [t[0], t[2], t[1]]
            } else {
                [t[0], t[1], t[2]]
            }
        })
        .collect();
    Ok(WorldTriangles {
        positions,
        normals,
        indices,
        texcoords,
        colors,
        tangents,
    })
}

/// Checks what the gltf crate's reader assumes of an accessor: a component
/// type and shape it can read (it reinterprets others, or panics on float
/// indices), a stride no shorter than an element (else it panics), and data
/// inside its buffer view and buffer (else it reads nothing, and a missing
/// index list would silently become "no indices").
fn check_accessor(
    path: &Path,
    what: &str,
    accessor: &gltf::Accessor,
    buffers: &[gltf::buffer::Data],
    allowed: &[(DataType, Dimensions)],
) -> Result<()> {
    let fail = |problem: String| {
        Err(Error::file(
            path,
            format!("{what} (accessor {}): {problem}", accessor.index()),
        ))
    };
    let kind = (accessor.data_type(), accessor.dimensions());
    if !allowed.contains(&kind) {
        let name = |(t, d): &(DataType, Dimensions)| format!("{d:?} of {t:?}");
        let expected: Vec<String> = allowed.iter().map(name).collect();
        return fail(format!("{}, expected {}", name(&kind), expected.join(" or ")));
    }
    if accessor.sparse().is_some() {
        return fail("sparse accessors are not supported".into());
    }
    let Some(view) = accessor.view() else {
        return fail("no buffer view".into());
    };
    let element = accessor.size();
    let stride = view.stride().unwrap_or(element);
    if stride < element {
        return fail(format!(
            "byteStride {stride} is shorter than one element ({element} bytes)"
        ));
    }
    let buffer = buffers[view.buffer().index()].len();
    if view.offset().checked_add(view.length()).is_none_or(|end| end > buffer) {
        return fail(format!(
            "buffer view {} (bytes {}..+{}) runs past its buffer's {buffer} bytes",
            view.index(),
            view.offset(),
            view.length()
        ));
    }
    let count = accessor.count();
    let end = count
        .checked_sub(1)
        .and_then(|n| n.checked_mul(stride))
        .and_then(|b| b.checked_add(accessor.offset()))
        .and_then(|b| b.checked_add(element));
    match end {
        None if count == 0 => fail("count 0 (glTF asks for at least 1)".into()),
        Some(end) if end <= view.length() => Ok(()),
        _ => fail(format!(
            "{count} elements from byte {} run past buffer view {}'s {} bytes",
            accessor.offset(),
            view.index(),
            view.length()
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    fn write_temp(name: &str, contents: &[u8]) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("sss-load-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(name);
        std::fs::File::create(&path).unwrap().write_all(contents).unwrap();
        path
    }

    const TET_OBJ: &str = "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n";

    #[test]
    fn obj_tetrahedron() {
        let mesh = load_mesh(&write_temp("tet.obj", TET_OBJ.as_bytes())).unwrap();
        assert_eq!(mesh.indices.len(), 4);
        assert!(mesh.topology().is_closed());
    }

    #[test]
    fn bad_files_name_the_file() {
        let nan = TET_OBJ.replace("v 1 0 0", "v nan 0 0");
        let err = load_mesh(&write_temp("nan.obj", nan.as_bytes()))
            .unwrap_err()
            .to_string();
        assert!(err.contains("nan.obj") && err.contains("non-finite"), "{err}");
        let err = load_mesh(&write_temp("broken.gltf", b"{ not json"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("broken.gltf"), "{err}");
        let err = load_mesh(&write_temp("x.stl", b"solid")).unwrap_err().to_string();
        assert!(err.contains("x.stl") && err.contains("unsupported"), "{err}");
        let err = load_mesh(Path::new("/nonexistent/mesh.obj")).unwrap_err().to_string();
        assert!(err.contains("/nonexistent/mesh.obj"), "{err}");
    }

    /// A binary .glb: a tetrahedron under a node scaled by 2.
    #[test]
    fn glb_tetrahedron_with_transform() {
        let positions: [f32; 12] = [0., 0., 0., 1., 0., 0., 0., 1., 0., 0., 0., 1.];
        let indices: [u16; 12] = [0, 2, 1, 0, 1, 3, 0, 3, 2, 1, 2, 3];
        let mut bin: Vec<u8> = positions.iter().flat_map(|v| v.to_le_bytes()).collect();
        bin.extend(indices.iter().flat_map(|v| v.to_le_bytes()));
        let mut json = format!(
            r#"{{"asset":{{"version":"2.0"}},"scene":0,"scenes":[{{"nodes":[0]}}],
            "nodes":[{{"mesh":0,"scale":[2,2,2]}}],
            "meshes":[{{"primitives":[{{"attributes":{{"POSITION":0}},"indices":1}}]}}],
            "buffers":[{{"byteLength":{}}}],
            "bufferViews":[{{"buffer":0,"byteOffset":0,"byteLength":48}},{{"buffer":0,"byteOffset":48,"byteLength":24}}],
            "accessors":[{{"bufferView":0,"componentType":5126,"count":4,"type":"VEC3","min":[0,0,0],"max":[1,1,1]}},
                         {{"bufferView":1,"componentType":5123,"count":12,"type":"SCALAR"}}]}}"#,
            bin.len()
        )
        .into_bytes();
        json.resize(json.len().next_multiple_of(4), b' ');
        let mut glb = Vec::new();
        let total = 12 + 8 + json.len() + 8 + bin.len();
        for word in [0x4654_6c67u32, 2, total as u32, json.len() as u32, 0x4e4f_534a] {
            glb.extend(word.to_le_bytes());
        }
        glb.extend(&json);
        glb.extend((bin.len() as u32).to_le_bytes());
        glb.extend(0x004e_4942u32.to_le_bytes());
        glb.extend(&bin);
        let mesh = load_mesh(&write_temp("tet.glb", &glb)).unwrap();
        assert!(mesh.topology().is_closed());
        assert!((mesh.area() - 4.0 * (1.5 + 3f64.sqrt() / 2.0)).abs() < 1e-5);
    }
}
