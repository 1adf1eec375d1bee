"""bench/eval/error_time.py's tables on known ladders: with two samplers the
race is to volpath's error at its largest budget with independent numbers,
and a sampler whose error is half at every time gets there in half the time."""

from __future__ import annotations

from bench.eval import error_time


def ladder(method: str, sampler: str, c: float) -> list[dict]:
    # relMSE = c / t exactly, so that log-log interpolation is exact.
    return [
        {"method": method, "backend": "native", "sampler": sampler, "budget": t, "seconds": t,
         "spp": int(10 * t), "rel_mse": c / t, "rel_mse_corrected": c / t}
        for t in (1.0, 2.0, 4.0, 8.0, 16.0)
    ]


def test_the_samplers_race_to_independent_volpaths_error(monkeypatch):
    monkeypatch.setattr(error_time, "METHODS", [("learned", "native"), ("volpath", "native")])
    runs = (ladder("learned", "zsobol", 0.05) + ladder("learned", "independent", 0.2)
            + ladder("volpath", "zsobol", 0.8) + ladder("volpath", "independent", 1.6))
    scene = {"scene": "toy", "runs": runs, "reference": {"spp": 512, "seconds": 1.0, "rel_mse_noise": 0.0}}
    md = error_time.tables([scene])
    # The target is independent volpath's error at 16 s, 0.1: volpath reaches
    # it at 8 s with zsobol and 16 s with independent numbers. Learned with
    # zsobol is under it at its first budget (1 s), so that time is a bound,
    # and so is its ratio to learned with independent numbers (2 s, exact).
    assert "independent sampler (1.00e-01)" in md
    race = md.split("Time to reach")[1].splitlines()
    row = {line.split(" | ")[0].strip("| "): line for line in race if line.startswith("| ")}
    assert row["volpath"] == "| volpath | 8.00 | 2.0x | 16.00 | 1.0x | 2.00x sooner |"
    assert row["learned (native)"] == "| learned (native) | <= 1.00 | >= 16.0x | 2.00 | 8.0x | >= 2.00x sooner |"
    # Where independent numbers never reach the target, the ratio is a bound
    # from the top of their ladder (16 s).
    never = [dict(r, rel_mse_corrected=0.9) for r in ladder("learned", "independent", 1.0)]
    md = error_time.tables([dict(scene, runs=ladder("learned", "zsobol", 0.2) + never + runs[10:])])
    assert "| learned (native) | 2.00 | 8.0x | not reached | - | > 8.00x sooner |" in md
    # The ladder table keeps a row per method and sampler.
    assert "| learned (native) [independent] |" in md
    # Independent listed first: the same target, the race read the other way.
    order = [r for r in runs if r["sampler"] == "independent"] + [r for r in runs if r["sampler"] == "zsobol"]
    md = error_time.tables([dict(scene, runs=order)])
    assert "| independent vs zsobol |" in md and "| volpath [independent] | 16.00 | 1.0x | 8.00 | 2.0x | 0.50x sooner |" in md
