"""`sss fit` writes row i for the file's vertex i, whatever order the faces use them in.

An icosphere is written with its vertices shuffled (and its faces too), as
OBJ with positions only, with per-position normals, with texture coordinates
indexed apart from the positions, split into several objects, and as glTF and
.glb. Row i's gradient must be vertex i's normal on the sphere (within 1 degree
at the 99th percentile), and the .npz's positions must be the file's own.
"""
import base64
import json
import struct
import subprocess

import numpy as np
import pytest

from bench.eval.unseen_meshes import icosphere

SIGMA_T, ALBEDO = "20", "0.9"


@pytest.fixture(scope="module")
def shuffled_sphere():
    """Vertices and faces of an icosphere in a random order (2562 vertices)."""
    positions, faces = icosphere(4)
    positions = positions.astype(np.float32)
    rng = np.random.default_rng(7)
    order = rng.permutation(len(positions))  # file vertex i is old vertex order[i]
    new_index = np.empty_like(order)
    new_index[order] = np.arange(len(order))
    return positions[order], new_index[faces][rng.permutation(len(faces))]


def write_obj(path, positions, faces, normals=False, texcoords=False, objects=1):
    lines = [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in positions]
    if normals:
        lines += [f"vn {x:.9g} {y:.9g} {z:.9g}" for x, y, z in positions]
    texcoord_of = np.random.default_rng(3).permutation(len(positions))
    if texcoords:
        lines += [f"vt {u:.6f} 0.5" for u in np.linspace(0, 1, len(positions))]
    for k, chunk in enumerate(np.array_split(faces, objects)):
        if objects > 1:
            lines.append(f"o part{k}")
        for tri in chunk + 1:
            if texcoords:
                corners = [f"{i}/{texcoord_of[i - 1] + 1}/{i}" if normals else f"{i}/{texcoord_of[i - 1] + 1}" for i in tri]
            else:
                corners = [f"{i}//{i}" if normals else f"{i}" for i in tri]
            lines.append("f " + " ".join(corners))
    path.write_text("\n".join(lines) + "\n")


def gltf_document(positions, faces, uri=None):
    position_bytes = positions.astype("<f4").tobytes()
    index_bytes = faces.astype("<u4").tobytes()
    blob = position_bytes + index_bytes
    buffer = {"byteLength": len(blob)}
    if uri:
        buffer["uri"] = "data:application/octet-stream;base64," + base64.b64encode(blob).decode()
    document = {
        "asset": {"version": "2.0"},
        "scene": 0,
        "scenes": [{"nodes": [0]}],
        "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}, "indices": 1}]}],
        "buffers": [buffer],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": len(position_bytes)},
            {"buffer": 0, "byteOffset": len(position_bytes), "byteLength": len(index_bytes)},
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": len(positions), "type": "VEC3",
             "min": positions.min(0).tolist(), "max": positions.max(0).tolist()},
            {"bufferView": 1, "componentType": 5125, "count": faces.size, "type": "SCALAR"},
        ],
    }
    return document, blob


def write_gltf(path, positions, faces):
    document, _ = gltf_document(positions, faces, uri=True)
    path.write_text(json.dumps(document))


def write_glb(path, positions, faces):
    document, blob = gltf_document(positions, faces)
    text = json.dumps(document).encode()
    text += b" " * (-len(text) % 4)
    blob += b"\0" * (-len(blob) % 4)
    chunks = struct.pack("<II", len(text), 0x4E4F534A) + text + struct.pack("<II", len(blob), 0x004E4942) + blob
    path.write_bytes(struct.pack("<III", 0x46546C67, 2, 12 + len(chunks)) + chunks)


def fit(sss_bin, mesh, out):
    run = subprocess.run([sss_bin, "fit", str(mesh), "--sigma-t", SIGMA_T, "--albedo", ALBEDO, "--out", str(out)],
                         capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    return run


def normal_angles(coeffs, positions):
    """Degrees between each row's gradient at its centre and the sphere's normal there."""
    gradient = coeffs[:, 1:4] / np.linalg.norm(coeffs[:, 1:4], axis=1, keepdims=True)
    normal = positions / np.linalg.norm(positions, axis=1, keepdims=True)
    return np.degrees(np.arccos(np.clip(np.sum(gradient * normal, axis=1), -1, 1)))


@pytest.mark.parametrize("layout", ["obj", "obj-normals", "obj-texcoords", "obj-texcoords-normals",
                                    "obj-objects", "gltf", "glb"])
def test_row_i_is_the_files_vertex_i(sss_bin, tmp_path, shuffled_sphere, layout):
    positions, faces = shuffled_sphere
    mesh = tmp_path / ("sphere.glb" if layout == "glb" else "sphere.gltf" if layout == "gltf" else "sphere.obj")
    if layout == "glb":
        write_glb(mesh, positions, faces)
    elif layout == "gltf":
        write_gltf(mesh, positions, faces)
    else:
        write_obj(mesh, positions, faces, normals="normals" in layout, texcoords="texcoords" in layout,
                  objects=3 if layout == "obj-objects" else 1)
    run = fit(sss_bin, mesh, tmp_path / "c.npz")
    assert "unused vertices" not in run.stdout
    data = np.load(tmp_path / "c.npz")
    assert data["coeffs"].shape == (len(positions), 20) and data["coeffs"].dtype == np.float32
    np.testing.assert_allclose(data["positions"], positions, atol=1e-6)
    angles = normal_angles(data["coeffs"], positions)
    assert np.percentile(angles, 99) < 1.0, f"p99 {np.percentile(angles, 99):.2f} degrees"
    np.testing.assert_allclose(data["normals"], positions, atol=0.02)
    # The .npy holds the same rows.
    fit(sss_bin, mesh, tmp_path / "c.npy")
    np.testing.assert_array_equal(np.load(tmp_path / "c.npy"), data["coeffs"])


def test_repeated_and_unused_vertices_keep_their_rows(sss_bin, tmp_path, shuffled_sphere):
    """A vertex that repeats another's position takes over no triangles of its
    own and one in no face is reported; both still get the row of their position."""
    positions, faces = shuffled_sphere
    repeated = positions[faces[0, 0]]
    extra = np.vstack([positions, repeated, [[0.0, 0.0, 1.0]]]).astype(np.float32)
    faces = faces.copy()
    faces[0, 0] = len(positions)  # this face uses the repeat
    mesh = tmp_path / "sphere.obj"
    write_obj(mesh, extra, faces)
    run = fit(sss_bin, mesh, tmp_path / "c.npz")
    assert "unused vertices  2 " in run.stdout, run.stdout
    data = np.load(tmp_path / "c.npz")
    assert len(data["coeffs"]) == len(extra)
    np.testing.assert_array_equal(data["positions"], extra)
    angles = normal_angles(data["coeffs"], extra)
    assert np.percentile(angles, 99) < 1.0
    assert angles[-2] < 1.0, "the repeat is fitted where it is"
