from __future__ import annotations

import gzip
import logging
import math
from pathlib import Path

import numpy as np
import pytest

from amigo_env.errors import ConfigError, LogFormatError
from amigo_env.models import AMIGO_SH
from amigo_env.recording import read_log
from amigo_env.state import Pose
from slam.carmen import IMPORT_ODOMETRY_NOISE, SCAN_ORDER_PERIOD, import_carmen, read_carmen
from slam.localization import LocalizationConfig
from slam.mapping import map_log
from slam.offline import ODOMETRY_BOUNDS, bounded_by_odometry

EXCERPT = Path(__file__).resolve().parents[1] / "data" / "intel-excerpt.log.gz"
"""200 scans of the Intel Research Lab log, one with an out-of-order timestamp (see
tests/data/SOURCES.md)."""
EXCERPT_BACKWARDS_LINE = 200
"""The excerpt's line whose scan has a timestamp before its predecessor's."""


@pytest.fixture(scope="module")
def intel_slice() -> Path:
    return EXCERPT


def _flaser_lines(path: Path) -> list[list[float]]:
    """Every FLASER line of a CARMEN log as numbers (the hostname field dropped)."""
    with gzip.open(path, "rt") as f:
        return [[float(v) for v in line.split()[1:-2]] for line in f if line.startswith("FLASER")]


@pytest.fixture(scope="module")
def imported(intel_slice: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("carmen") / "intel.jsonl"
    import_carmen(intel_slice, out, seed=5)
    return out


def test_true_poses_are_the_flaser_poses(intel_slice: Path, imported: Path) -> None:
    scans = _flaser_lines(intel_slice)
    kept = [scans[0]]
    for scan in scans[1:]:  # the importer drops scans whose timestamp goes backwards
        if scan[-1] > kept[-1][-1]:
            kept.append(scan)
    assert len(kept) == len(scans) - 1
    log = read_log(imported)
    assert len(log) == len(kept)
    n = int(kept[0][0])
    x_m, y_m, th_rad = np.array([s[1 + n : 4 + n] for s in kept]).T
    assert log.true_poses is not None
    np.testing.assert_allclose(log.true_poses[:, 0], 1000 * x_m)
    np.testing.assert_allclose(log.true_poses[:, 1], 1000 * y_m)
    heading_error = (log.true_poses[:, 2] - np.degrees(th_rad) + 180) % 360 - 180
    np.testing.assert_allclose(heading_error, 0, atol=1e-9)
    stamps = np.array([s[-1] for s in kept])
    np.testing.assert_allclose(log.times, stamps - stamps[0])
    assert log.start_pose == Pose(*log.true_poses[0])
    assert log.sweep_period == pytest.approx(np.median(np.diff(stamps)), abs=1e-3)


def test_header(imported: Path) -> None:
    header = read_log(imported).header
    assert header["model"] == "amigo-sh"
    assert header["world"] is None
    assert header["seed"] == 5
    assert header["odometry_noise"] == IMPORT_ODOMETRY_NOISE == "labmate-borenstein1996"
    assert header["missing_sonars"] == [6, 7]
    assert "intel-excerpt.log.gz" in header["source"]


def test_pseudo_sonar_is_the_nearest_laser_return_in_each_cone(
    intel_slice: Path, imported: Path
) -> None:
    log = read_log(imported)
    scans = read_carmen(intel_slice)
    mounts = AMIGO_SH.sonar_array()
    checked_echoes = 0
    for row in range(0, len(log), 15):
        ranges_m = scans.ranges[row] / 1000.0
        for sonar in range(6):
            sx, sy, sth = mounts[sonar]
            in_cone = []
            for beam, r in enumerate(ranges_m):
                angle = math.radians(-90.0 + beam)
                dx = 1000 * r * math.cos(angle) - sx
                dy = 1000 * r * math.sin(angle) - sy
                off_axis = (math.degrees(math.atan2(dy, dx)) - sth + 180) % 360 - 180
                if abs(off_axis) <= 15.0:
                    in_cone.append(math.hypot(dx, dy))
            expected = min([*in_cone, 5000.0])
            expected = min(max(expected, AMIGO_SH.sonar_min_range), 5000.0)
            assert log.sonar[row, sonar] == pytest.approx(expected), (row, sonar)
            checked_echoes += expected < 5000.0
    assert checked_echoes > 50
    # The rear pair has no laser to stand in for it: always no echo.
    assert (log.sonar[:, 6:] == AMIGO_SH.sonar_max_range).all()
    # Inside an office building most front cones see a wall within 5 m.
    assert (log.sonar[:, :6] < AMIGO_SH.sonar_max_range).mean() > 0.8


def test_odometry_without_noise_follows_the_true_path(intel_slice: Path, tmp_path: Path) -> None:
    out = import_carmen(intel_slice, tmp_path / "exact.jsonl", odometry_noise="none")
    log = read_log(out)
    start = log.start_pose
    assert start is not None and log.true_poses is not None
    for pose, truth in zip(log.poses, log.true_poses, strict=True):
        believed = start.compose(Pose(*pose))
        assert believed.distance_to(Pose(*truth)) < 2.0
        assert abs((believed.th - truth[2] + 180) % 360 - 180) < 0.05


def test_odometry_error_is_seeded(intel_slice: Path, imported: Path, tmp_path: Path) -> None:
    log = read_log(imported)
    again = read_log(import_carmen(intel_slice, tmp_path / "again.jsonl", seed=5))
    other = read_log(import_carmen(intel_slice, tmp_path / "other.jsonl", seed=6))
    np.testing.assert_array_equal(again.poses, log.poses)
    np.testing.assert_array_equal(again.sonar, log.sonar)
    assert np.abs(other.poses - log.poses).max() > 1.0
    np.testing.assert_array_equal(other.sonar, log.sonar)
    start = log.start_pose
    assert start is not None and log.true_poses is not None
    drift = [
        start.compose(Pose(*pose)).distance_to(Pose(*truth))
        for pose, truth in zip(log.poses, log.true_poses, strict=True)
    ]
    # Odometry error accumulates with the distance travelled.
    assert drift[0] == 0.0
    assert max(drift[-20:]) > 100.0
    assert np.mean(drift[-50:]) > np.mean(drift[:50])


def test_out_of_order_scans_are_dropped_with_a_warning(
    intel_slice: Path, caplog: pytest.LogCaptureFixture
) -> None:
    with caplog.at_level(logging.WARNING, logger="slam.carmen"):
        read_carmen(intel_slice)
    assert "dropped 1 scans" in caplog.text
    assert f"(lines {EXCERPT_BACKWARDS_LINE})" in caplog.text


def test_max_scans_and_plain_text(intel_slice: Path, tmp_path: Path) -> None:
    plain = tmp_path / "intel.log"
    plain.write_bytes(gzip.decompress(intel_slice.read_bytes()))
    scans = read_carmen(plain, max_scans=10)
    assert scans.ranges.shape == (10, 180)
    np.testing.assert_array_equal(scans.poses, read_carmen(intel_slice).poses[:10])
    np.testing.assert_array_equal(scans.beam_angles[[0, 90, 179]], [-90.0, 0.0, 89.0])


def test_laser_offset_moves_the_robot_centre(intel_slice: Path, tmp_path: Path) -> None:
    text = gzip.decompress(intel_slice.read_bytes()).decode()
    shifted = tmp_path / "offset.log"
    shifted.write_text(
        text.replace("PARAM robot_frontlaser_offset 0.0", "PARAM robot_frontlaser_offset 0.1")
    )
    base = read_carmen(intel_slice, max_scans=20)
    moved = read_carmen(shifted, max_scans=20)
    assert moved.laser_offset == pytest.approx(100.0)
    heading = np.radians(base.poses[:, 2])
    np.testing.assert_allclose(moved.poses[:, 0], base.poses[:, 0] - 100 * np.cos(heading))
    np.testing.assert_allclose(moved.poses[:, 1], base.poses[:, 1] - 100 * np.sin(heading))


@pytest.mark.parametrize(
    ("line", "problem"),
    [
        ("FLASER 3 1.0 2.0 0 0 0 0 0 0 host 2.0", "needs 14 fields"),
        ("FLASER 3 1.0 x 3.0 0 0 0 0 0 0 2.0 host 2.0", "could not convert"),
        ("FLASER 2 1.0 2.0 0 0 0 0 0 0 2.0 host 2.0", "2 beams, the first scan had 3"),
        ("FLASER 3 1.0 2.0 3.0 nan 0 0 0 0 0 2.0 host 2.0", "not finite"),
    ],
)
def test_bad_flaser_line_names_its_line(tmp_path: Path, line: str, problem: str) -> None:
    path = tmp_path / "bad.log"
    path.write_text(
        "PARAM robot_frontlaser_offset 0.0 nohost 0\n"
        "FLASER 3 1.0 2.0 3.0 0 0 0 0 0 0 1.0 host 1.0\n" + line + "\n"
    )
    with pytest.raises(LogFormatError, match=problem) as info:
        read_carmen(path)
    assert info.value.line == 3
    assert f"{path}:3" in str(info.value)


def test_a_cut_short_gzip_file_converts_up_to_the_cut(
    intel_slice: Path, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    cut = tmp_path / "cut.log.gz"
    cut.write_bytes(intel_slice.read_bytes()[:20_000])
    text = gzip.decompress(intel_slice.read_bytes()).decode()
    with caplog.at_level(logging.WARNING, logger="slam.carmen"):
        scans = read_carmen(cut)
    assert 0 < len(scans.times) < 200
    np.testing.assert_array_equal(scans.poses, read_carmen(intel_slice).poses[: len(scans.times)])
    # The warning names the line the cut falls in: the first line not read whole.
    cut_line = len(scans.times) + 4 + 1
    assert f"ends early, in line {cut_line}" in caplog.text
    assert text.splitlines()[cut_line - 1].startswith("FLASER")


def test_a_log_cut_mid_line_converts_the_lines_before(tmp_path: Path, caplog) -> None:
    path = tmp_path / "cut.log"
    path.write_text(
        "FLASER 3 1.0 2.0 3.0 0 0 0 0 0 0 1.0 host 1.0\n"
        "FLASER 3 1.0 2.0 3.0 0.1 0 0 0 0 0 2.0 host 2.0\n"
        "FLASER 3 1.0 2.0 3.0 0.2 0 0"
    )
    with caplog.at_level(logging.WARNING, logger="slam.carmen"):
        scans = read_carmen(path)
    assert len(scans.times) == 2
    assert f"{path}:3: the log is cut in this line" in caplog.text
    # A complete bad line in the middle still refuses the log.
    path.write_text(path.read_text().replace("0.1 0 0 0 0 0 2.0 host 2.0", "x"))
    with pytest.raises(LogFormatError, match=r"cut\.log:2"):
        read_carmen(path)


def test_a_damaged_gzip_file_is_refused(intel_slice: Path, tmp_path: Path) -> None:
    data = bytearray(intel_slice.read_bytes())
    data[5000:5100] = bytes(100)
    bad = tmp_path / "bad.log.gz"
    bad.write_bytes(bytes(data))
    with pytest.raises(LogFormatError, match=r"bad\.log\.gz: cannot read the gzipped log"):
        read_carmen(bad)


@pytest.mark.parametrize("stamps", [[0.0] * 5, [7.0, 7.0, 7.0, 17.0, 17.0]])
def test_unusable_timestamps_give_the_scan_order(tmp_path: Path, stamps, caplog) -> None:
    path = tmp_path / "stamps.log"
    lines = [f"FLASER 3 1.0 2.0 3.0 0.{i} 0 0 0 0 0 {t} host {t}\n" for i, t in enumerate(stamps)]
    path.write_text("".join(lines))
    with caplog.at_level(logging.WARNING, logger="slam.carmen"):
        scans = read_carmen(path)
    np.testing.assert_array_equal(scans.times, SCAN_ORDER_PERIOD * np.arange(5))
    assert "taking time from the scan order" in caplog.text


def test_the_output_directory_is_not_created(intel_slice: Path, tmp_path: Path) -> None:
    out = tmp_path / "missing" / "x.jsonl"
    with pytest.raises(ConfigError, match="missing does not exist"):
        import_carmen(intel_slice, out)
    assert not out.parent.exists()


def test_log_without_scans(tmp_path: Path) -> None:
    path = tmp_path / "odom-only.log"
    path.write_text("ODOM 0 0 0 0 0 0 0.1 host 0.1\n")
    with pytest.raises(LogFormatError, match="no FLASER"):
        read_carmen(path)


def test_bad_noise_preset(intel_slice: Path, tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="bumpy"):
        import_carmen(intel_slice, tmp_path / "x.jsonl", odometry_noise="bumpy")
    assert not (tmp_path / "x.jsonl").exists()


def test_command_line(intel_slice: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from amigo_env.cli import main

    out = tmp_path / "cli.jsonl"
    args = ["import-carmen", str(intel_slice), "--out", str(out), "--max-scans", "40"]
    assert main([*args, "--seed", "5"]) == 0
    assert len(read_log(out)) == 40
    assert "40 sweeps" in capsys.readouterr().out


SHARED = next(
    (
        p / "shared" / "data"
        for p in Path(__file__).resolve().parents[3:5]
        if (p / "shared").is_dir()
    ),
    Path("/nonexistent"),
)
"""The shared real logs (see their SOURCES.md), next to the checkout or to its worktrees'
directory."""
REAL_LOGS = ("intel", "csail", "freiburg-101", "orebro", "seattle")


DATA = EXCERPT.parent
EXCERPTS = {
    # name: (scans in the excerpt, scans imported, the timestamp quirk the importer reports)
    "intel": (200, 199, "dropped 1 scans"),
    "csail": (80, 80, "taking time from the scan order"),
    "freiburg-101": (70, 70, None),
    "orebro": (80, 80, "taking time from the scan order"),
    "seattle": (80, 80, None),
}
"""The excerpts of the five real logs in tests/data (see tests/data/SOURCES.md)."""


@pytest.mark.parametrize("name", sorted(EXCERPTS))
def test_each_real_log_excerpt_imports_and_maps(
    name: str, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """An excerpt of each shared log, with its timestamp quirk, imports and maps in any clone;
    from perfect odometry the default localization keeps the estimate within 100 mm."""
    scans, imported, quirk = EXCERPTS[name]
    source = DATA / f"{name}-excerpt.log.gz"
    assert len(_flaser_lines(source)) == scans
    with caplog.at_level(logging.WARNING, logger="slam.carmen"):
        log = read_log(import_carmen(source, tmp_path / "noisy.jsonl", seed=1))
    if quirk is None:
        assert not caplog.records
    else:
        assert quirk in caplog.text
    assert len(log) == imported
    assert np.all(np.diff(log.times) > 0)
    m = map_log(log).metrics
    assert m["sweeps"] == imported and m["readings_per_sweep"] > 0.5
    for key in ("ate_rmse_mm", "rpe_translation_mm_per_m", "rpe_rotation_deg_per_m"):
        assert m[key] > 0 and m[f"odometry_{key}"] > 0, key
    exact = read_log(import_carmen(source, tmp_path / "exact.jsonl", odometry_noise="none"))
    result = map_log(exact)
    assert result.grid.known_count() > 1000
    assert result.metrics["odometry_ate_rmse_mm"] < 2.0
    assert result.metrics["ate_rmse_mm"] <= 100.0


def test_a_real_laser_offset_moves_the_robot_centre() -> None:
    """The Freiburg log's laser sits 40 mm behind the robot centre (its PARAM line)."""
    scans = read_carmen(DATA / "freiburg-101-excerpt.log.gz")
    assert scans.laser_offset == pytest.approx(-40.0)
    line = _flaser_lines(DATA / "freiburg-101-excerpt.log.gz")[0]
    n = int(line[0])
    x_m, y_m, th = line[1 + n : 4 + n]
    np.testing.assert_allclose(
        scans.poses[0, :2], [1000 * x_m + 40 * math.cos(th), 1000 * y_m + 40 * math.sin(th)]
    )


SHARED_SCANS = {"intel": 906, "csail": 406, "freiburg-101": 292, "orebro": 237, "seattle": 241}
"""Scans each shared log imports: all of their FLASER lines but the Intel log's four whose
timestamp is not after the previous scan's (../shared/data/SOURCES.md)."""


@pytest.mark.skipif(not SHARED.is_dir(), reason="the shared real logs are not here")
@pytest.mark.parametrize("name", REAL_LOGS)
def test_every_shared_log_imports(name: str, tmp_path: Path) -> None:
    log = read_log(import_carmen(SHARED / f"{name}-corrected.log.gz", tmp_path / "x.jsonl"))
    assert len(log) == SHARED_SCANS[name]
    assert np.all(np.diff(log.times) > 0)
    assert log.true_poses is not None and np.isfinite(log.true_poses).all()
    # Inside buildings the front cones mostly see something within the sonar's 5 m.
    assert (log.sonar[:, :6] < AMIGO_SH.sonar_max_range).mean() > 0.5


@pytest.mark.skipif(not SHARED.is_dir(), reason="the shared real logs are not here")
@pytest.mark.parametrize("name", REAL_LOGS)
def test_localization_never_spoils_perfect_odometry_on_real_logs(name: str, tmp_path: Path) -> None:
    """Every shared log imports; mapped from perfect odometry by the default localization (not
    told that the odometry is exact: no odometry bound), the estimate stays within 100 mm."""
    path = import_carmen(
        SHARED / f"{name}-corrected.log.gz", tmp_path / f"{name}.jsonl", odometry_noise="none"
    )
    log = read_log(path)
    assert len(log) > 200
    m = map_log(log).metrics
    assert m["odometry_ate_rmse_mm"] < 2.0
    assert m["ate_rmse_mm"] <= 100.0
    assert m["ate_ratio"] is None


@pytest.mark.parametrize("preset", ["none", "default", "high", "labmate-borenstein1996"])
def test_amigo_slam_bounds_corrections_by_the_imported_preset(
    preset: str, intel_slice: Path, tmp_path: Path
) -> None:
    """``amigo slam``'s odometry model ``auto`` reads the preset the import names in the header."""
    log = read_log(
        import_carmen(intel_slice, tmp_path / "x.jsonl", odometry_noise=preset, max_scans=20)
    )
    assert log.header["odometry_noise"] == preset
    config = bounded_by_odometry(LocalizationConfig(), log, "auto")
    bound = (config.odometry_deg_per_m, config.odometry_deg_per_turn, config.odometry_mm_per_m)
    assert bound == ODOMETRY_BOUNDS[preset]
