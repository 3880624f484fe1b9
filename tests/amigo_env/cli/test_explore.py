"""``amigo explore``, run as users run it: its files, and one line with status 2 for mistakes."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from amigo_env.state import Pose
from backends.sim.maps import save_mobilesim_map
from backends.sim.worlds import room

AMIGO = Path(sys.executable).with_name("amigo")


def amigo(*argv: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(AMIGO), *argv], capture_output=True, text=True, env=dict(os.environ), timeout=300
    )


@pytest.fixture
def small_map(tmp_path: Path) -> Path:
    """A 3 x 2.5 m room with a box, as an ARIA map file."""
    path = tmp_path / "small.map"
    world = room("small", 3000.0, 2500.0, [(1800.0, 1700.0, 3000.0, 2500.0)], Pose(600, 600, 0))
    save_mobilesim_map(world, path)
    return path


def test_explore_writes_the_map_path_plot_and_metrics(tmp_path: Path, small_map: Path) -> None:
    out = tmp_path / "run"
    result = amigo("explore", "--world", str(small_map), "--minutes", "0.5", "--out", str(out))
    assert result.returncode == 0, result.stderr
    for name in ("map.png", "map.pgm", "map.yaml", "path.csv", "coverage.png", "metrics.json"):
        assert (out / name).stat().st_size > 0, name
    metrics = json.loads((out / "metrics.json").read_text())
    assert 0.0 < metrics["coverage"] <= 1.0
    curve = metrics["coverage_curve"]
    assert curve["time_s"][0] == 0.0 and curve["time_s"][-1] == pytest.approx(30.0)
    assert curve["coverage"][-1] == pytest.approx(metrics["coverage"], abs=1e-5)
    assert len(curve["time_s"]) == len(curve["coverage"]) == 7  # every 5 s
    rows = (out / "path.csv").read_text().splitlines()
    assert rows[0].startswith("robot,time_s,x_mm")
    assert len(rows) == 1 + 300  # a row a 100 ms cycle
    # The pose error, from the same estimated and true poses as path.csv.
    path = np.loadtxt(out / "path.csv", delimiter=",", skiprows=1)
    position = np.hypot(path[:, 2] - path[:, 5], path[:, 3] - path[:, 6])
    heading = np.abs((path[:, 4] - path[:, 7] + 180.0) % 360.0 - 180.0)
    error = metrics["pose_error"]
    assert error["position_mm_median"] == pytest.approx(np.median(position), abs=0.01)
    assert error["heading_deg_max"] == pytest.approx(heading.max(), abs=0.01)
    assert "coverage" in result.stdout


@pytest.mark.parametrize(
    ("argv", "problem"),
    [
        (["--minutes", "0"], "argument --minutes: must be > 0, got 0"),
        (["--world", "nowhere"], "unknown world: 'nowhere'"),
        (["--robots", "0"], "argument --robots: must be >= 1, got 0"),
        (["--stop-at", "2"], "--stop-at is a fraction"),
        (["--behaviour", "avoid", "--robots", "2"], "behaviour 'avoid' runs one robot"),
    ],
)
def test_mistakes_are_one_line_and_status_2(tmp_path: Path, argv: list[str], problem: str) -> None:
    result = amigo("explore", "--out", str(tmp_path / "out"), *argv)
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr
    assert result.stderr.count("\n") == 1, result.stderr
    assert result.stderr.startswith("amigo explore: error: "), result.stderr
    assert problem in result.stderr
