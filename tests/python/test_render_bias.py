"""bench/render_bias.py: the bias estimate on images whose bias is known."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from conftest import REPO_ROOT

sys.path.insert(0, str(REPO_ROOT / "bench"))
import render_bias  # noqa: E402


@pytest.mark.parametrize("seed", [0, 1])
def test_bias_is_the_systematic_error_and_zero_for_an_unbiased_renderer(seed):
    # Four reference chunks and two renders with 5% noise per pixel, as the
    # script sees them; one renderer 10% too bright everywhere, one unbiased.
    # Their MSE holds the noise of both images (relative: ~6e-4 and ~1.2e-3);
    # what is left must be the 10% error's (1e-2) to 6%, and zero to 2e-4 for
    # the unbiased renderer (the estimate's scatter over seeds: 1.5% and 4e-5).
    rng = np.random.default_rng(seed)
    truth = rng.uniform(0.05, 1.0, (60, 80, 3))
    sigma = 0.05 * truth
    chunks = truth + sigma * rng.standard_normal((4, *truth.shape))
    reference = chunks.mean(axis=0)
    assert render_bias.noise(chunks) == pytest.approx(np.mean(sigma**2) / 4, rel=0.03)

    biased = render_bias.bias(1.1 * truth + sigma * rng.standard_normal((2, *truth.shape)), reference,
                              render_bias.noise(chunks))
    assert biased["mse"] > 1.1e-2  # the noise is there to be taken out
    assert biased["squared_bias"] == pytest.approx(1e-2, rel=0.06)
    assert biased["relative_bias"] == pytest.approx(0.1, rel=0.03)

    unbiased = render_bias.bias(truth + sigma * rng.standard_normal((2, *truth.shape)), reference,
                                render_bias.noise(chunks))
    assert unbiased["mse"] > 1.5e-3
    assert abs(unbiased["squared_bias"]) < 2e-4
