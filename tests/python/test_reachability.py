"""bench/experiments/reachability.py: which sheets of P = 0 bound the entry's component of P < 0."""

from __future__ import annotations

import sys

import numpy as np

from conftest import REPO_ROOT

sys.path.insert(0, str(REPO_ROOT))
from bench.experiments import reachability  # noqa: E402
from jax_train import model as model_lib  # noqa: E402


def _coefficients(terms: dict[tuple[int, int, int], float]) -> np.ndarray:
    c = np.zeros(model_lib.NUM_COEFFICIENTS)
    for exponents, value in terms.items():
        c[[tuple(e) for e in model_lib.MONOMIAL_EXPONENTS].index(exponents)] = value
    return c


def test_cubic_matches_the_models_closed_form():
    rng = np.random.default_rng(1)
    c, x = rng.standard_normal(model_lib.NUM_COEFFICIENTS), rng.standard_normal((50, 3))
    value, _ = model_lib.cubic(c.astype(np.float32), x.astype(np.float32))
    np.testing.assert_allclose(reachability.cubic(c, x), value, rtol=1e-4, atol=1e-4)


def test_a_sheet_of_another_component_is_off_and_the_entrys_sheets_are_on():
    # P = z (z + 1) (z + 2): inside (P < 0) are the slab -1 < z < 0, which holds
    # the entry's inner side (grad P(0) = +z), and the half-space z < -2.
    c = _coefficients({(0, 0, 3): 1.0, (0, 0, 2): 3.0, (0, 0, 1): 2.0})
    component = reachability.EntryComponent(c, extent=3.0)
    exits = np.array([[0.3, -0.2, 0.0], [0.5, 0.1, -1.0], [-0.4, 0.2, -2.0], [1.0, 2.9, -2.0], [5.0, 0.0, -2.0]])
    # On the entry's sheet, on the slab's far sheet, on the half-space's sheet
    # (twice), and outside the box (counted as reachable: nothing is known there).
    np.testing.assert_array_equal(component.bounds(exits), [True, True, False, False, True])


def test_a_connected_shape_has_every_sheet_on():
    # A sphere of radius 1 through the entry: (x^2 + y^2 + (z + 1)^2 - 1) / 2.
    c = _coefficients({(2, 0, 0): 0.5, (0, 2, 0): 0.5, (0, 0, 2): 0.5, (0, 0, 1): 1.0})
    component = reachability.EntryComponent(c, extent=1.5)
    theta = np.random.default_rng(2).uniform(0, np.pi, 200)
    phi = np.random.default_rng(3).uniform(0, 2 * np.pi, 200)
    on_sphere = np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta) - 1], 1)
    assert component.bounds(on_sphere).all()
