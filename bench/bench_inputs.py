"""Time to validate (or refuse) scenario input: long plans, YAML files, refusals (issue: bad input).

Run: .venv/bin/python bench/bench_inputs.py   (median of 5 repeats [s]; nothing is asserted; goal for
10,000 waypoints: well under a second)
"""
import statistics
import tempfile
import time
from pathlib import Path

import yaml

from fivebar_control.scenario import ScenarioError, load_scenario, scenario_from_mapping

REPEATS = 5


def median_s(fn) -> float:
    samples = []
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - t0)
    return statistics.median(samples)


def refused(data) -> None:
    try:
        scenario_from_mapping(data)
    except ScenarioError:
        return
    raise AssertionError("expected a refusal")


def main() -> None:
    zigzag = [[0.0, 0.15] if k % 2 == 0 else [0.001, 0.149] for k in range(10_000)]
    long_plan = {"waypoints": zigzag, "segment_duration_s": 0.01, "controller": "multi"}
    shuttles = {"waypoints": [[0.0, 0.15] if k % 2 == 0 else [0.0, 0.035] for k in range(1_001)],
                "segment_duration_s": 0.4, "controller": "multi", "limits": {"sim_time_s": 1000}}
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "long.yaml"
        path.write_text(yaml.safe_dump(long_plan))
        rows = [
            ("10,000 waypoints (1.4 mm segments), mapping", lambda: scenario_from_mapping(long_plan)),
            ("10,000 waypoints, YAML file read + validated", lambda: load_scenario(path)),
            ("10,000 waypoints, planned crossings", lambda: scenario_from_mapping(long_plan).planned_crossings()),
            ("1,000 crossing segments (400 samples each)", lambda: scenario_from_mapping(shuttles)),
            ("paper scenario", lambda: load_scenario("paper")),
            ("refused: 10,000 waypoints, the last one null",
             lambda: refused({**long_plan, "waypoints": zigzag[:-1] + [[0.0, None]]})),
            ("refused: segment_duration_s 3000 s (limits)",
             lambda: refused({**long_plan, "waypoints": zigzag[:2], "segment_duration_s": 3000.0})),
        ]
        width = max(len(name) for name, _ in rows)
        for name, fn in rows:
            print(f"{name:<{width}}  {median_s(fn):8.3f} s")


if __name__ == "__main__":
    main()
