"""The project's glTF scenes as Mitsuba 3 scenes, and back: one scene
description for both renderers (issue 36; the reference of issue 34).

    scene = read_gltf(Path("scenes/sphere.gltf"))      # what `render` would see
    d = mitsuba_dict(scene, Path("out/mitsuba/sphere"))   # + PLY files there
    image = mi.render(mi.load_dict(d), spp=256)

A `Scene` is what `rust/render/gltf_scene.rs` reads from a glTF file, in world
space: triangle meshes with their materials, the first perspective camera, a
constant (or equirectangular) environment and KHR_lights_punctual lights. The
reader follows the loader's rules (docs/scenes.md): a material is subsurface
when it has KHR_materials_volume_scatter or SSS keys in its extras (sigma_t
from KHR_materials_volume, the single-scattering albedo from
multiscatterColor by the Kulla-Conty inversion, g = scatterAnisotropy, eta =
KHR_materials_ior; extras override), else a smooth dielectric when
KHR_materials_transmission has a factor > 0 (absorbing inside where
KHR_materials_volume gives an attenuation), else diffuse with
baseColorFactor where the metallic-roughness material has neither metal nor
specular layer (any other is refused); emission = emissiveFactor x emissive
strength.
`write_gltf` writes a `Scene` for `render`, so that a bench describes a scene
once, writes it as glTF, and hands both renderers what `read_gltf` makes of
that file.

In Mitsuba terms (`mitsuba_dict`):

| project | Mitsuba 3 |
|---|---|
| subsurface (sigma_t, albedo, g, eta) | `dielectric` (int_ior eta, ext_ior 1) with an `interior` `homogeneous` medium (sigma_t, albedo, `hg` phase g); face normals (the project refracts at the geometric normal) |
| dielectric (eta, absorption) | `dielectric`, face normals; where it absorbs, an `interior` `homogeneous` medium of albedo 0 |
| diffuse (albedo) | `diffuse` reflectance; the file's vertex normals where it has them (where they bend far from the facets, as on an 8-vertex box, the two renderers shade differently) |
| diffuse baseColorTexture (factor 1, TEXCOORD_0, no transform) | `bitmap` reflectance of the image file (sRGB), `nearest` or `bilinear` by magFilter, the sampler's wrap mode; u, v in the PLY as glTF has them |
| emission | an `area` emitter (one-sided, like the project's) on the shape, face normals |
| environment colour | `constant` emitter |
| environment map, strength | `envmap` scale strength, turned 180 degrees about y (the project's u is 0.5 + atan2(x, -z) / 2 pi, Mitsuba's atan2(x, -z) / 2 pi); not validated |
| point / directional light | `point` intensity / `directional` irradiance |
| spot light | `spot` (cutoff = outer cone, beam width = inner cone): Mitsuba's falloff between the cones differs from the project's |
| camera (yfov, pixel (0, 0) top left) | `perspective`, fov_axis y, box filter, linear float EXR |
| `render --sss volpath` | `volpath`, max_depth -1 (the walk inside is unbounded in both); rr_depth 5 unless given (the project's walk instead ends by absorption, with probability 1 - albedo per event) |
| units | `scale`: the scene `scale` times larger, sigma_t `scale` times smaller (Mitsuba's float32 ray offsets lose light in dense media at unit scale) |

Meshes are written as binary PLY in world space (Mitsuba reads PLY and OBJ,
not glTF). Only the Mitsuba calls need the `mitsuba` package; reading and
writing glTF need numpy alone.
"""

from __future__ import annotations

import json
import math
import struct
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

DEFAULT_ALBEDO = 0.8  # primitives without a material (the loader's)
DEFAULT_IOR = 1.5  # glTF's default index of refraction


@dataclass
class Medium:
    sigma_t: tuple[float, float, float]
    albedo: tuple[float, float, float]
    g: float
    eta: float


@dataclass
class Texture:
    encoded: bytes  # the image file's bytes (PNG or JPEG)
    nearest: bool  # magFilter NEAREST, else bilinear
    wrap: str  # "repeat", "clamp" or "mirror", both axes


@dataclass
class Material:
    name: str
    kind: str  # "diffuse", "dielectric" or "subsurface"
    albedo: tuple[float, float, float] = (0.8, 0.8, 0.8)  # diffuse
    eta: float = DEFAULT_IOR  # dielectric
    absorption: tuple[float, float, float] = (0.0, 0.0, 0.0)  # dielectric, per unit length
    medium: Medium | None = None  # subsurface
    emission: tuple[float, float, float] = (0.0, 0.0, 0.0)
    texture: Texture | None = None  # diffuse: baseColorTexture, through TEXCOORD_0


@dataclass
class Mesh:
    name: str
    positions: np.ndarray  # (n, 3) float, world space
    indices: np.ndarray  # (m, 3) int
    material: Material
    normals: np.ndarray | None = None  # (n, 3) per vertex, world space
    texcoords: np.ndarray | None = None  # (n, 2) TEXCOORD_0, glTF's (u, v): v down the image


@dataclass
class Camera:
    origin: tuple[float, float, float]
    forward: tuple[float, float, float]  # the camera's -z
    up: tuple[float, float, float]  # the camera's +y
    yfov: float  # radians, vertical
    aspect: float | None = None  # glTF aspectRatio; the image's own aspect rules


@dataclass
class Light:
    kind: str  # "point", "directional" or "spot"
    position: tuple[float, float, float]
    direction: tuple[float, float, float]  # where it shines (the node's -z)
    value: tuple[float, float, float]  # intensity (W/sr) or irradiance (W/m^2), times colour
    inner_cone: float = 0.0
    outer_cone: float = math.pi / 4


@dataclass
class Scene:
    meshes: list[Mesh]
    camera: Camera
    environment: tuple[float, float, float] | None = None  # constant radiance
    environment_map: Path | None = None
    environment_strength: float = 1.0
    lights: list[Light] = field(default_factory=list)
    source: Path | None = None

    def mesh(self, name: str) -> Mesh:
        for m in self.meshes:
            if m.name == name:
                return m
        raise KeyError(f"no mesh named {name!r} (have {[m.name for m in self.meshes]})")


# --- glTF -> Scene -----------------------------------------------------------

_COMPONENTS = {5120: "b", 5121: "B", 5122: "h", 5123: "H", 5125: "I", 5126: "f"}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}


def _accessor(gltf: dict, buffers: list[bytes], index: int) -> np.ndarray:
    a = gltf["accessors"][index]
    width = _WIDTH[a["type"]]
    dtype = np.dtype(_COMPONENTS[a["componentType"]]).newbyteorder("<")
    count = a["count"]
    if "bufferView" not in a:
        return np.zeros((count, width), dtype)
    view = gltf["bufferViews"][a["bufferView"]]
    data = buffers[view["buffer"]]
    start = view.get("byteOffset", 0) + a.get("byteOffset", 0)
    element = dtype.itemsize * width
    stride = view.get("byteStride", element)
    raw = np.frombuffer(data, np.uint8, count=(count - 1) * stride + element, offset=start)
    rows = np.lib.stride_tricks.as_strided(raw, shape=(count, element), strides=(stride, 1))
    return np.ascontiguousarray(rows).view(dtype).reshape(count, width)


def _quat_matrix(q) -> np.ndarray:
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _local(node: dict) -> np.ndarray:
    if "matrix" in node:
        return np.array(node["matrix"], float).reshape(4, 4).T  # glTF is column-major
    m = np.eye(4)
    r = _quat_matrix(node.get("rotation", [0, 0, 0, 1]))
    m[:3, :3] = r * np.array(node.get("scale", [1, 1, 1]), float)[None, :]
    m[:3, 3] = node.get("translation", [0, 0, 0])
    return m


def _albedo_from_multiscatter(a: float) -> float:
    """Kulla-Conty inversion of the KHR_materials_volume_scatter draft (the loader's)."""
    s = 4.09712 + 4.20863 * a - math.sqrt(9.59217 + 41.6808 * a + 17.7126 * a * a)
    return min(max(1.0 - s * s, 0.0), 1.0)


def _rgb(x) -> tuple[float, float, float]:
    if isinstance(x, (int, float)):
        return (float(x),) * 3
    return tuple(float(c) for c in x[:3])


_WRAP = {10497: "repeat", 33071: "clamp", 33648: "mirror"}


def _texture(gltf: dict, buffers: list[bytes], base: Path, info: dict, what: str) -> Texture:
    """The texture a textureInfo names, where Mitsuba can show it as glTF says."""
    if info.get("texCoord", 0) != 0 or "extensions" in info:
        raise ValueError(f"{what}: only TEXCOORD_0 without KHR_texture_transform is translated")
    texture = gltf["textures"][info["index"]]
    image = gltf["images"][texture["source"]]
    if "bufferView" in image:
        view = gltf["bufferViews"][image["bufferView"]]
        start = view.get("byteOffset", 0)
        encoded = buffers[view["buffer"]][start : start + view["byteLength"]]
    else:
        encoded = (base / image["uri"]).read_bytes()
    sampler = gltf.get("samplers", [])[texture["sampler"]] if "sampler" in texture else {}
    wrap_s, wrap_t = sampler.get("wrapS", 10497), sampler.get("wrapT", 10497)
    if wrap_s != wrap_t:
        raise ValueError(f"{what}: different wrap modes per axis are not translated")
    return Texture(bytes(encoded), sampler.get("magFilter") == 9728, _WRAP[wrap_s])


def _material(m: dict, index: int, texture=None) -> Material:
    name = m.get("name", f"material{index}")
    ext = m.get("extensions", {})
    extras = m.get("extras", {}) if isinstance(m.get("extras"), dict) else {}
    emission = np.array(m.get("emissiveFactor", [0, 0, 0]), float) * ext.get(
        "KHR_materials_emissive_strength", {}
    ).get("emissiveStrength", 1.0)
    ior = ext.get("KHR_materials_ior", {}).get("ior", DEFAULT_IOR)
    emission = tuple(float(c) for c in emission)
    scatter = ext.get("KHR_materials_volume_scatter")
    if scatter is not None or any(k in extras for k in ("sigma_t", "albedo", "g", "eta")):
        scatter = scatter or {}
        if "sigma_t" in extras:
            sigma_t = _rgb(extras["sigma_t"])
        else:
            volume = ext.get("KHR_materials_volume")
            if volume is None or "attenuationDistance" not in volume:
                raise ValueError(f"material {name!r}: subsurface without an extinction")
            colour = volume.get("attenuationColor", [1, 1, 1])
            sigma_t = tuple(-math.log(c) / volume["attenuationDistance"] for c in colour)
        if "albedo" in extras:
            albedo = _rgb(extras["albedo"])
        else:
            albedo = tuple(_albedo_from_multiscatter(a) for a in scatter.get("multiscatterColor", [0, 0, 0]))
        medium = Medium(
            sigma_t=sigma_t,
            albedo=albedo,
            g=float(extras.get("g", scatter.get("scatterAnisotropy", 0.0))),
            eta=float(extras.get("eta", ior)),
        )
        return Material(name, "subsurface", medium=medium, emission=emission)
    if ext.get("KHR_materials_transmission", {}).get("transmissionFactor", 0.0) > 0.0:
        volume = ext.get("KHR_materials_volume", {})
        absorption = (0.0, 0.0, 0.0)
        if "attenuationDistance" in volume:
            colour = volume.get("attenuationColor", [1, 1, 1])
            absorption = tuple(-math.log(c) / volume["attenuationDistance"] for c in colour)
        return Material(name, "dielectric", eta=float(ior), absorption=absorption, emission=emission)
    pbr = m.get("pbrMetallicRoughness", {})
    specular = ext.get("KHR_materials_specular", {}).get("specularFactor", 1.0)
    if pbr.get("metallicFactor", 1.0) > 0.0 or specular > 0.0:
        # Mitsuba's principled BSDF is another model (Disney's diffuse, its
        # own Fresnel): no like-for-like translation, so none at all.
        raise ValueError(
            f"material {name!r}: a metallic-roughness BRDF with a metal or a specular layer; "
            "only its Lambertian case (metallicFactor 0, KHR_materials_specular.specularFactor 0) is translated"
        )
    albedo = _rgb(pbr.get("baseColorFactor", [1, 1, 1, 1]))
    info = pbr.get("baseColorTexture")
    tex = texture(info, f"material {name!r}: baseColorTexture") if info is not None and texture else None
    if tex is not None and albedo != (1.0, 1.0, 1.0):
        raise ValueError(f"material {name!r}: a baseColorTexture with a factor other than 1 is not translated")
    return Material(name, "diffuse", albedo=albedo, emission=emission, texture=tex)


def read_gltf(path: Path) -> Scene:
    """The scene of a .gltf file (external or data-URI buffers) as `render` reads it."""
    path = Path(path)
    gltf = json.loads(path.read_text())
    buffers = []
    for b in gltf.get("buffers", []):
        uri = b["uri"]
        if uri.startswith("data:"):
            import base64

            buffers.append(base64.b64decode(uri.split(",", 1)[1]))
        else:
            buffers.append((path.parent / uri).read_bytes())
    def texture(info: dict, what: str) -> Texture:
        return _texture(gltf, buffers, path.parent, info, what)

    materials = [_material(m, i, texture) for i, m in enumerate(gltf.get("materials", []))]
    default = Material("default", "diffuse", albedo=(DEFAULT_ALBEDO,) * 3)
    scene_index = gltf.get("scene", 0)
    scene_json = gltf["scenes"][scene_index]
    meshes, camera, lights = [], None, []
    light_defs = gltf.get("extensions", {}).get("KHR_lights_punctual", {}).get("lights", [])

    def visit(index: int, parent: np.ndarray) -> None:
        nonlocal camera
        node = gltf["nodes"][index]
        world = parent @ _local(node)
        node_name = node.get("name", f"node{index}")
        if "mesh" in node:
            mesh = gltf["meshes"][node["mesh"]]
            primitives = mesh["primitives"]
            for k, p in enumerate(primitives):
                if p.get("mode", 4) != 4:
                    continue
                positions = _accessor(gltf, buffers, p["attributes"]["POSITION"]).astype(float)
                positions = positions @ world[:3, :3].T + world[:3, 3]
                if "indices" in p:
                    indices = _accessor(gltf, buffers, p["indices"]).reshape(-1, 3).astype(np.int64)
                else:
                    indices = np.arange(len(positions)).reshape(-1, 3)
                normals = None
                if "NORMAL" in p["attributes"]:
                    n = _accessor(gltf, buffers, p["attributes"]["NORMAL"]).astype(float)
                    n = n @ np.linalg.inv(world[:3, :3])  # inverse transpose, row vectors
                    normals = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-30)
                mesh_name = mesh.get("name", f"mesh{node['mesh']}")
                name = f"{node_name}/{mesh_name}" + (f"#{k}" if len(primitives) > 1 else "")
                material = materials[p["material"]] if "material" in p else default
                texcoords = None
                if material.texture is not None:
                    if "TEXCOORD_0" not in p["attributes"]:
                        raise ValueError(f"{name}: textured material {material.name!r} without TEXCOORD_0")
                    texcoords = _accessor(gltf, buffers, p["attributes"]["TEXCOORD_0"])
                    if texcoords.dtype.kind != "f":
                        raise ValueError(f"{name}: only float TEXCOORD_0 is translated")
                    texcoords = texcoords.astype(float)
                meshes.append(Mesh(name, positions, indices, material, normals, texcoords))
        if "camera" in node and camera is None:
            c = gltf["cameras"][node["camera"]]
            if c.get("type") == "perspective":
                r = world[:3, :3] / np.linalg.norm(world[:3, :3], axis=0)[None, :]
                camera = Camera(
                    origin=tuple(world[:3, 3]),
                    forward=tuple(-r[:, 2]),
                    up=tuple(r[:, 1]),
                    yfov=float(c["perspective"]["yfov"]),
                    aspect=c["perspective"].get("aspectRatio"),
                )
        light_ref = node.get("extensions", {}).get("KHR_lights_punctual")
        if light_ref is not None:
            ld = light_defs[light_ref["light"]]
            d = world[:3, :3] @ np.array([0.0, 0.0, -1.0])
            value = tuple(ld.get("intensity", 1.0) * c for c in ld.get("color", [1, 1, 1]))
            spot = ld.get("spot", {})
            lights.append(
                Light(
                    kind=ld["type"],
                    position=tuple(world[:3, 3]),
                    direction=tuple(d / np.linalg.norm(d)),
                    value=value,
                    inner_cone=spot.get("innerConeAngle", 0.0),
                    outer_cone=spot.get("outerConeAngle", math.pi / 4),
                )
            )
        for child in node.get("children", []):
            visit(child, world)

    for root in scene_json.get("nodes", []):
        visit(root, np.eye(4))
    if camera is None:
        raise ValueError(f"{path}: no perspective camera")
    env = None
    for extras in (scene_json.get("extras"), gltf.get("asset", {}).get("extras")):
        if isinstance(extras, dict) and "environment" in extras:
            env = extras["environment"]
            break
    scene = Scene(meshes=meshes, camera=camera, lights=lights, source=path)
    if env is not None:
        if "color" in env:
            scene.environment = _rgb(env["color"])
        else:
            scene.environment_map = path.parent / env["map"]
            scene.environment_strength = float(env.get("strength", 1.0))
    return scene


# --- Scene -> glTF -----------------------------------------------------------


def _material_json(m: Material) -> dict:
    out: dict = {"name": m.name, "pbrMetallicRoughness": {"metallicFactor": 0.0, "roughnessFactor": 1.0}}
    if m.kind == "diffuse":
        out["pbrMetallicRoughness"]["baseColorFactor"] = [*map(float, m.albedo), 1.0]
        out["extensions"] = {"KHR_materials_specular": {"specularFactor": 0.0}}
    elif m.kind == "dielectric":
        out["extensions"] = {
            "KHR_materials_transmission": {"transmissionFactor": 1.0},
            "KHR_materials_ior": {"ior": float(m.eta)},
        }
        if max(m.absorption) > 0.0:
            out["extensions"]["KHR_materials_volume"] = {
                "thicknessFactor": 1.0,
                "attenuationDistance": 1.0,
                "attenuationColor": [math.exp(-c) for c in m.absorption],
            }
    elif m.kind == "subsurface":
        md = m.medium
        # The loader's exact form: extras override the glTF extensions.
        out["extras"] = {
            "sigma_t": [float(c) for c in md.sigma_t],
            "albedo": [float(c) for c in md.albedo],
            "g": float(md.g),
            "eta": float(md.eta),
        }
    else:
        raise ValueError(f"material {m.name!r}: unknown kind {m.kind!r}")
    e = np.array(m.emission, float)
    if e.max() > 0.0:
        strength = float(e.max())
        out["emissiveFactor"] = [float(c) / strength for c in e]
        out.setdefault("extensions", {})["KHR_materials_emissive_strength"] = {"emissiveStrength": strength}
    return out


def _look_matrix(c: Camera) -> np.ndarray:
    f = np.array(c.forward, float)
    f /= np.linalg.norm(f)
    right = np.cross(f, np.array(c.up, float))
    right /= np.linalg.norm(right)
    up = np.cross(right, f)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = right, up, -f, c.origin
    return m


def write_gltf(scene: Scene, path: Path) -> None:
    """Writes `scene` as path (.gltf) + path.bin: meshes in world space (identity
    nodes), media in material extras, the environment in the scene's extras.
    Punctual lights and environment maps are not written."""
    if scene.lights or scene.environment_map is not None:
        raise NotImplementedError("write_gltf writes meshes, a camera and a constant environment only")
    path = Path(path)
    blob = bytearray()
    accessors, views = [], []

    def add(array: np.ndarray, component: int, kind: str, target: int, bounds: bool = False) -> int:
        data = np.ascontiguousarray(array, dtype="<f4" if component == 5126 else "<u4").tobytes()
        while len(blob) % 4:
            blob.append(0)
        views.append({"buffer": 0, "byteOffset": len(blob), "byteLength": len(data), "target": target})
        blob.extend(data)
        a = {"bufferView": len(views) - 1, "componentType": component, "count": len(array), "type": kind}
        if bounds:
            a["min"] = [float(x) for x in array.min(axis=0)]
            a["max"] = [float(x) for x in array.max(axis=0)]
        accessors.append(a)
        return len(accessors) - 1

    materials: list[Material] = []
    meshes_json, nodes = [], []
    for mesh in scene.meshes:
        if not any(mesh.material is m for m in materials):
            materials.append(mesh.material)
        material = next(i for i, m in enumerate(materials) if m is mesh.material)
        attributes = {"POSITION": add(mesh.positions, 5126, "VEC3", 34962, bounds=True)}
        if mesh.normals is not None:
            attributes["NORMAL"] = add(mesh.normals, 5126, "VEC3", 34962)
        indices = add(np.asarray(mesh.indices).reshape(-1), 5125, "SCALAR", 34963)
        meshes_json.append(
            {"name": mesh.name, "primitives": [{"attributes": attributes, "indices": indices, "material": material}]}
        )
        nodes.append({"name": mesh.name, "mesh": len(meshes_json) - 1})
    c = scene.camera
    perspective = {"yfov": float(c.yfov), "znear": 0.001}
    if c.aspect:
        perspective["aspectRatio"] = float(c.aspect)
    nodes.append(
        {"name": "camera", "camera": 0, "matrix": [float(x) for x in _look_matrix(c).T.reshape(-1)]}
    )
    used = sorted(
        {k for m in materials for k in _material_json(m).get("extensions", {})}
    )
    gltf = {
        "asset": {"version": "2.0", "generator": "learned-sss bench/mitsuba_scene.py"},
        "extensionsUsed": used,
        "scene": 0,
        "scenes": [{"nodes": list(range(len(nodes)))}],
        "nodes": nodes,
        "meshes": meshes_json,
        "materials": [_material_json(m) for m in materials],
        "cameras": [{"type": "perspective", "perspective": perspective}],
        "accessors": accessors,
        "bufferViews": views,
        "buffers": [{"byteLength": len(blob), "uri": path.with_suffix(".bin").name}],
    }
    if scene.environment is not None:
        gltf["scenes"][0]["extras"] = {"environment": {"color": [float(x) for x in scene.environment]}}
    if not used:
        del gltf["extensionsUsed"]
    path.parent.mkdir(parents=True, exist_ok=True)
    bin_tmp = path.with_suffix(".bin.tmp")
    bin_tmp.write_bytes(bytes(blob))
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(gltf, indent=1) + "\n")
    bin_tmp.replace(path.with_suffix(".bin"))
    tmp.replace(path)


# --- meshes ------------------------------------------------------------------


def read_obj(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Positions and triangles (fans for polygons) of an OBJ, by position index
    only, like the project's OBJ loader."""
    positions, faces = [], []
    for line in Path(path).read_text().splitlines():
        if line.startswith("v "):
            positions.append([float(x) for x in line.split()[1:4]])
        elif line.startswith("f "):
            idx = []
            for token in line.split()[1:]:
                i = int(token.split("/")[0])
                idx.append(i - 1 if i > 0 else len(positions) + i)
            faces.extend([idx[0], idx[k], idx[k + 1]] for k in range(1, len(idx) - 1))
    return np.array(positions, float), np.array(faces, np.int64)


def enclosed_volume(positions: np.ndarray, indices: np.ndarray) -> float:
    a, b, c = (positions[indices[:, k]] for k in range(3))
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def write_ply(
    path: Path,
    positions: np.ndarray,
    indices: np.ndarray,
    normals: np.ndarray | None = None,
    texcoords: np.ndarray | None = None,
) -> None:
    """Binary little-endian PLY (float32 positions, optional normals and
    texture coordinates u, v, uint32 faces)."""
    header = ["ply", "format binary_little_endian 1.0", f"element vertex {len(positions)}"]
    header += [f"property float {a}" for a in "xyz"]
    if normals is not None:
        header += [f"property float {a}" for a in ("nx", "ny", "nz")]
    if texcoords is not None:
        header += [f"property float {a}" for a in ("u", "v")]
    header += [f"element face {len(indices)}", "property list uchar uint vertex_indices", "end_header"]
    vertex = positions.astype("<f4")
    if normals is not None:
        vertex = np.hstack([vertex, normals.astype("<f4")])
    if texcoords is not None:
        vertex = np.hstack([vertex, texcoords.astype("<f4")])
    faces = np.zeros(len(indices), dtype=[("n", "u1"), ("i", "<u4", 3)])
    faces["n"] = 3
    faces["i"] = indices
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        f.write(("\n".join(header) + "\n").encode())
        f.write(np.ascontiguousarray(vertex).tobytes())
        f.write(faces.tobytes())
    tmp.replace(path)


# --- Scene -> Mitsuba --------------------------------------------------------


def _rgb_dict(c) -> dict:
    return {"type": "rgb", "value": [float(x) for x in c]}


def _look_at(mi, origin, target, up):
    t = mi.ScalarTransform4f
    try:
        return t().look_at(origin=origin, target=target, up=up)  # Mitsuba >= 3.5
    except TypeError:
        return t.look_at(origin=origin, target=target, up=up)


def mitsuba_dict(
    scene: Scene,
    mesh_folder: Path,
    width: int,
    height: int,
    *,
    max_depth: int = -1,
    rr_depth: int = 5,
    mask: list[str] | None = None,
    spp: int = 64,
    scale: float = 1.0,
) -> dict:
    """A Mitsuba 3 scene dict of `scene` at width x height, its meshes written
    as PLY under mesh_folder (a mitsuba variant must be set).

    `mask=[NAME, ...]`: the coverage scene of those meshes instead: every
    surface black, no lights but an area emitter of radiance 1 on each, path
    depth 1, so that a render is the fraction of each pixel that they cover.

    `rr_depth`: the depth from which Mitsuba's Russian roulette runs (5, its
    default). Its depth counts medium events, and each event past it survives
    with probability at most 0.99, weighted up by the inverse: in a medium of
    albedo 0.999 a walk of a thousand events returns rarely and heavily
    weighted, as fireflies. A large value turns it off (the walk still ends
    when it leaves the medium).

    `scale`: the scene in units `scale` times smaller (positions times
    `scale`, sigma_t divided by it, point and spot intensities times its
    square): the same image. Mitsuba's float32 ray offsets grow with
    (1 + |p|) and cost a dense medium light where they are not small against
    its mean free path; larger units shrink them (see
    docs/notebook/2026-12-22-mitsuba-reference.md)."""
    import mitsuba as mi

    mesh_folder = Path(mesh_folder)
    c = scene.camera
    origin = np.array(c.origin, float) * scale
    d: dict = {
        "type": "scene",
        "integrator": {"type": "path", "max_depth": 1}
        if mask
        else {"type": "volpath", "max_depth": int(max_depth), "rr_depth": int(rr_depth)},
        "sensor": {
            "type": "perspective",
            "fov_axis": "y",
            "fov": math.degrees(c.yfov),
            "near_clip": 1e-3 * scale,
            "to_world": _look_at(mi, origin.tolist(), (origin + np.array(c.forward)).tolist(), list(c.up)),
            "sampler": {"type": "independent", "sample_count": int(spp)},
            "film": {
                "type": "hdrfilm",
                "width": int(width),
                "height": int(height),
                "rfilter": {"type": "box"},
                "pixel_format": "rgb",
                "component_format": "float32",
            },
        },
    }
    black = {"type": "diffuse", "reflectance": _rgb_dict((0, 0, 0))}
    for k, mesh in enumerate(scene.meshes):
        m = mesh.material
        # The project shades diffuse surfaces with the vertex normals, and refracts
        # and emits by the geometric normal.
        smooth = m.kind == "diffuse" and mesh.normals is not None and max(m.emission) <= 0.0
        ply = mesh_folder / f"mesh{k:03d}.ply"
        texcoords = mesh.texcoords if m.texture is not None else None
        write_ply(ply, mesh.positions * scale, mesh.indices, mesh.normals if smooth else None, texcoords)
        shape: dict = {"type": "ply", "filename": str(ply.resolve()), "face_normals": not smooth}
        if mask is not None:
            shape["bsdf"] = black
            if mesh.name in mask:
                shape["emitter"] = {"type": "area", "radiance": _rgb_dict((1, 1, 1))}
        else:
            if m.kind == "diffuse" and m.texture is not None:
                image = mesh_folder / f"texture{k:03d}.png"
                image.write_bytes(m.texture.encoded)
                reflectance = {
                    "type": "bitmap",
                    "filename": str(image.resolve()),
                    "filter_type": "nearest" if m.texture.nearest else "bilinear",
                    "wrap_mode": m.texture.wrap,
                }
                shape["bsdf"] = {"type": "diffuse", "reflectance": reflectance}
            elif m.kind == "diffuse":
                shape["bsdf"] = {"type": "diffuse", "reflectance": _rgb_dict(m.albedo)}
            elif m.kind == "dielectric":
                shape["bsdf"] = {"type": "dielectric", "int_ior": float(m.eta), "ext_ior": 1.0}
                if max(m.absorption) > 0.0:
                    largest = float(max(m.absorption))
                    shape["interior"] = {
                        "type": "homogeneous",
                        "sigma_t": _rgb_dict([c / largest for c in m.absorption]),
                        "scale": largest / scale,
                        "albedo": _rgb_dict((0.0, 0.0, 0.0)),
                    }
            else:
                md = m.medium
                shape["bsdf"] = {"type": "dielectric", "int_ior": float(md.eta), "ext_ior": 1.0}
                # Mitsuba's RGB spectra lie in [0, 1]: sigma_t as a colour times `scale`.
                largest = float(max(md.sigma_t))
                shape["interior"] = {
                    "type": "homogeneous",
                    "sigma_t": _rgb_dict([c / largest for c in md.sigma_t]),
                    "scale": largest / scale,
                    "albedo": _rgb_dict(md.albedo),
                    "phase": {"type": "hg", "g": float(md.g)},
                }
            if max(m.emission) > 0.0:
                shape["emitter"] = {"type": "area", "radiance": _rgb_dict(m.emission)}
        d[f"shape{k:03d}"] = shape
    if mask is not None:
        missing = set(mask) - {mesh.name for mesh in scene.meshes}
        if missing:
            raise KeyError(f"mask: no meshes named {sorted(missing)}")
        return d
    if scene.environment is not None and max(scene.environment) > 0.0:
        d["environment"] = {"type": "constant", "radiance": _rgb_dict(scene.environment)}
    if scene.environment_map is not None:
        d["environment"] = {
            "type": "envmap",
            "filename": str(Path(scene.environment_map).resolve()),
            "scale": float(scene.environment_strength),
            "to_world": mi.ScalarTransform4f().rotate(axis=[0, 1, 0], angle=180.0),
        }
    for k, light in enumerate(scene.lights):
        if light.kind == "point":
            d[f"light{k:03d}"] = {
                "type": "point",
                "position": [x * scale for x in light.position],
                "intensity": _rgb_dict([x * scale**2 for x in light.value]),
            }
        elif light.kind == "directional":
            d[f"light{k:03d}"] = {
                "type": "directional",
                "direction": list(light.direction),
                "irradiance": _rgb_dict(light.value),
            }
        elif light.kind == "spot":
            p = np.array(light.position) * scale
            d[f"light{k:03d}"] = {
                "type": "spot",
                "to_world": _look_at(
                    mi, p.tolist(), (p + np.array(light.direction)).tolist(), _any_up(light.direction)
                ),
                "intensity": _rgb_dict([x * scale**2 for x in light.value]),
                "cutoff_angle": math.degrees(light.outer_cone),
                "beam_width": math.degrees(light.inner_cone),
            }
    return d


def _any_up(direction) -> list[float]:
    d = np.abs(np.array(direction))
    return [0.0, 0.0, 1.0] if d[1] > 0.9 else [0.0, 1.0, 0.0]


def read_exr(path: Path) -> np.ndarray:
    """An EXR's first three channels as float64 (needs mitsuba with a variant set)."""
    import mitsuba as mi

    b = mi.Bitmap(str(path)).convert(mi.Bitmap.PixelFormat.RGB, mi.Struct.Type.Float32, srgb_gamma=False)
    return np.array(b, dtype=np.float64)


def write_exr(path: Path, rgb: np.ndarray) -> None:
    import mitsuba as mi

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".tmp.exr")
    mi.Bitmap(np.ascontiguousarray(rgb, dtype=np.float32), mi.Bitmap.PixelFormat.RGB).write(str(tmp))
    tmp.replace(path)


def write_png(path: Path, rgb: np.ndarray) -> None:
    """sRGB 8-bit PNG of a linear image (needs mitsuba with a variant set)."""
    import mitsuba as mi

    b = mi.Bitmap(np.ascontiguousarray(np.clip(rgb, 0, None), dtype=np.float32), mi.Bitmap.PixelFormat.RGB)
    b = b.convert(mi.Bitmap.PixelFormat.RGB, mi.Struct.Type.UInt8, srgb_gamma=True)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.stem + ".tmp.png")
    b.write(str(tmp))
    tmp.replace(path)


def set_variant(name: str = "auto", threads: int | None = None) -> str:
    """Sets a Mitsuba variant: `auto` takes llvm_ad_rgb when libLLVM loads
    (DRJIT_LIBLLVM_PATH, e.g. Debian's libllvm19; LLVM 15 crashes), else
    scalar_rgb. Returns the variant set."""
    import os

    if "DRJIT_LIBLLVM_PATH" not in os.environ:
        for version in (19, 18, 17, 16):
            lib = Path(f"/usr/lib/x86_64-linux-gnu/libLLVM-{version}.so")
            if lib.exists():
                os.environ["DRJIT_LIBLLVM_PATH"] = str(lib)
                break
    import drjit as dr
    import mitsuba as mi

    if threads:
        dr.set_thread_count(int(threads))
    candidates = ["llvm_ad_rgb", "scalar_rgb"] if name == "auto" else [name]
    for v in candidates:
        try:
            mi.set_variant(v)
            if v.startswith("llvm"):
                mi.load_dict({"type": "scene"})  # fails here when the LLVM backend is missing
            return v
        except Exception:  # noqa: BLE001 - a variant that cannot start: try the next
            if v == candidates[-1]:
                raise
    raise RuntimeError("unreachable")
