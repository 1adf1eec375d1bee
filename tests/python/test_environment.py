"""Checks that the pinned Python environment (jax_train/requirements.txt) is
what is actually installed, that its pieces work together, and that the
jax_train scripts find it when another Python starts them."""

from __future__ import annotations

import ctypes
import importlib
import importlib.metadata as md
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[2]
REQUIREMENTS = REPO_ROOT / "jax_train" / "requirements.txt"
CONSTRAINTS = REPO_ROOT / "jax_train" / "constraints.txt"

_PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s;#]+)")

# distribution name -> import name, for every direct requirement.
IMPORT_NAMES = {
    "jax": "jax",
    "jaxlib": "jaxlib",
    "jax2onnx": "jax2onnx",
    "optax": "optax",
    "onnx": "onnx",
    "onnxruntime": "onnxruntime",
    "OpenImageIO": "OpenImageIO",
    "numpy": "numpy",
    "pytest": "pytest",
    "tqdm": "tqdm",
    "matplotlib": "matplotlib",
}


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def parse_pins(path: Path) -> dict[str, str]:
    """`name==version` lines of a requirements/constraints file."""
    pins: dict[str, str] = {}
    for raw in path.read_text().splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line or line.startswith("-"):
            continue
        m = _PIN.match(line)
        assert m, f"{path.name}: not an exact (==) pin: {raw!r}"
        pins[m.group(1)] = m.group(2)
    return pins


REQ_PINS = parse_pins(REQUIREMENTS)


def test_every_direct_requirement_is_known():
    assert {_norm(n) for n in REQ_PINS} == {_norm(n) for n in IMPORT_NAMES}


@pytest.mark.parametrize("dist", sorted(REQ_PINS))
def test_direct_pin_installed(dist):
    assert md.version(dist) == REQ_PINS[dist]


def test_constraints_installed():
    mismatched = {}
    for dist, want in parse_pins(CONSTRAINTS).items():
        try:
            have = md.version(dist)
        except md.PackageNotFoundError:
            have = None
        if have != want:
            mismatched[dist] = (want, have)
    assert not mismatched, f"(pinned, installed): {mismatched}"


@pytest.mark.parametrize("dist", sorted(IMPORT_NAMES))
def test_import(dist):
    importlib.import_module(IMPORT_NAMES[dist])


def test_onnxruntime_version_matches_pin():
    import onnxruntime

    assert onnxruntime.__version__ == REQ_PINS["onnxruntime"]


def _libonnxruntime() -> Path:
    import onnxruntime

    capi = Path(onnxruntime.__file__).parent / "capi"
    libs = sorted(capi.glob("libonnxruntime.so*"))
    assert libs, f"no libonnxruntime.so* under {capi}"
    return libs[0]


def test_onnxruntime_ships_shared_library():
    lib = _libonnxruntime()
    # The wheel names it libonnxruntime.so.<version>.
    assert lib.name == f"libonnxruntime.so.{REQ_PINS['onnxruntime']}"


def test_libonnxruntime_loads_and_reports_pinned_version():
    """Load the C library the way a native consumer (e.g. Rust `ort` with
    dynamic loading) would, and ask it for its version via the C API."""
    lib = ctypes.CDLL(str(_libonnxruntime()))

    class OrtApiBase(ctypes.Structure):
        _fields_ = [
            ("GetApi", ctypes.CFUNCTYPE(ctypes.c_void_p, ctypes.c_uint32)),
            ("GetVersionString", ctypes.CFUNCTYPE(ctypes.c_char_p)),
        ]

    lib.OrtGetApiBase.restype = ctypes.POINTER(OrtApiBase)
    base = lib.OrtGetApiBase().contents
    assert base.GetVersionString().decode() == REQ_PINS["onnxruntime"]
    # ORT_API_VERSION 1 is supported by every release.
    assert base.GetApi(1)


def test_jax_export_runs_in_onnxruntime():
    """jax2onnx export of a small MLP-like function matches JAX when run in
    onnxruntime (the training -> inference path of this project)."""
    import jax.numpy as jnp
    import numpy as np
    import onnxruntime as ort
    from jax2onnx import to_onnx

    rng = np.random.default_rng(0)
    w1 = rng.standard_normal((8, 16)).astype(np.float32)
    b1 = rng.standard_normal(16).astype(np.float32)
    w2 = rng.standard_normal((16, 3)).astype(np.float32)

    def f(x):
        return jnp.maximum(x @ w1 + b1, 0.0) @ w2

    model = to_onnx(f, [("B", 8)])
    sess = ort.InferenceSession(
        model.SerializeToString(), providers=["CPUExecutionProvider"]
    )
    x = rng.standard_normal((5, 8)).astype(np.float32)
    (got,) = sess.run(None, {sess.get_inputs()[0].name: x})
    np.testing.assert_allclose(got, np.asarray(f(x)), rtol=1e-5, atol=1e-5)


def test_openimageio_exr_roundtrip(tmp_path):
    import numpy as np
    import OpenImageIO as oiio

    img = np.random.default_rng(1).random((4, 6, 3), dtype=np.float32)
    path = str(tmp_path / "img.exr")
    out = oiio.ImageOutput.create(path)
    assert out, oiio.geterror()
    assert out.open(path, oiio.ImageSpec(6, 4, 3, "float"))
    assert out.write_image(img)
    out.close()

    inp = oiio.ImageInput.open(path)
    assert inp, oiio.geterror()
    back = inp.read_image("float")
    inp.close()
    np.testing.assert_array_equal(back, img)


def test_sss_binary_built(sss_bin):
    assert sss_bin.is_file()


def _base_python_without(package: str) -> str:
    """The interpreter this venv was made from, if it lacks ``package`` (else skip)."""
    base = getattr(sys, "_base_executable", None)
    if not base or sys.prefix == sys.base_prefix:
        pytest.skip("not run from a venv, so no other interpreter to start the scripts with")
    probe = subprocess.run([base, "-c", f"import {package}"], capture_output=True)
    if probe.returncode == 0:
        pytest.skip(f"{base} has {package} itself")
    return base


def test_scripts_run_under_the_project_venv_from_another_python():
    base = _base_python_without("jax")
    result = subprocess.run(
        [base, str(REPO_ROOT / "jax_train" / "train.py"), "--help"], capture_output=True, text=True
    )
    assert result.returncode == 0 and "usage: train.py" in result.stdout, result.stderr
    assert "lacks jax" in result.stderr and "running under" in result.stderr


def test_without_the_venv_the_scripts_say_how_to_make_it():
    base = _base_python_without("jax")
    code = (f"import sys; sys.path.insert(0, {str(REPO_ROOT)!r}); from pathlib import Path; "
            "from jax_train.venv import use_project_venv; use_project_venv(Path('/nonexistent/venv'))")
    result = subprocess.run([base, "-c", code], capture_output=True, text=True)
    assert result.returncode == 1
    assert "lacks jax" in result.stderr and "scripts/test.sh" in result.stderr, result.stderr
