"""bench/eval/render_bias.py: the bias estimates on images whose bias is known."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from conftest import REPO_ROOT

sys.path.insert(0, str(REPO_ROOT))
from bench.eval import render_bias  # noqa: E402

SHAPE = (60, 80, 3)


def scene(seed):
    """A random image and a renderer of it with 5% noise per pixel and a given bias."""
    rng = np.random.default_rng(seed)
    truth = rng.uniform(0.05, 1.0, SHAPE)

    def renders(count, gain=1.0):
        return gain * truth + 0.05 * truth * rng.standard_normal((count, *SHAPE))

    return renders


@pytest.mark.parametrize("seed", [0, 1])
def test_squared_bias_takes_out_both_noises_and_leaves_the_systematic_error(seed):
    # Four reference chunks and two renders, 10% too bright everywhere: a
    # relative squared error of 1e-2. The noise of the two renders' mean is
    # 12.5% of that and the reference's 6.25%, so an estimate that kept either
    # is off by more than the 4% allowed here (its scatter over seeds: 1.1%).
    renders = scene(seed)
    chunks = renders(4)
    scale = render_bias.scale_of(chunks)
    biased = render_bias.estimate(render_bias.squared_bias(renders(2, gain=1.1), chunks), scale)
    assert biased["value"] == pytest.approx(1e-2, rel=0.04)
    assert biased["relative_l2"] == pytest.approx(0.1, rel=0.02)
    unbiased = render_bias.estimate(render_bias.squared_bias(renders(2), chunks), scale)
    assert abs(unbiased["value"]) < 5 * unbiased["standard_error"]
    assert unbiased["standard_error"] < 1e-4


@pytest.mark.parametrize("seed", [0, 1])
def test_squared_distance_of_two_renderers_needs_no_reference(seed):
    # Two seeds of each renderer: the same 10% apart to 5% (scatter: 1.2%),
    # and two unbiased renderers at zero within 5 standard errors.
    renders = scene(seed)
    scale = render_bias.scale_of(renders(4))
    apart = render_bias.estimate(render_bias.squared_distance(renders(2, gain=1.1), renders(2)), scale)
    assert apart["value"] == pytest.approx(1e-2, rel=0.05)
    same = render_bias.estimate(render_bias.squared_distance(renders(2), renders(2)), scale)
    assert abs(same["value"]) < 5 * same["standard_error"]


def test_standard_errors_match_the_scatter_over_seeds():
    # z-scores of 20 unbiased estimates: their spread is 1 for a calibrated
    # standard error (measured over 100 seeds: 1.02); 20 of them put the
    # sample spread within about +/-0.5 of that at 3 standard deviations.
    z = []
    for seed in range(20):
        renders = scene(100 + seed)
        chunks = renders(4)
        e = render_bias.estimate(render_bias.squared_bias(renders(2), chunks), render_bias.scale_of(chunks))
        z.append(e["value"] / e["standard_error"])
    assert 0.5 < np.std(z) < 1.6
