"""bench/mitsuba_scene.py without Mitsuba: the glTF reader follows the
loader's rules, and what write_gltf writes reads back the same."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from bench import mitsuba_scene as ms
from bench.eval.unseen_meshes import icosphere, object_scene


def test_reads_a_project_scene_as_the_loader_does(repo_root):
    scene = ms.read_gltf(repo_root / "scenes" / "tiny.gltf")
    jade = next(m for m in scene.meshes if m.material.kind == "subsurface").material
    # KHR_materials_volume: sigma_t = -ln(attenuationColor) / attenuationDistance.
    np.testing.assert_allclose(jade.medium.sigma_t, [-math.log(c) / 0.1 for c in (0.15, 0.13, 0.11)], rtol=1e-6)
    # multiscatterColor (0.8, 0.6, 0.5) inverted to single-scattering albedos, brighter than A.
    assert all(a > c for a, c in zip(jade.medium.albedo, (0.8, 0.6, 0.5)))
    assert jade.medium.g == 0.3 and abs(jade.medium.eta - 1.3) < 1e-6
    light = next(m for m in scene.meshes if max(m.material.emission) > 0).material
    np.testing.assert_allclose(light.emission, [12.0] * 3)
    assert abs(scene.camera.yfov - 0.61086524) < 1e-6
    # Node transforms are applied: the box sits at y = 0.5, the camera looks down.
    box = next(m for m in scene.meshes if m.material.kind == "subsurface")
    assert abs(box.positions[:, 1].mean() - 0.5) < 0.05
    assert scene.camera.forward[1] < 0


def test_reads_directional_lights_and_extras_media(repo_root):
    scene = ms.read_gltf(repo_root / "scenes" / "sphere.gltf")
    (medium,) = [m.material.medium for m in scene.meshes]
    assert medium.sigma_t == (20.0, 20.0, 20.0) and medium.albedo == (0.95, 0.95, 0.95)
    assert (medium.g, medium.eta) == (0.5, 1.33)
    assert scene.environment == (1.0, 1.0, 1.0)
    (light,) = scene.lights
    assert light.kind == "directional" and light.value == (2.0, 2.0, 2.0)
    assert light.direction[1] < 0


def test_written_scenes_read_back(tmp_path):
    positions, indices = icosphere(2)
    assert ms.enclosed_volume(positions, indices) > 0  # wound outward
    medium = ms.Medium((100.0,) * 3, (0.99, 0.95, 0.9), 0.3, 1.33)
    scene = object_scene(positions, indices, medium, (1.0, 0.5, 0.7))
    path = tmp_path / "scene.gltf"
    ms.write_gltf(scene, path)
    back = ms.read_gltf(path)
    assert [m.name for m in back.meshes] == ["object/object", "floor/floor", "light/light"]
    obj, floor, light = back.meshes
    np.testing.assert_allclose(obj.positions, scene.meshes[0].positions, atol=1e-6)
    np.testing.assert_array_equal(obj.indices, scene.meshes[0].indices)
    assert obj.material.medium == medium
    assert floor.material.kind == "diffuse" and floor.material.albedo == (0.5, 0.5, 0.5)
    np.testing.assert_allclose(light.material.emission, [4.0] * 3)
    # The floor faces up and the panel down, by their winding.
    for mesh, sign in ((floor, 1), (light, -1)):
        a, b, c = (mesh.positions[mesh.indices[0, k]] for k in range(3))
        assert np.sign(np.cross(b - a, c - a)[1]) == sign
    np.testing.assert_allclose(back.camera.origin, scene.camera.origin, atol=1e-9)
    np.testing.assert_allclose(back.camera.forward, np.array(scene.camera.forward), atol=1e-9)
    assert back.camera.up[1] > 0.8 and abs(np.dot(back.camera.up, back.camera.forward)) < 1e-9
    assert back.environment == (0.3, 0.3, 0.3)
    # The object is normalised: largest extent 1, resting at y = 0.
    extent = obj.positions.max(0) - obj.positions.min(0)
    assert abs(extent.max() - 1.0) < 1e-9 and abs(obj.positions[:, 1].min()) < 1e-9


def test_ply_holds_the_mesh(tmp_path):
    positions, indices = icosphere(1)
    path = tmp_path / "m.ply"
    ms.write_ply(path, positions, indices)
    data = path.read_bytes()
    header, body = data.split(b"end_header\n", 1)
    assert f"element vertex {len(positions)}".encode() in header
    assert f"element face {len(indices)}".encode() in header
    vertices = np.frombuffer(body[: 12 * len(positions)], "<f4").reshape(-1, 3)
    np.testing.assert_allclose(vertices, positions, atol=1e-6)
    faces = np.frombuffer(body[12 * len(positions) :], dtype=[("n", "u1"), ("i", "<u4", 3)])
    assert (faces["n"] == 3).all()
    np.testing.assert_array_equal(faces["i"], indices)


def test_absorbing_glass_reads_back(tmp_path):
    positions, indices = icosphere(2)
    scene = object_scene(positions, indices, ms.Medium((100.0,) * 3, (0.9,) * 3, 0.0, 1.33), (1.0, 1.0, 1.0))
    for name, absorption in (("glass", (0.5, 1.0, 2.0)), ("clear", (0.0, 0.0, 0.0))):
        scene.meshes[0].material = ms.Material(name, "dielectric", eta=1.5, absorption=absorption)
        path = tmp_path / f"{name}.gltf"
        ms.write_gltf(scene, path)
        back = ms.read_gltf(path).meshes[0].material
        assert back.kind == "dielectric" and back.eta == 1.5
        np.testing.assert_allclose(back.absorption, absorption, rtol=1e-6)
        # Clear glass is written without a volume, as the loader's default.
        assert ("KHR_materials_volume" in path.read_text()) == (name == "glass")


def test_only_the_lambertian_metallic_roughness_case_is_translated(repo_root, tmp_path):
    """A floor of the project's scenes (specularFactor 0, not metallic) is
    Mitsuba's `diffuse`; a metal or a specular layer has no like-for-like
    Mitsuba BSDF and is refused by name."""
    floor = {"name": "floor", "pbrMetallicRoughness": {"baseColorFactor": [0.5, 0.5, 0.5, 1], "metallicFactor": 0.0},
             "extensions": {"KHR_materials_specular": {"specularFactor": 0.0}}}
    assert ms._material(floor, 0).kind == "diffuse"
    for edit in ({"metallicFactor": 1.0}, {}):
        m = {"name": "chrome", "pbrMetallicRoughness": {"metallicFactor": 0.0, **edit}}
        with pytest.raises(ValueError, match="chrome"):
            ms._material(m, 0)
    scene = ms.read_gltf(repo_root / "scenes" / "default.gltf")
    assert {m.material.kind for m in scene.meshes} >= {"diffuse", "subsurface"}


def test_reads_a_diffuse_texture_and_its_texcoords(repo_root, tmp_path):
    """The textured scene's checker reaches Mitsuba as the file has it: the
    PNG's bytes, nearest filtering, repeat, and TEXCOORD_0 on the floor; a
    texture through another uv set is refused by name."""
    scene = ms.read_gltf(repo_root / "scenes" / "textured.gltf")
    floor = scene.mesh("floor/floor")
    texture = floor.material.texture
    assert texture is not None and texture.encoded.startswith(b"\x89PNG")
    assert texture.nearest and texture.wrap == "repeat"
    assert floor.texcoords is not None and floor.texcoords.shape == (len(floor.positions), 2)
    assert scene.mesh("box/box").material.texture is None
    gltf = json.loads((repo_root / "scenes" / "textured.gltf").read_text())
    gltf["materials"][0]["pbrMetallicRoughness"]["baseColorTexture"]["texCoord"] = 1
    gltf["buffers"][0]["uri"] = str(repo_root / "scenes" / "textured.bin")
    path = tmp_path / "texcoord1.gltf"
    path.write_text(json.dumps(gltf))
    with pytest.raises(ValueError, match="checker.*TEXCOORD_0"):
        ms.read_gltf(path)
