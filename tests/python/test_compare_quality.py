"""bench/eval/compare_quality.py: the paired statistics on results whose answer is known."""

from __future__ import annotations

import json
import math
import sys

import pytest

from conftest import REPO_ROOT

sys.path.insert(0, str(REPO_ROOT))
from bench.eval import compare_quality  # noqa: E402


def result(distances, floors):
    return {i: (d, f) for i, (d, f) in enumerate(zip(distances, floors))}


def test_paired_statistics():
    floors = [1.0, 2.0, 1.0, 4.0]
    first = result([2.0, 8.0, 4.0, 4.0], floors)
    second = result([1.0, 4.0, 4.0, 12.0], floors)
    r = compare_quality.compare(first, second)
    assert r["configs"] == 4
    assert r["ratio"] == pytest.approx([18 / 8, 21 / 8])
    root = lambda xs: sum(math.sqrt(x) for x in xs)  # noqa: E731
    assert r["distance_ratio"] == pytest.approx([root([2, 8, 4, 4]) / root(floors), root([1, 4, 4, 12]) / root(floors)])
    assert r["median_ratio"] == pytest.approx([3.0, 2.5])
    assert r["within_3x"] == [2, 3]
    assert r["within_3x_distance"] == [4, 4]  # D^2 at most 9 floors
    # Closer on configs 0 and 1, a tie on 2 (left out), farther on 3.
    assert r["second_closer"] == 2
    assert r["sign_test_p"] == pytest.approx(1.0)
    # Changes 1/2, 1/2, 1, 3.
    assert r["geomean_change"] == pytest.approx(0.75**0.25)


def test_sign_test_matches_binomial():
    # 9 of 10: two-sided p = 2 (C(10,0) + C(10,1)) / 2^10.
    assert compare_quality.sign_test(9, 10) == pytest.approx(2 * 11 / 1024)
    assert compare_quality.sign_test(1, 10) == compare_quality.sign_test(9, 10)
    assert compare_quality.sign_test(5, 10) == 1.0
    assert compare_quality.sign_test(0, 0) == 1.0
    assert math.isclose(compare_quality.sign_test(136, 237), 0.027, rel_tol=0.05)


def test_only_shared_configs_and_same_floors():
    first = result([1.0, 2.0, 3.0], [1.0, 1.0, 1.0])
    second = {1: (1.0, 1.0), 2: (1.0, 1.0), 7: (1.0, 1.0)}
    assert compare_quality.compare(first, second)["configs"] == 2
    with pytest.raises(ValueError, match="share no config"):
        compare_quality.compare(first, {9: (1.0, 1.0)})
    with pytest.raises(ValueError, match="noise floors differ"):
        compare_quality.compare(first, result([1.0, 2.0, 3.0], [1.0, 1.5, 1.0]))


def test_malformed_result_names_the_file(tmp_path):
    path = tmp_path / "broken.json"
    path.write_text(json.dumps({"buckets": []}))
    with pytest.raises(SystemExit, match="broken.json: not a model_quality result"):
        compare_quality.load(path)
