"""``amigo import-carmen``: turn a CARMEN laser log into an ``amigo-log`` recording.

A CARMEN log (one message a line, metres and radians) has laser scans (``FLASER``) but no sonar. The
import makes what an AmigoBot would have recorded on the same path:

- **pseudo-sonar**: each transducer in front of the axle and facing forward (the AmigoBot's six
  front ones) reports the nearest laser return inside its cone (``model.sonar_cone``, measured
  from the transducer's own mounting pose), clipped to the sonar's range; no return in the cone is
  ``sonar_max_range``, as on the robot. The rear transducers cannot be emulated from a front laser:
  they always report ``sonar_max_range`` (no echo) and are listed in the header's
  ``missing_sonars``. The side transducers (+-90 deg) see only the part of their cones that the
  laser's 180 deg field of view covers. This is a sonar's first echo: a transducer times the
  first echo to come back, and the first is the nearest surface in its cone. It is a kind sonar:
  no echo is lost to specular reflection off a wall met obliquely (which the simulator's sonar
  models), none is noisy, and a surface the laser cannot see from its own place is missed.
- **true pose**: the ``FLASER`` pose, moved from the laser to the robot centre by the log's
  ``robot_frontlaser_offset`` (0 in the Intel log), in mm and degrees.
- **odometry**: the true motion between two scans, driven through the simulator's odometry model
  (``backends.sim.odometry``) as rotate, straight, rotate wheel travels, so it carries the same
  seeded systematic and random error as a simulated run, by default that of
  ``IMPORT_ODOMETRY_NOISE``, a preset calibrated on published measurements of a real robot.
  Odometry (0, 0, 0) is the first scan's true pose (the header's ``start_pose``).

Record times are the scan timestamps minus the first one; ``sweep_period`` is their median
interval. Scans whose timestamp is not after the previous scan's are dropped (the Intel log has
one), with a warning; where most timestamps fail to increase (all zero in the Orebro log, rounded
to 10 s in the CSAIL one) time follows the scan order, ``SCAN_ORDER_PERIOD`` apart. A log cut short
(a truncated ``.gz``, a last line cut in the middle) is converted up to the cut, with a warning
naming the line.
"""

from __future__ import annotations

import logging
import math
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, BinaryIO

import numpy as np

from amigo_env.errors import ConfigError, LogFormatError
from amigo_env.models import RobotModel, get_model

if TYPE_CHECKING:
    from backends.sim.odometry import OdometryNoise

log = logging.getLogger(__name__)


LASER_FOV_DEG = 180.0
"""Field of view of a CARMEN ``FLASER`` scan, centred on the robot's heading (deg)."""

IMPORT_ODOMETRY_NOISE = "labmate-borenstein1996"
"""The odometry error preset of an import that names none: the one calibrated on a real robot's
published systematic and random odometry errors (docs/recording.md), not one chosen by hand."""

STEP_MM = 50.0
"""Longest straight stretch fed to the odometry model at once (mm), so that a systematic wheel
mismatch curves the believed path smoothly instead of in one kink per scan."""


@dataclass(frozen=True)
class CarmenScans:
    """The laser scans of a CARMEN log, in mm, degrees and seconds.

    Attributes:
        times: (n,) scan timestamps (s), strictly increasing.
        ranges: (n, beams) laser ranges (mm); beam ``i`` points at ``beam_angles[i]``.
        beam_angles: (beams,) beam directions in the laser frame (deg, CCW, 0 = forward).
        poses: (n, 3) robot-centre poses in the log's world frame (x mm, y mm, th deg).
        laser_offset: how far the laser sits in front of the robot centre (mm).
    """

    times: np.ndarray
    ranges: np.ndarray
    beam_angles: np.ndarray
    poses: np.ndarray
    laser_offset: float


def read_carmen(path: str | Path, *, max_scans: int | None = None) -> CarmenScans:
    """Read the ``FLASER`` scans (and the front laser offset) of a CARMEN log, gzipped or not.

    Beam ``i`` of an ``n``-beam scan points at ``-90 + i * 180 / n`` degrees, as CARMEN's 180 deg
    front lasers (and GMapping's CARMEN reader) define it.

    Args:
        path: the log (``.gz`` or plain text).
        max_scans: read only the first scans (None: all).

    Raises:
        LogFormatError: a malformed ``FLASER`` or ``PARAM`` line other than a last line cut short
            (names file and line), scans with different beam counts, a damaged ``.gz``, or no
            scans at all.
    """
    path = Path(path)
    name = str(path)
    if max_scans is not None and max_scans < 1:
        raise ValueError(f"max_scans must be a positive number of scans, got {max_scans}")
    laser_offset_m = 0.0
    stamps: list[float] = []
    ranges: list[list[float]] = []
    poses: list[list[float]] = []
    numbers: list[int] = []
    for number, fields, complete in _fields_by_line(path):
        try:
            if fields[0] == "PARAM" and fields[1:2] == ["robot_frontlaser_offset"]:
                laser_offset_m = float(fields[2])
                continue
            if fields[0] != "FLASER":
                continue
            beams, pose, stamp = _parse_flaser(fields)
            if ranges and len(beams) != len(ranges[0]):
                raise ValueError(f"{len(beams)} beams, the first scan had {len(ranges[0])}")
        except (ValueError, IndexError) as err:
            if not complete:  # the log was cut in the middle of its last line
                log.warning(
                    "%s:%d: the log is cut in this line (%s); converting the %d scans before it",
                    name,
                    number,
                    err,
                    len(stamps),
                )
                break
            raise LogFormatError(name, number, f"bad CARMEN {fields[0]} line: {err}") from err
        stamps.append(stamp)
        ranges.append(beams)
        poses.append(pose)
        numbers.append(number)
    if not stamps:
        raise LogFormatError(name, None, "no FLASER laser scans in this CARMEN log")
    keep, times = _scan_times(np.array(stamps, dtype=np.float64), name, numbers)
    keep, times = keep[:max_scans], times[:max_scans]
    ranges = [ranges[i] for i in keep]
    poses = [poses[i] for i in keep]
    beam_count = len(ranges[0])
    pose_m = np.array(poses, dtype=np.float64)
    offset_mm = 1000.0 * laser_offset_m
    # FLASER gives the laser's pose; the robot centre lies laser_offset behind it.
    centre = np.column_stack(
        [
            1000.0 * pose_m[:, 0] - offset_mm * np.cos(pose_m[:, 2]),
            1000.0 * pose_m[:, 1] - offset_mm * np.sin(pose_m[:, 2]),
            (np.degrees(pose_m[:, 2]) + 180.0) % 360.0 - 180.0,
        ]
    )
    return CarmenScans(
        times=times,
        ranges=1000.0 * np.array(ranges, dtype=np.float64),
        beam_angles=-LASER_FOV_DEG / 2 + LASER_FOV_DEG / beam_count * np.arange(beam_count),
        poses=centre,
        laser_offset=offset_mm,
    )


SCAN_ORDER_PERIOD = 1.0
"""Seconds between two scans of a log whose timestamps are not usable (all zero in the Orebro log,
rounded to 10 s in the CSAIL one): these corrected logs hold a scan every 0.5 to 3 s."""


def _scan_times(stamps: np.ndarray, name: str, numbers: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """The scans to keep and their times (s) from the scans' timestamps.

    Timestamps of which at least half fail to increase are not usable: every scan is kept and
    time follows the scan order, ``SCAN_ORDER_PERIOD`` apart. Otherwise a scan whose timestamp is
    not after the previous kept scan's is dropped (the Intel log has one). Both are logged.
    """
    n = len(stamps)
    if n > 1 and 2 * np.count_nonzero(np.diff(stamps) <= 0) >= n - 1:
        log.warning(
            "%s: %d of %d scan timestamps do not increase; taking time from the scan order, "
            "one scan every %g s",
            name,
            np.count_nonzero(np.diff(stamps) <= 0),
            n - 1,
            SCAN_ORDER_PERIOD,
        )
        return np.arange(n), SCAN_ORDER_PERIOD * np.arange(n)
    keep, dropped = [0], []
    for i in range(1, n):
        if stamps[i] > stamps[keep[-1]]:
            keep.append(i)
        else:
            dropped.append(numbers[i])
    if dropped:
        log.warning(
            "%s: dropped %d scans whose timestamp is not after the previous scan's (lines %s)",
            name,
            len(dropped),
            ", ".join(map(str, dropped)),
        )
    return np.array(keep), stamps[keep]


def _fields_by_line(path: Path) -> Iterator[tuple[int, list[str], bool]]:
    """The 1-based number, the whitespace-separated fields and whether the line is complete (ends
    with a newline), of every non-empty line of a CARMEN log, gzipped or not.

    A gzipped log that ends early (a cut-short download) yields every line decompressed before the
    cut, the last one incomplete, and logs a warning naming it; a damaged one raises
    ``LogFormatError``.
    """
    name = str(path)
    number, pending, cut = 0, b"", False
    with path.open("rb") as raw:
        gzipped = raw.read(2) == b"\x1f\x8b"
        raw.seek(0)
        chunks = _gunzip(raw, name) if gzipped else iter(lambda: raw.read(_CHUNK), b"")
        try:
            for chunk in chunks:
                lines = (pending + chunk).split(b"\n")
                pending = lines.pop()
                for line in lines:
                    number += 1
                    fields = line.decode("ascii", errors="replace").split()
                    if fields:
                        yield number, fields, True
        except _CutShort:
            cut = True
    if cut:
        log.warning(
            "%s: the gzipped log ends early, in line %d; converting the lines before it",
            name,
            number + 1,
        )
    fields = pending.decode("ascii", errors="replace").split()
    if fields:
        yield number + 1, fields, False


_CHUNK = 1 << 16
"""Bytes read from a log at a time."""


class _CutShort(Exception):
    """A gzip stream ended before its end-of-stream marker."""


def _gunzip(raw: BinaryIO, name: str) -> Iterator[bytes]:
    """The decompressed bytes of a gzip file (members in a row), chunk by chunk.

    Raises:
        _CutShort: after the last bytes, if the stream ends before its end-of-stream marker.
        LogFormatError: the stream is damaged.
    """
    inflate = zlib.decompressobj(wbits=31)
    fed = False  # the current member has been given bytes
    try:
        while chunk := raw.read(_CHUNK):
            while chunk:
                fed = True
                yield inflate.decompress(chunk)
                if not inflate.eof:
                    break
                chunk = inflate.unused_data  # the next member starts here
                inflate = zlib.decompressobj(wbits=31)
                fed = False
    except zlib.error as err:
        raise LogFormatError(name, None, f"cannot read the gzipped log: {err}") from err
    if fed:
        yield inflate.flush()
        raise _CutShort


def _parse_flaser(fields: list[str]) -> tuple[list[float], list[float], float]:
    """Ranges (m), laser pose (m, m, rad) and timestamp (s) of one ``FLASER`` line's fields."""
    n = int(fields[1])
    # FLASER n r1..rn x y theta odom_x odom_y odom_theta timestamp hostname logger_timestamp
    if n < 1 or len(fields) < n + 11:
        raise ValueError(f"a FLASER line of {n} beams needs {n + 11} fields, got {len(fields)}")
    beams = [float(v) for v in fields[2 : 2 + n]]
    pose = [float(v) for v in fields[2 + n : 5 + n]]
    stamp = float(fields[8 + n])
    if not all(map(math.isfinite, (*beams, *pose, stamp))):
        raise ValueError("a number is not finite")
    return beams, pose, stamp


def emulated_sonars(model: RobotModel) -> np.ndarray:
    """Indices of the transducers a front laser can stand in for: in front of the axle, facing
    forward or sideways (the AmigoBot's 0 to 5)."""
    poses = model.sonar_array()
    return np.flatnonzero((poses[:, 0] >= 0) & (np.abs(poses[:, 2]) <= LASER_FOV_DEG / 2))


def pseudo_sonar(scans: CarmenScans, model: RobotModel) -> np.ndarray:
    """Sonar ranges (n, sonar_count) in mm from the laser scans.

    Every emulated transducer (see ``emulated_sonars``) reports the distance from itself to the
    nearest laser return whose bearing from it lies within half the cone of its axis (the first
    echo), clipped to ``[sonar_min_range, sonar_max_range]``; the others, and cones without a
    return, report ``sonar_max_range``.
    """
    angles = np.radians(scans.beam_angles)
    # Laser returns in the robot frame (mm): the laser sits laser_offset ahead of the centre.
    px = scans.laser_offset + scans.ranges * np.cos(angles)
    py = scans.ranges * np.sin(angles)
    valid = scans.ranges > 0  # a zero range is a failed reading, not an obstacle at the laser
    mounts = model.sonar_array()
    half_cone = model.sonar_cone / 2.0
    out = np.full((len(scans.times), model.sonar_count), model.sonar_max_range)
    for i in emulated_sonars(model):
        sx, sy, sth = mounts[i]
        dx, dy = px - sx, py - sy
        bearing = (np.degrees(np.arctan2(dy, dx)) - sth + 180.0) % 360.0 - 180.0
        dist = np.where(valid & (np.abs(bearing) <= half_cone), np.hypot(dx, dy), np.inf)
        nearest = dist.min(axis=1)
        out[:, i] = np.where(
            np.isfinite(nearest),
            np.clip(nearest, model.sonar_min_range, model.sonar_max_range),
            model.sonar_max_range,
        )
    return out


def simulated_odometry(
    true_poses: np.ndarray,
    model: RobotModel,
    noise: str | OdometryNoise,
    rng: np.random.Generator,
) -> np.ndarray:
    """Odometry (n, 3) in mm and degrees along a true path, by the simulator's odometry model.

    Each step between two true poses becomes the wheel travels of a turn on the spot, a straight
    stretch (forward or backward) and a second turn, which reproduces the step exactly when the
    noise is zero. Odometry starts at (0, 0, 0) at the first pose.

    Args:
        true_poses: (n, 3) x mm, y mm, th deg.
        model: the robot (wheel base, encoder resolution).
        noise: an ``OdometryNoise`` or a preset name (a key of
            ``backends.sim.odometry.ODOMETRY_PRESETS``).
        rng: the random generator of the slip noise.
    """
    from backends.sim.odometry import Odometry, get_odometry_noise

    odometry = Odometry(model, get_odometry_noise(noise), rng)
    half_base = model.wheel_base / 2.0
    out = np.zeros((len(true_poses), 3))
    for i in range(1, len(true_poses)):
        x0, y0, th0 = true_poses[i - 1]
        x1, y1, th1 = true_poses[i]
        heading0 = math.radians(th0)
        turn_total = _wrap_rad(math.radians(th1) - heading0)
        dist = math.hypot(x1 - x0, y1 - y0)
        if dist < 1.0:  # no direction to speak of: all of the step is turning
            first_turn = 0.0
        else:
            first_turn = _wrap_rad(math.atan2(y1 - y0, x1 - x0) - heading0)
            if abs(first_turn) > math.pi / 2:  # the robot backed up
                first_turn = _wrap_rad(first_turn - math.pi)
                dist = -dist
        second_turn = _wrap_rad(turn_total - first_turn)
        odometry.update(-first_turn * half_base, first_turn * half_base)
        pieces = max(1, math.ceil(abs(dist) / STEP_MM))
        for _ in range(pieces):
            odometry.update(dist / pieces, dist / pieces)
        odometry.update(-second_turn * half_base, second_turn * half_base)
        out[i] = odometry.x, odometry.y, odometry.th_deg
    return out


def import_carmen(
    log_path: str | Path,
    out: str | Path,
    *,
    model: str | RobotModel = "amigo-sh",
    odometry_noise: str = IMPORT_ODOMETRY_NOISE,
    seed: int | None = None,
    max_scans: int | None = None,
) -> Path:
    """Convert a CARMEN laser log into an ``amigo-log`` recording (see the module docstring).

    Args:
        log_path: the CARMEN log (``.gz`` or plain text).
        out: the recording to write.
        model: the robot whose sonar is emulated.
        odometry_noise: the odometry error preset (a key of
            ``backends.sim.odometry.ODOMETRY_PRESETS``).
        seed: seed of the odometry error; the same seed gives the same recording.
        max_scans: import only the first scans (None: all).

    Returns:
        The path of the recording.

    Raises:
        ConfigError: a bad preset or model, or the directory of ``out`` does not exist (it is not
            created).
        LogFormatError: see ``read_carmen``.
    """
    from amigo_env.recording import LogWriter, make_header
    from backends.sim.odometry import get_odometry_noise

    robot = get_model(model)
    get_odometry_noise(odometry_noise)  # fail on a bad preset before reading the log
    out = Path(out)
    if not out.parent.is_dir():
        raise ConfigError(f"cannot write {out}: the directory {out.parent} does not exist")
    scans = read_carmen(log_path, max_scans=max_scans)
    sonar = pseudo_sonar(scans, robot)
    odometry = simulated_odometry(scans.poses, robot, odometry_noise, np.random.default_rng(seed))
    times = scans.times - scans.times[0]
    period = round(float(np.median(np.diff(times))), 3) if len(times) > 1 else 1.0
    missing = sorted(set(range(robot.sonar_count)) - set(emulated_sonars(robot).tolist()))
    header = make_header(
        robot,
        sweep_period=period,
        start_pose=scans.poses[0],
        source=f"CARMEN log {Path(log_path).name}: FLASER poses as ground truth, pseudo-sonar "
        "from the laser, simulated odometry",
        seed=seed,
        odometry_noise=odometry_noise,
        missing_sonars=missing,
    )
    with LogWriter(out, header) as writer:
        for t, pose, ranges, truth in zip(times, odometry, sonar, scans.poses, strict=True):
            writer.write(t, pose, ranges, truth)
    log.info("%s: %d scans imported into %s", log_path, len(times), out)
    return out


def _wrap_rad(angle: float) -> float:
    return (angle + math.pi) % (2.0 * math.pi) - math.pi
