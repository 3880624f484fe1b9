"""The thesis's SLAM experiments (chapter 5) in the simulator; writes docs/experiments.md.

Records 30-minute runs in ``room1`` (narrow passages) and ``room2`` (a large open centre) with the
recorder (avoid behaviour at 80 mm/s, a sweep every 250 ms, default odometry noise) and maps each
one:

- with odometry alone (figure 5.4's left half);
- with the thesis's continuous localization (Appendix C's Matlab parameters: 45 in-range readings
  per short-term map, +-1 cell x +-3 deg, summed difference, an empty overlap as good as any,
  ``beta = 7`` deg);
- with this project's defaults (180 readings, label score, overlap guard, search growing with the
  distance travelled, ``beta = 15`` deg), and with each change undone on its own;
- over the search spaces +-0, +-1, +-2 cells x +-0, +-3, +-6 deg (figure 5.6), otherwise defaults,
  fixed search.

Imports every real log of ``../shared/data`` (pseudo-sonar from the laser, simulated odometry with
three seeds at the importer's default preset and at ``default``, and perfect odometry) and maps
each as ``amigo slam`` does, with odometry alone, with ours, the particle filter and the pose
graph, and with each of them after the rectilinear heading prior (``slam.rectilinear``; in the
rooms, ours and the pose graph).

Then writes ``docs/experiments.md`` (tables of ATE, final error, heading error, map score, seconds)
and its figures under ``docs/figures/``.

    .venv/bin/python benchmarks/thesis_experiments.py [--minutes M] [--no-real]
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from amigo_env.colours import ESTIMATE, TRUE_PATH, mpl
from amigo_env.recording import Log, read_log
from slam.carmen import IMPORT_ODOMETRY_NOISE, import_carmen
from slam.localization import THESIS, THESIS_HALF_ANGLE_DEG, LocalizationConfig
from slam.mapping import MappingResult, map_log
from slam.offline import (
    ODOMETRY_BOUNDS,
    long_range_options,
    method_config,
    rectilinear_for,
    world_walls,
)
from slam.particle_filter import ParticleFilterConfig
from slam.pose_graph import PoseGraphConfig
from slam.record import record_sim
from slam.rectilinear import RectilinearConfig
from slam.sensor_model import SonarModel

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
FIGURES = DOCS / "figures"
REAL_DATA = next(
    (
        d
        for d in (ROOT.parent / "shared" / "data", ROOT.parents[1] / "shared" / "data")
        if d.is_dir()
    ),
    ROOT.parent / "shared" / "data",
)
"""The shared real logs (CARMEN, see their SOURCES.md), next to the checkout or to the directory
of its worktrees."""
REAL_SEEDS = (1, 2, 3)
"""Seeds of the simulated odometry error on the real logs."""
REAL_PRESETS = (IMPORT_ODOMETRY_NOISE, "default")
"""The odometry error presets the real logs are imported at: the importer's default (the full
tables) and the hand-chosen ``default`` of the simulated rooms (the ratios only)."""

OURS = LocalizationConfig()
ODOMETRY = LocalizationConfig(enabled=False)
RBPF = ParticleFilterConfig()
"""The particle filter with its defaults (the ``default`` preset's motion model)."""
GRAPH = PoseGraphConfig()
"""The pose graph with its defaults (the ``default`` preset's odometry model)."""
LONG_RANGE_MM = 2000.0
"""The sonar range of the long-readings rows (mm), against the thesis's 1000 mm cut-off."""
RECTILINEAR = RectilinearConfig()
"""The rectilinear heading prior with its defaults (``slam.offline.rectilinear_for``: those of
ours and of the pose graph)."""


@dataclasses.dataclass(frozen=True)
class Variant:
    name: str
    config: LocalizationConfig | ParticleFilterConfig | PoseGraphConfig
    half_angle_deg: float = 15.0
    rectilinear: bool = False


VARIANTS = [
    Variant("odometry only", ODOMETRY),
    Variant("thesis (Appendix C)", THESIS, THESIS_HALF_ANGLE_DEG),
    Variant("ours (defaults)", OURS),
    Variant("ours, thesis score (sum)", dataclasses.replace(OURS, score="sum")),
    Variant("ours, mean belief difference", dataclasses.replace(OURS, score="mean")),
    Variant("ours, no overlap guard", dataclasses.replace(OURS, min_overlap=0)),
    Variant("ours, no known-ground share", dataclasses.replace(OURS, min_known_share=0.0)),
    Variant("ours, no echo check", dataclasses.replace(OURS, max_echo_contradiction=None)),
    Variant("ours, fixed search", dataclasses.replace(OURS, grow_every_mm=None)),
    Variant("ours, no reference delay", dataclasses.replace(OURS, reference_delay=0)),
    Variant("ours, best candidate only", dataclasses.replace(OURS, temperature=0.0)),
    Variant("ours, no drift learning", dataclasses.replace(OURS, drift_prior_mm=None)),
    Variant("ours, no gap split", dataclasses.replace(OURS, max_gap_sweeps=None, min_readings=0)),
    # The smallest registered map keeps its share of the maturity (60 of 180).
    Variant("ours, maturity 45", dataclasses.replace(OURS, maturity=45, min_readings=15)),
    Variant("ours, beta 7 deg", OURS, 7.0),
    Variant("rbpf (particle filter)", RBPF),
    Variant("graph (pose graph)", GRAPH),
    Variant("ours + rectilinear", OURS, rectilinear=True),
    Variant("graph + rectilinear", GRAPH, rectilinear=True),
]
SEED_VARIANTS = (
    "odometry only",
    "thesis (Appendix C)",
    "ours (defaults)",
    "ours, mean belief difference",
    "ours, no drift learning",
    "rbpf (particle filter)",
    "graph (pose graph)",
    "ours + rectilinear",
    "graph + rectilinear",
)
"""Mapped again on recordings with further seeds, to show how much one run's figures vary."""
EXTRA_SEEDS = (11, 12)
SEARCH_CELLS = (0, 1, 2)
SEARCH_DEG = (0.0, 3.0, 6.0)


def run(log: Log, variant: Variant) -> MappingResult:
    sensor = SonarModel(log.sonar_poses, half_angle_deg=variant.half_angle_deg)
    return map_log(
        log,
        config=variant.config,
        sensor=sensor,
        truth_map=world_walls(log),
        rectilinear=rectilinear_for(variant.config) if variant.rectilinear else None,
    )


def perfect_odometry(log: Log) -> Log:
    """The recording with its odometry replaced by the truth seen from the start pose."""
    x0, y0, th0 = log.header["start_pose"]
    c, s = np.cos(np.radians(-th0)), np.sin(np.radians(-th0))
    dx, dy = log.true_poses[:, 0] - x0, log.true_poses[:, 1] - y0
    poses = np.stack([c * dx - s * dy, s * dx + c * dy, log.true_poses[:, 2] - th0], axis=1)
    poses[:, 2] = (poses[:, 2] + 180.0) % 360.0 - 180.0
    return dataclasses.replace(log, poses=poses)


def search_variant(cells: int, degrees: float) -> Variant:
    config = dataclasses.replace(OURS, search_cells=cells, search_deg=degrees, grow_every_mm=None)
    return Variant(f"+-{cells} cells x +-{degrees:g} deg", config)


def _row(name: str, m: dict) -> str:
    score = f"{m['map_score']:.3f}" if "map_score" in m else "-"
    # No ratio against perfect odometry (its ATE is zero up to rounding).
    exact = m.get("odometry_ate_rmse_mm", 0.0) < 1.0
    ratio = f"{m['ate_ratio']:.2f}" if "ate_ratio" in m and not exact else "-"
    return (
        f"| {name} | {m['ate_rmse_mm']:.0f} | {ratio} | {m['final_error_mm']:.0f} | "
        f"{m['heading_rmse_deg']:.1f} | {score} | {m['accepted_registrations']}/"
        f"{m['registrations']} | {m['seconds']:.1f} |"
    )


HEADER = (
    "| mapping | ATE (mm) | ATE / odometry | final error (mm) | heading RMSE (deg) | map score | "
    "registrations accepted | seconds |\n|---|---|---|---|---|---|---|---|"
)


def _map_axes(ax: plt.Axes, result: MappingResult, title: str) -> None:
    xmin, ymin, xmax, ymax = result.grid.extent_mm
    ax.imshow(
        result.grid.to_image(),
        cmap="gray",
        vmin=0,
        vmax=255,
        extent=(xmin / 1000, xmax / 1000, ymin / 1000, ymax / 1000),
    )
    if result.true_poses is not None:
        ax.plot(
            *(result.true_poses[:, :2].T / 1000),
            lw=0.4,
            color=mpl(TRUE_PATH),
            alpha=0.6,
            label="true path",
        )
    estimate = result.poses[:, :2].T / 1000
    ax.plot(*estimate, lw=0.4, color=mpl(ESTIMATE), alpha=0.6, label="estimate")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(loc="upper right", fontsize=6)
    x0, y0, x1, y1 = _content_box(result)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_title(title, fontsize=9)
    ax.tick_params(labelsize=7)


def _content_box(result: MappingResult) -> tuple[float, float, float, float]:
    rows, cols = np.nonzero(result.grid.known())
    c = result.grid.cell_mm / 1000
    x0, y0 = result.grid.ix0 * c, result.grid.iy0 * c
    pad = 0.2
    return (
        x0 + cols.min() * c - pad,
        y0 + rows.min() * c - pad,
        x0 + (cols.max() + 1) * c + pad,
        y0 + (rows.max() + 1) * c + pad,
    )


def figure_maps(results: dict[str, dict[str, MappingResult]], path: Path) -> None:
    """Figure 5.4: maps without and with continuous localization."""
    names = ["odometry only", "thesis (Appendix C)", "ours (defaults)", "rbpf (particle filter)"]
    rooms = [r for r in ("room1", "room2") if r in results]
    fig, axes = plt.subplots(len(rooms), 4, figsize=(13, 3.6 * len(rooms)), squeeze=False)
    for i, room in enumerate(rooms):
        for j, name in enumerate(names):
            m = results[room][name].metrics
            _map_axes(
                axes[i, j],
                results[room][name],
                f"{room}: {name}\nATE {m['ate_rmse_mm']:.0f} mm, map score {m['map_score']:.2f}",
            )
    fig.suptitle("Maps without and with localization (grey unknown, black occupied, white free)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def figure_search(results: dict[tuple[int, float], MappingResult], room: str, path: Path) -> None:
    """Figure 5.6: the effect of the search space."""
    keys = [(0, 0.0), (1, 3.0), (2, 6.0)]
    fig, axes = plt.subplots(1, 3, figsize=(10, 3.8))
    for ax, key in zip(axes, keys, strict=True):
        m = results[key].metrics
        _map_axes(
            ax,
            results[key],
            f"{room}: +-{key[0]} cells x +-{key[1]:g} deg\nATE {m['ate_rmse_mm']:.0f} mm, "
            f"map score {m['map_score']:.2f}",
        )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def figure_errors(results: dict[str, dict[str, MappingResult]], path: Path) -> None:
    """Localization error over time."""
    names = ["odometry only", "thesis (Appendix C)", "ours (defaults)"]
    fig, axes = plt.subplots(1, len(results), figsize=(5 * len(results), 3.4), squeeze=False)
    for ax, (room, runs) in zip(axes[0], results.items(), strict=True):
        for name in names:
            r = runs[name]
            ax.plot(r.times / 60, r.position_errors(), lw=0.8, label=name)
        ax.set_title(room, fontsize=9)
        ax.set_xlabel("time (min)")
        ax.set_ylabel("position error (mm)")
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def figure_open_area(log: Log, runs: dict[str, MappingResult], path: Path) -> None:
    """Section 5.7: in room2's open centre the sonars see nothing; what the overlap guard does."""
    sensor = SonarModel(log.sonar_poses)
    in_range = sensor.in_range(log.sonar).sum(axis=1)
    window = 20  # sweeps (5 s)
    smooth = np.convolve(in_range, np.ones(window) / window, mode="same")
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(9, 5.2), sharex=True)
    top.plot(log.times / 60, smooth, lw=0.8, color="tab:gray")
    top.set_ylabel("in-range readings\nper sweep (5 s mean)")
    top.set_title("room2: open areas starve the short-term maps", fontsize=9)
    for name in ("thesis (Appendix C)", "ours, no overlap guard", "ours (defaults)"):
        r = runs[name]
        bottom.plot(r.times / 60, r.position_errors(), lw=0.8, label=name)
    refused = [
        reg for reg in runs["ours (defaults)"].registrations if not reg.accepted and reg.candidates
    ]
    if refused:
        # Mark where the guard refused to correct, at the anchor's time.
        anchors = np.array([reg.anchor for reg in refused])
        poses = runs["ours (defaults)"].poses[:, :2]
        at = [int(np.argmin(np.hypot(*(poses - a).T))) for a in anchors]
        bottom.plot(
            log.times[at] / 60,
            np.zeros(len(at)),
            "|",
            color="black",
            ms=8,
            label="correction refused (too little overlap)",
        )
    bottom.set_xlabel("time (min)")
    bottom.set_ylabel("position error (mm)")
    bottom.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def import_real_logs(tmp: Path, preset: str, perfect: bool) -> dict[str, dict[str, Log]]:
    """Every shared real log imported at the odometry error ``preset`` with each of
    ``REAL_SEEDS`` and, if ``perfect``, once with perfect odometry; keys ``"seed N"`` and
    ``"perfect"``."""
    out: dict[str, dict[str, Log]] = {}
    for source in sorted(REAL_DATA.glob("*-corrected.log.gz")):
        name = source.name.removesuffix("-corrected.log.gz")
        out[name] = {}
        for seed in REAL_SEEDS:
            path = tmp / f"{name}-{preset}-{seed}.jsonl"
            _timed(
                f"import {name} {preset} seed {seed}",
                lambda src=source, p=path, s=seed: import_carmen(
                    src, p, odometry_noise=preset, seed=s
                ),
            )
            out[name][f"seed {seed}"] = read_log(path)
        if not perfect:
            continue
        path = tmp / f"{name}-perfect.jsonl"
        _timed(
            f"import {name} perfect",
            lambda src=source, p=path: import_carmen(src, p, odometry_noise="none"),
        )
        out[name]["perfect"] = read_log(path)
    return out


REAL_METHODS = (
    "ours",
    "rbpf",
    "graph",
    "ours + rectilinear",
    "rbpf + rectilinear",
    "graph + rectilinear",
)
"""The methods of the real-data table; those named ``+ rectilinear`` map from the odometry the
rectilinear heading prior corrected."""


def real_config(
    method: str, log: Log, key: str
) -> LocalizationConfig | ParticleFilterConfig | PoseGraphConfig:
    """A ``REAL_METHODS`` method's configuration for ``log``, as ``amigo slam`` makes it: the
    odometry model the log's header names (``slam.offline.method_config``), except from perfect
    odometry (``key`` ``"perfect"``), which is not told that its odometry is exact: no odometry
    bound, the ``default`` preset's motion and odometry models."""
    base = method.removesuffix(" + rectilinear")
    return method_config(base, log, "unknown" if key == "perfect" else "auto")[0]


def map_real_log(
    name: str, logs: dict[str, Log], long_readings: bool = True
) -> dict[str, MappingResult]:
    """Odometry only and each of ``REAL_METHODS`` on each seed and from perfect odometry (see
    ``real_config``); and, if ``long_readings``, the particle filter on seed 1 with readings up
    to ``LONG_RANGE_MM``."""
    out: dict[str, MappingResult] = {}
    for key, log in logs.items():
        for method in REAL_METHODS:
            config = real_config(method, log, key)
            prior = rectilinear_for(config) if method.endswith("+ rectilinear") else None
            out[f"{method} {key}"] = _timed(
                f"{name} {key}: {method}",
                lambda lg=log, c=config, p=prior: map_log(lg, config=c, rectilinear=p),
            )
        if key == "perfect":
            continue
        out[f"odometry {key}"] = _timed(
            f"{name} {key}: odometry", lambda lg=log: map_log(lg, config=ODOMETRY)
        )
        out[f"odometry + rectilinear {key}"] = _timed(
            f"{name} {key}: odometry + rectilinear",
            lambda lg=log: map_log(lg, config=ODOMETRY, rectilinear=RECTILINEAR),
        )
    if not long_readings:
        return out
    first = logs[f"seed {REAL_SEEDS[0]}"]
    sensor = SonarModel(first.sonar_poses, **long_range_options(LONG_RANGE_MM))
    rbpf = real_config("rbpf", first, "seed")
    out["rbpf long"] = _timed(
        f"{name} seed {REAL_SEEDS[0]}: rbpf, long readings",
        lambda: map_log(first, config=rbpf, sensor=sensor),
    )
    return out


DEFAULT_NOTE = (
    "The default configuration (`amigo slam` without `--method`, `map_log` without a config, "
    "`SlamObservation` for `ours`; `slam.rectilinear.DEFAULT_RECTILINEAR`) is ours after the "
    "rectilinear heading prior, the one that meets most targets (the table under Targets): "
    "all but Freiburg 101's at the `default` preset, whose walls the sonars rarely pass "
    "within 1 m and, traced within 3 m, leave two seeds of three at 1.00; the particle filter "
    "with the prior meets that one. With it no seed here of any log, at either preset, maps "
    "worse than odometry. Without the prior, ours bounded by the calibrated preset's small "
    "drift corrects nothing on the real logs (1.00). The pose graph with the prior is about "
    "as good on the real logs but two to five times slower in the rooms. The particle filter "
    "alone maps worse than odometry on some seeds of Freiburg 101, Seattle, Orebro and Intel "
    "(its matches, one or two readings under 1 m a scan, are too few to hold its particles to the "
    "truth), and leaves CSAIL as odometry left it (1.00 on each seed): its odometry particle "
    "keeps the highest weight, weighed by the likelihood of no correction while the others "
    "are weighed by the likelihood averaged over their motion prior, and with 1 m between "
    "scans the maps seldom overlap enough to turn that (it is what keeps perfect odometry "
    "exact).",
)
"""What the default configuration is and why, from the tables this script writes."""


TARGET_RATIO = {"room1": 0.15, "room2": 0.15, "intel": 0.5}
"""The targets on the median ATE / odometry (issue 15): the rooms 0.15, Intel 0.5, any other real
log ``OTHER_TARGET_RATIO``."""
OTHER_TARGET_RATIO = 0.7
PERFECT_TARGET_MM = 100.0
"""The never-worse check's target: ATE from perfect odometry at most this (mm)."""
DEFAULT_LABEL = "ours + rectilinear"
"""The default method's name in the tables (``slam.offline.DEFAULT_METHOD`` after the prior)."""


def _seed_keys(runs: dict[str, MappingResult]) -> list[str]:
    """The seed keys (``"seed N"``) of one real log's runs, in the order they were mapped."""
    return [k.removeprefix("ours ") for k in runs if k.startswith("ours seed ")]


def _ate_ratios(runs: dict[str, MappingResult], method: str, seeds: list[str]) -> list[float]:
    """ATE / odometry of ``method`` on each of ``seeds`` of one real log's runs."""
    return [runs[f"{method} {k}"].metrics["ate_ratio"] for k in seeds]


def _target_row(data: str, target: float, medians: dict[str, float]) -> str:
    """One row of the targets table: the default method's median and the best method's."""
    best = min(medians, key=medians.__getitem__)
    default = medians[DEFAULT_LABEL]
    verdict = (
        "met" if default <= target else ("met by " + best if medians[best] <= target else "missed")
    )
    return f"| {data} | <= {target:g} | {default:.2f} | {best} {medians[best]:.2f} | {verdict} |"


def target_rows(
    ratios: dict[str, dict[str, list[float]]],
    real: dict[str, dict[str, MappingResult]],
    at_default: dict[str, dict[str, MappingResult]],
    perfect: dict[str, float],
) -> list[str]:
    """The targets table: per room and real log (at each of ``REAL_PRESETS``), the median
    ATE / odometry of the default method and of the best one, and the largest ATE from perfect
    odometry of the default method (``perfect``: per recording, mm)."""
    rows = [
        "| data | target | default method | best method | verdict |",
        "|---|---|---|---|---|",
    ]
    for room, by_method in ratios.items():
        medians = {
            name: float(np.median(values))
            for name, values in by_method.items()
            if name != "odometry only"
        }
        rows.append(_target_row(room, TARGET_RATIO[room], medians))
    for preset, logs in zip(REAL_PRESETS, (real, at_default), strict=True):
        for name, runs in logs.items():
            seeds = _seed_keys(runs)
            medians = {
                method: float(np.median(_ate_ratios(runs, method, seeds)))
                for method in REAL_METHODS
            }
            target = TARGET_RATIO.get(name, OTHER_TARGET_RATIO)
            rows.append(_target_row(f"{name}, `{preset}`", target, medians))
    worst = max(perfect, key=perfect.__getitem__)
    verdict = "met" if perfect[worst] <= PERFECT_TARGET_MM else "missed"
    rows.append(
        f"| perfect odometry, {len(perfect)} recordings: largest ATE (mm) | "
        f"<= {PERFECT_TARGET_MM:g} | {perfect[worst]:.0f} ({worst}) | | {verdict} |"
    )
    return rows


def real_rows(real: dict[str, dict[str, MappingResult]]) -> list[str]:
    """The real-data table: medians over the seeds, per-seed ratios, the perfect-odometry ATE."""
    rows = [
        "| log | scans | path (m) | odometry ATE (mm) | method | ATE (mm) | ATE / odometry per "
        "seed | median | RPE odometry / method (mm/m) | RPE odometry / method (deg/m) | perfect "
        "odometry: ATE (mm) | seconds |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, runs in real.items():
        seeds = _seed_keys(runs)
        odo = [runs[f"odometry {k}"].metrics for k in seeds]
        truth = runs[f"ours {seeds[0]}"].true_poses
        path = float(np.hypot(*np.diff(truth[:, :2], axis=0).T).sum()) / 1000.0
        med = lambda ms, key: float(np.median([m[key] for m in ms]))  # noqa: E731
        for method in REAL_METHODS:
            ms = [runs[f"{method} {k}"].metrics for k in seeds]
            ratios = [m["ate_ratio"] for m in ms]
            perfect = runs[f"{method} perfect"].metrics
            rows.append(
                f"| {name} | {ms[0]['sweeps']} | {path:.0f} | {med(odo, 'ate_rmse_mm'):.0f} | "
                f"{method} | {med(ms, 'ate_rmse_mm'):.0f} | "
                f"{', '.join(f'{r:.2f}' for r in ratios)} | {np.median(ratios):.2f} | "
                f"{med(odo, 'rpe_translation_mm_per_m'):.0f} / "
                f"{med(ms, 'rpe_translation_mm_per_m'):.0f} | "
                f"{med(odo, 'rpe_rotation_deg_per_m'):.2f} / "
                f"{med(ms, 'rpe_rotation_deg_per_m'):.2f} "
                f"| {perfect['ate_rmse_mm']:.0f} | {med(ms, 'seconds'):.1f} |"
            )
    return rows


def preset_rows(real: dict[str, dict[str, MappingResult]]) -> list[str]:
    """ATE / odometry of each of ``REAL_METHODS`` per log: the median over the seeds and, in
    brackets, each seed's."""
    rows = [
        "| log | odometry ATE (mm) | " + " | ".join(REAL_METHODS) + " |",
        "|---|---|" + "---|" * len(REAL_METHODS),
    ]
    for name, runs in real.items():
        seeds = _seed_keys(runs)
        odometry = np.median([runs[f"odometry {k}"].metrics["ate_rmse_mm"] for k in seeds])
        cells = []
        for method in REAL_METHODS:
            ratios = _ate_ratios(runs, method, seeds)
            each = ", ".join(f"{r:.2f}" for r in ratios)
            cells.append(f"{np.median(ratios):.2f} ({each})")
        rows.append(f"| {name} | {odometry:.0f} | " + " | ".join(cells) + " |")
    return rows


def long_range_rows(real: dict[str, dict[str, MappingResult]]) -> list[str]:
    """The particle filter on seed 1 with the thesis's cut-off and with long readings."""
    rows = [
        f"| log | in-range readings per scan, < 1 m / < {LONG_RANGE_MM / 1000:g} m | ATE / "
        f"odometry, < 1 m | ATE / odometry, < {LONG_RANGE_MM / 1000:g} m | seconds, < 1 m / "
        f"< {LONG_RANGE_MM / 1000:g} m |",
        "|---|---|---|---|---|",
    ]
    for name, runs in real.items():
        short, long = runs[f"rbpf seed {REAL_SEEDS[0]}"], runs["rbpf long"]
        rows.append(
            f"| {name} | {short.metrics['readings_per_sweep']:.1f} / "
            f"{long.metrics['readings_per_sweep']:.1f} | {short.metrics['ate_ratio']:.2f} | "
            f"{long.metrics['ate_ratio']:.2f} | {short.metrics['seconds']:.1f} / "
            f"{long.metrics['seconds']:.1f} |"
        )
    return rows


def rectilinear_rows(real: dict[str, dict[str, MappingResult]]) -> list[str]:
    """How the rectilinear heading prior fares on each real log: wall directions seen and
    taken, per seed and from perfect odometry, and the ratios of ours with and without it."""
    rows = [
        "| log | walls traced within (m), per seed | wall directions taken / seen, per seed | "
        "from perfect odometry: taken / seen, ATE (mm) | odometry + rectilinear: ATE / "
        "odometry per seed | ours: median ATE / odometry, without / with |",
        "|---|---|---|---|---|---|",
    ]
    for name, runs in real.items():
        seeds = _seed_keys(runs)
        with_prior = [runs[f"ours + rectilinear {k}"].metrics for k in seeds]
        alone = _ate_ratios(runs, "odometry + rectilinear", seeds)
        perfect = runs["ours + rectilinear perfect"].metrics
        without = np.median(_ate_ratios(runs, "ours", seeds))
        rows.append(
            f"| {name} | "
            + ", ".join(f"{m['wall_range_mm'] / 1000:g}" for m in with_prior)
            + " | "
            + ", ".join(f"{m['wall_runs_accepted']} / {m['wall_runs']}" for m in with_prior)
            + f" | {perfect['wall_runs_accepted']} / {perfect['wall_runs']}, "
            f"{perfect['ate_rmse_mm']:.0f} | {', '.join(f'{r:.2f}' for r in alone)} | "
            f"{without:.2f} / {np.median([m['ate_ratio'] for m in with_prior]):.2f} |"
        )
    return rows


def figure_real_maps(real: dict[str, dict[str, MappingResult]], path: Path) -> None:
    """Each real log mapped (seed 1) with odometry alone, ours, the particle filter and ours
    after the rectilinear heading prior."""
    fig, axes = plt.subplots(len(real), 4, figsize=(16, 3.6 * len(real)), squeeze=False)
    for row, (name, runs) in enumerate(real.items()):
        first = _seed_keys(runs)[0]
        _map_axes(axes[row][0], runs[f"odometry {first}"], f"{name}: odometry only ({first})")
        _map_axes(axes[row][1], runs[f"ours {first}"], f"{name}: ours ({first})")
        _map_axes(axes[row][2], runs[f"rbpf {first}"], f"{name}: rbpf ({first})")
        _map_axes(
            axes[row][3],
            runs[f"ours + rectilinear {first}"],
            f"{name}: ours + rectilinear ({first})",
        )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _timed(what: str, fn: Callable[[], object]) -> object:
    start = time.perf_counter()
    out = fn()
    print(f"{what}: {time.perf_counter() - start:.1f} s", flush=True)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=30.0, help="length of each recording")
    parser.add_argument("--no-real", action="store_true", help="skip the real logs")
    parser.add_argument("--out", type=Path, default=DOCS / "experiments.md")
    args = parser.parse_args()
    FIGURES.mkdir(parents=True, exist_ok=True)
    started = time.perf_counter()

    logs: dict[str, Log] = {}
    seeded: dict[str, list[Log]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for first_seed, room in enumerate(("room1", "room2"), start=1):
            seeded[room] = []
            for seed in (first_seed, *EXTRA_SEEDS):
                path = Path(tmp) / f"{room}-{seed}.jsonl"
                _timed(
                    f"record {room} seed {seed}",
                    lambda p=path, r=room, s=seed: record_sim(
                        p, world=r, minutes=args.minutes, seed=s
                    ),
                )
                seeded[room].append(read_log(path))
            logs[room] = seeded[room][0]
        real = {} if args.no_real else import_real_logs(Path(tmp), REAL_PRESETS[0], perfect=True)
        at_default = (
            {} if args.no_real else import_real_logs(Path(tmp), REAL_PRESETS[1], perfect=False)
        )

    results: dict[str, dict[str, MappingResult]] = {}
    for name, log in logs.items():
        results[name] = {}
        for variant in VARIANTS:
            results[name][variant.name] = _timed(
                f"{name}: {variant.name}", lambda lg=log, v=variant: run(lg, v)
            )
    for room in ("room1", "room2"):
        truth_as_odometry = perfect_odometry(logs[room])
        results[room]["ours, perfect odometry"] = _timed(
            f"{room}: perfect odometry", lambda lg=truth_as_odometry: run(lg, VARIANTS[2])
        )
        rectilinear = next(v for v in VARIANTS if v.name == "ours + rectilinear")
        results[room]["ours + rectilinear, perfect odometry"] = _timed(
            f"{room}: perfect odometry, rectilinear",
            lambda lg=truth_as_odometry, v=rectilinear: run(lg, v),
        )
    by_name = {v.name: v for v in VARIANTS}
    ratios: dict[str, dict[str, list[float]]] = {}
    for room, room_logs in seeded.items():
        ratios[room] = {}
        for name in SEED_VARIANTS:
            ratios[room][name] = [results[room][name].metrics["ate_ratio"]] + [
                _timed(f"{room} seed: {name}", lambda lg=lg, v=by_name[name]: run(lg, v)).metrics[
                    "ate_ratio"
                ]
                for lg in room_logs[1:]
            ]
    default_variant = by_name[DEFAULT_LABEL]
    perfect_rooms = {
        f"{room} seed {lg.header['seed']}": _timed(
            f"{room} seed {lg.header['seed']}: perfect odometry, {DEFAULT_LABEL}",
            lambda lg=lg: run(perfect_odometry(lg), default_variant),
        ).metrics["ate_rmse_mm"]
        for room, room_logs in seeded.items()
        for lg in room_logs
    }
    search: dict[str, dict[tuple[int, float], MappingResult]] = {}
    for room in ("room1", "room2"):
        search[room] = {}
        for cells in SEARCH_CELLS:
            for degrees in SEARCH_DEG:
                variant = search_variant(cells, degrees)
                search[room][(cells, degrees)] = _timed(
                    f"{room}: {variant.name}", lambda lg=logs[room], v=variant: run(lg, v)
                )

    real_results = {name: map_real_log(name, runs) for name, runs in real.items()}
    default_results = {
        name: map_real_log(f"{name} {REAL_PRESETS[1]}", runs, long_readings=False)
        for name, runs in at_default.items()
    }
    if real_results:
        figure_real_maps(real_results, FIGURES / "maps_real_logs.png")
    figure_maps(results, FIGURES / "maps_localization.png")
    figure_search(search["room1"], "room1", FIGURES / "search_space_room1.png")
    figure_search(search["room2"], "room2", FIGURES / "search_space_room2.png")
    figure_errors(results, FIGURES / "error_over_time.png")
    figure_open_area(logs["room2"], results["room2"], FIGURES / "open_area.png")
    write_report(
        args,
        logs,
        results,
        search,
        ratios,
        real_results,
        default_results,
        perfect_rooms,
        time.perf_counter() - started,
    )
    print(f"wrote {args.out} and {FIGURES}/ in {time.perf_counter() - started:.0f} s")


def write_report(
    args, logs, results, search, ratios, real, at_default, perfect_rooms, seconds
) -> None:
    lines = [
        "# The thesis's SLAM experiments, reproduced",
        "",
        "Generated by `benchmarks/thesis_experiments.py` (do not edit by hand); run it again to "
        f"refresh. This run took {seconds / 60:.1f} minutes on a shared 2-core machine; the "
        "seconds below are single-core mapping times.",
        "",
        "## Setup",
        "",
        f"- `room1` and `room2`: {args.minutes:g}-minute simulated recordings "
        "(`slam.record.record_sim`: the avoid behaviour at 80 mm/s, a sweep every 250 ms, the "
        "`default` odometry noise, seeds 1 and 2), "
        + ", ".join(f"{k} {len(v)} sweeps" for k, v in logs.items())
        + ".",
    ]
    if real:
        lines.append(
            f"- Real logs: {', '.join(real)} from `../shared/data` (`amigo import-carmen`): "
            "pseudo-sonar from the laser for the six front transducers, the corrected laser "
            f"poses as truth, simulated odometry at the importer's default preset, "
            f"`{REAL_PRESETS[0]}` (calibrated on a real robot's published errors), and at the "
            f"rooms' `{REAL_PRESETS[1]}` with seeds {', '.join(map(str, REAL_SEEDS))}, and "
            "once perfect odometry (`--odometry-noise none`). Each method is configured as "
            "`amigo slam` configures it: the odometry bound and motion model of the preset the "
            "log's header names (`slam.offline.method_config`)."
        )
    lines += [
        "- ATE: RMSE of the position error against the true trajectory, with no re-alignment "
        "(the start pose is known); ATE / odometry: the same divided by raw odometry's ATE.",
        "- RPE: relative pose error per metre travelled, over 2 m segments of the true path "
        "(`slam.mapping.relative_pose_error`): translation in mm per m, rotation in deg per m.",
        "- Map score: the share of known cells labelled right (belief >= 0.7 within two cells "
        "of a true wall, or <= 0.3 in the free space reachable from the start), "
        "`slam.mapping.map_metrics`.",
        "- Thesis (Appendix C): maturity 45 in-range readings, +-1 cell x +-3 deg at 1 deg "
        "(63 poses), score = summed absolute difference with an empty overlap as a perfect "
        "match, sensor model half-angle 7 deg (the Matlab `sonar_model`'s B).",
        "- Ours: maturity 180, label score (share of confidently known cells whose "
        "occupied/free label disagrees), at least 40 common cells before anything is "
        "corrected, and a correction only where a quarter of the short-term map lies on "
        "ground the long-term map knows confidently and the readings' echoes do not "
        "contradict it (refused when, with the correction, the readings miss the long-term "
        "map more than without by over 2 standard errors: a reading agrees where a point "
        "of its arc lies on an occupied cell), the search growing by a cell and a "
        "degree per 1.5 m travelled without a "
        "registration (up to +-3 cells x +-6 deg), half-angle 15 deg; registration against "
        "the long-term map without the last 3 short-term maps (reference delay), the "
        "correction as the score-weighted mean of the candidates (temperature 0.01), the "
        "odometry's systematic heading drift learned from the corrections (prior distance "
        "5 m), and short-term maps closed early after 20 sweeps (5 s) without an in-range "
        "reading (registered only from 60 readings on). Rows 'ours, ...' undo one of these "
        "changes each (`slam.localization.LocalizationConfig` explains each).",
        f"- rbpf (`amigo slam --method rbpf`, `slam.particle_filter`): {RBPF.particles} "
        "particles, each with its own grid and its own dead reckoning: a systematic heading "
        f"drift (drawn with a deviation of {RBPF.drift_deg_per_m:g} deg per m, learned from "
        f"{RBPF.drift_gain:g} of its corrections) and a turn-scale error (deviation "
        f"{RBPF.turn_error:.0%}); particle 0 follows the odometry exactly and is never "
        f"resampled away. Multiscans of {RBPF.multiscan_mm / 1000:g} m of travel (or "
        f"{RBPF.multiscan_readings} readings), matched from {RBPF.min_readings} readings on "
        "with the sonar's first-echo model (an echo on the arc at the measured range, a free "
        f"cone before it; at most {RBPF.max_match_readings} readings under "
        f"{RBPF.match_range_mm / 1000:g} m, {RBPF.reading_nats:g} nat per confirmed echo) "
        f"against each particle's map drawn with readings under {RBPF.map_range_mm / 1000:g} m "
        f"and without its last {RBPF.reference_delay} multiscan; the improved proposal over "
        f"{RBPF.steps}^3 rigid corrections spanning three standard deviations of the motion "
        f"model (heading {RBPF.deg_per_m:g} deg per m and {RBPF.deg_per_turn:g} deg per turn, "
        f"position {RBPF.mm_per_m:g} mm per m: half the `default` preset's 95th percentiles), "
        "then a finer lattice inside the drawn cell; the weights take "
        f"{RBPF.weight_share:g} of the log-likelihood; selective resampling below an "
        f"effective sample size of {RBPF.resample_threshold:g} x particles; filter seed "
        f"{RBPF.seed}. Its parameters were set on room1 seed 1 and Intel seed 1 (the "
        "other seeds and logs are unseen).",
        f"- graph (`amigo slam --method graph`, `slam.pose_graph`): nodes of "
        f"{GRAPH.node_mm / 1000:g} m of travel; the newest {GRAPH.query_nodes} nodes' readings "
        f"under {GRAPH.match_range_mm / 1000:g} m matched against the map of "
        f"{2 * GRAPH.reference_nodes + 1} nodes around each of the {GRAPH.max_matches} nearest "
        f"earlier passes, on {GRAPH.match_cell_mm:g} mm cells, headings {GRAPH.step_deg:g} deg "
        "apart, by an FFT correlation of each reading's arc and cone with the reference map; "
        "the best candidate as a match's estimate and the candidates' posterior spread about "
        f"it (temperature {GRAPH.temperature:g}) as its uncertainty, used when its heading "
        f"deviation is at most {GRAPH.max_match_sigma_deg:g} deg, within a window of "
        f"{GRAPH.search_sigmas:g} standard deviations of the odometry model's error (no "
        f"match where that exceeds {GRAPH.max_search_deg:g} deg); the odometry's heading "
        "drift per metre and turn scale estimated in the graph; Levenberg-Marquardt with a "
        "Cauchy kernel and a "
        f"{GRAPH.gate_sigmas:g}-sigma gate. Its parameters were set on room1 seed 1 and Intel "
        "seed 1 (the other seeds and logs are unseen).",
        "- '+ rectilinear' (`amigo slam --rectilinear`, `slam.rectilinear`): before the method "
        "maps, the odometry's heading is corrected from the walls the sonars trace, taking "
        "the walls to meet at right angles. Per transducer, the echoes (the readings the "
        "sensor model uses, under 1 m) of consecutive sweeps form a run while "
        f"they lie on a line (RMS residual at most {RECTILINEAR.max_residual_mm:g} mm) and "
        f"the robot turns at most {RECTILINEAR.max_turn_deg:g} deg; a run of at least "
        f"{RECTILINEAR.min_points} echoes over {RECTILINEAR.min_length_mm / 1000:g} m is a wall "
        "direction. A Kalman filter over the heading correction, the heading drift per metre "
        "and the building's axes (modulo 90 deg) takes each direction within a "
        f"{RECTILINEAR.gate_sigmas:g}-sigma gate capped at "
        f"{RECTILINEAR.max_innovation_deg:g} deg (a wall further off could belong to the next "
        "axis: on CSAIL, where the sonars trace a wall every 25 m or so, the uncapped gate let "
        "one wall turn the correction 32 deg the wrong way; the cap was set from that trace on "
        "CSAIL seed 1 with the `labmate-borenstein1996` preset), with the `default` preset's "
        "random heading "
        f"walk ({RECTILINEAR.heading_walk_deg_per_sqrt_m:g} deg per square root of metre) as "
        "its process noise; a second filter assumes exact odometry, and the correction is "
        "applied only once the walls are "
        f"{RECTILINEAR.min_evidence_nats:g} nats more likely under drifting odometry than under "
        "exact odometry, so exact odometry is left as it is; the applied correction turns "
        f"at most {RECTILINEAR.max_slew_deg_per_m:g} deg per m (a jump spoils the "
        "registrations of ours and the odometry edges of the pose graph); the particle "
        "filter, whose particles draw their own drift, takes it at once "
        "(`slam.offline.rectilinear_for`). "
        f"The whole recording is followed from {RECTILINEAR.drift_hypotheses} initial drifts "
        f"(+-{1.5 * RECTILINEAR.drift_sigma_deg_per_m:g} deg per m) and the filter under which "
        "the walls are most likely is kept (the first wall fixes the axes only modulo 90 deg: "
        "on CSAIL it comes after 52 m, the odometry 45 deg off by then), and where the walls "
        "decide that the odometry drifts, the path before is corrected too, the correction "
        "growing with the distance travelled up to the one asked for there "
        "(`RectilinearConfig.drift_hypotheses`, `whole_log_decision`; found on CSAIL seed 1, "
        "then compared on every seed of CSAIL, Intel, Seattle, Orebro and the rooms: no seed of "
        "those is unseen). "
        "Where the sonars trace fewer than "
        f"{RECTILINEAR.min_walls_per_m:g} walls per metre within 1 m (Freiburg 101 none, "
        "Orebro 4 in 221 m, where CSAIL traces one every 17 m, Intel and Seattle one every 4-8 "
        "m, the rooms one every 1-2 m), the whole recording is traced again from echoes under "
        f"{RECTILINEAR.sparse_range_mm / 1000:g} m and the correction needs "
        f"{RECTILINEAR.sparse_min_evidence_nats:g} nats (`RectilinearConfig.sparse_range_mm`, "
        "`min_walls_per_m`, `sparse_min_evidence_nats`; `amigo slam --sparse-wall-range-mm`): "
        "longer echoes land off the transducer's axis, and traced to 1.5-3 m on every log they "
        "take CSAIL from perfect odometry 15-17 m off; on the first 44 m of Freiburg 101 two "
        "runs seen at once on a wall 13 deg off the axes make drift 15.7 nats likelier than "
        "exact odometry (the range set on seed 1 of Freiburg 101 and Orebro and their perfect "
        "odometry: 1.5 m leaves Freiburg 101 uncorrected, 4 m takes it 3.6 m off from perfect "
        "odometry; the evidence on the Freiburg 101 excerpt's perfect odometry; seeds 2 and 3 "
        "were looked at too). "
        "The rest was set on room1 seed 1 and Intel "
        "seed 1 (the other seeds and logs are unseen); the simulated rooms are perfectly "
        "rectilinear, the best case, and the real logs the honest test.",
        "",
        "## Odometry noise presets",
        "",
        "What each simulated preset (`backends.sim.odometry.ODOMETRY_PRESETS`, the importer's "
        "`--odometry-noise`) drifts: 95th percentiles over 40 seeds of an AmigoBot driving "
        "10 m straight and turning four times on the spot (`slam.offline.ODOMETRY_BOUNDS`, "
        "measured again by `tests/slam/test_offline.py`). The importer's default is "
        f"`{IMPORT_ODOMETRY_NOISE}`; the simulator's, and the rooms' here, `default`. "
        "`labmate-borenstein1996` is calibrated on published measurements (a TRC LabMate's "
        "wheel mismatch and wheel base error before its UMBmark calibration, Borenstein and Feng "
        "1996, and per-wheel random errors from Chong and Kleeman 1997; docs/recording.md gives "
        "the figures): `default` is a plausible AmigoBot chosen by hand, `high` three times its "
        "systematic errors and four times its slip variances.",
        "",
        "| preset | heading (deg per m) | heading (deg per turn) | position (mm per m) |",
        "|---|---|---|---|",
        *(
            f"| {name} | {per_m:.2f} | {per_turn:.2f} | {mm:.0f} |"
            for name, (per_m, per_turn, mm) in ODOMETRY_BOUNDS.items()
        ),
        "",
    ]
    perfect = perfect_rooms | {
        name: runs[f"{DEFAULT_LABEL} perfect"].metrics["ate_rmse_mm"] for name, runs in real.items()
    }
    lines += [
        "## Targets",
        "",
        "Median ATE / odometry over the seeds (the rooms: the seeds of 'How much one run "
        f"varies'; the real logs: seeds {', '.join(map(str, REAL_SEEDS))}, at each preset) of "
        f"the default method ({DEFAULT_LABEL}) and of the best of the methods mapped, against "
        "the targets; and the default method from perfect odometry on every recording.",
        "",
        *target_rows(ratios, real, at_default, perfect),
        "",
        "The default method from perfect odometry, ATE (mm): "
        + ", ".join(f"{name} {ate:.0f}" for name, ate in perfect.items())
        + ".",
        "",
    ]
    if real:
        lines += [
            "## Real logs",
            "",
            f"Medians over the seeds of the simulated odometry error (`{REAL_PRESETS[0]}`, the "
            "importer's default); each method with the odometry model of that preset (ours: "
            "its corrections bounded by the preset's drift; rbpf: its motion model; graph: its "
            "odometry errors scaled). Perfect odometry: the same log imported with "
            "`--odometry-noise none`, mapped by each method without being told the odometry "
            "is exact (the never-worse check: it must stay within 100 mm; no bound, the "
            "particle filter's motion model spreads its particles as the `default` preset "
            "would, and its odometry particle has to win).",
            "",
            *real_rows(real),
            "",
            *DEFAULT_NOTE,
            "",
            "Maps of seed 1 without localization (odometry only), with ours, with the "
            "particle filter and with ours after the rectilinear heading prior (grey unknown, "
            "black occupied, white free; the paths as the legends say):",
            "",
            "![real logs](figures/maps_real_logs.png)",
            "",
            "### The rectilinear heading prior on each log",
            "",
            "Wall directions (runs of echoes along a wall) the heading prior saw and took in "
            "'ours + rectilinear'; the odometry corrected by the prior alone, without any "
            "mapping method; and ours without and with it. A log whose walls are seen rarely "
            "under 1 m has them traced under "
            f"{RECTILINEAR.sparse_range_mm / 1000:g} m (the range they were traced within, "
            "per seed); walls that do not meet at right angles are refused by the filter's gate "
            "(taken < seen).",
            "",
            *rectilinear_rows(real),
            "",
            f"### At the `{REAL_PRESETS[1]}` preset",
            "",
            f"The same logs imported at `{REAL_PRESETS[1]}` (the rooms' preset, chosen by hand: "
            "more heading drift per metre and position error than the calibrated one, less "
            "per turn), each method with that preset's odometry model. ATE / odometry, the "
            "median over the seeds and each seed's:",
            "",
            *preset_rows(at_default),
            "",
            "### Long sonar readings",
            "",
            "The thesis's sensor model ignores readings of 1 m and more. With "
            f"`--sonar-range-mm {LONG_RANGE_MM:g}` readings up to {LONG_RANGE_MM / 1000:g} m "
            "are used; beyond the model range R = 910 mm a reading adds only the angular half "
            "of its certainty (at most P = 0.745 on the axis instead of 0.99), since its echo's "
            "place across the cone is uncertain by half its range. The particle filter on seed "
            "1 of each log:",
            "",
            *long_range_rows(real),
            "",
        ]
    for name, runs in results.items():
        lines += [f"## {name}", "", HEADER]
        lines += [_row(variant, r.metrics) for variant, r in runs.items()]
        lines.append("")
    seeds = ", ".join(str(s) for s in EXTRA_SEEDS)
    lines += [
        "## How much one run varies",
        "",
        f"ATE / odometry's ATE on the main recording and on recordings with seeds {seeds} "
        "(same rooms, same length, same noise preset); single runs vary a lot, because one bad "
        "registration stays in the map and everything after it is registered against it.",
        "",
        "| room | mapping | ATE / odometry per seed | median |",
        "|---|---|---|---|",
    ]
    for room, rows in ratios.items():
        for name, values in rows.items():
            per_seed = ", ".join(f"{v:.2f}" for v in values)
            lines.append(f"| {room} | {name} | {per_seed} | {np.median(values):.2f} |")
    lines.append("")
    lines += [
        "## Search space (figure 5.6)",
        "",
        "Our defaults otherwise, with the search fixed (no growth).",
        "",
    ]
    for room, runs in search.items():
        lines += [f"### {room}", "", HEADER]
        lines += [_row(f"+-{c} cells x +-{d:g} deg", r.metrics) for (c, d), r in runs.items()]
        lines.append("")
    lines += [
        "## Figures",
        "",
        "Maps without and with continuous localization (figure 5.4):",
        "",
        "![maps](figures/maps_localization.png)",
        "",
        "The effect of the search space (figure 5.6):",
        "",
        "![search room1](figures/search_space_room1.png)",
        "",
        "![search room2](figures/search_space_room2.png)",
        "",
        "Localization error over time:",
        "",
        "![errors](figures/error_over_time.png)",
        "",
        "The open-area problem (section 5.7) in room2:",
        "",
        "![open area](figures/open_area.png)",
        "",
        "## Compared with the thesis",
        "",
    ]
    lines += discussion(results, search, ratios)
    args.out.write_text("\n".join(lines) + "\n", encoding="utf-8")


def discussion(results, search, ratios) -> list[str]:
    def m(room: str, name: str) -> dict:
        return results[room][name].metrics

    out = []
    for room in ("room1", "room2"):
        odo, thesis = m(room, "odometry only"), m(room, "thesis (Appendix C)")
        ours, perfect = m(room, "ours (defaults)"), m(room, "ours, perfect odometry")
        median = np.median(ratios[room]["ours (defaults)"])
        thesis_median = np.median(ratios[room]["thesis (Appendix C)"])
        rbpf = m(room, "rbpf (particle filter)")
        rect_perfect = m(room, "ours + rectilinear, perfect odometry")
        out.append(
            f"- {room}, the rectilinear heading prior (a perfectly rectilinear room, its best "
            "case): median ratio over seeds "
            f"{np.median(ratios[room]['ours + rectilinear']):.2f} with ours (without "
            f"{median:.2f}), {np.median(ratios[room]['graph + rectilinear']):.2f} with the pose "
            f"graph (without {np.median(ratios[room]['graph (pose graph)']):.2f}); from perfect "
            f"odometry ours with the prior ends at an ATE of {rect_perfect['ate_rmse_mm']:.0f} mm "
            f"(without {perfect['ate_rmse_mm']:.0f} mm)."
        )
        out.append(
            f"- {room}, the particle filter: ATE {rbpf['ate_rmse_mm']:.0f} mm (ratio "
            f"{rbpf['ate_ratio']:.2f}, median over seeds "
            f"{np.median(ratios[room]['rbpf (particle filter)']):.2f}) in "
            f"{rbpf['seconds']:.1f} s, against ours {ours['ate_rmse_mm']:.0f} mm in "
            f"{ours['seconds']:.1f} s."
        )
        out.append(
            f"- {room}: odometry alone drifts to an ATE of {odo['ate_rmse_mm']:.0f} mm "
            f"(heading RMSE {odo['heading_rmse_deg']:.0f} deg); the thesis's localization "
            f"gives {thesis['ate_rmse_mm']:.0f} mm (ratio {thesis['ate_ratio']:.2f}, median "
            f"over seeds {thesis_median:.2f}), ours {ours['ate_rmse_mm']:.0f} mm (ratio "
            f"{ours['ate_ratio']:.2f}, median over seeds {median:.2f}); map scores "
            f"{odo['map_score']:.2f}, {thesis['map_score']:.2f}, {ours['map_score']:.2f}. "
            f"From perfect odometry our localization ends at an ATE of "
            f"{perfect['ate_rmse_mm']:.0f} mm: registration noise, not odometry, sets that floor."
        )
    out.append(
        "- Ours from perfect odometry on other seeds (30-minute recordings, seeds 1-3, 11 "
        "and 12; the heading prior leaves exact odometry alone, so with it the same): room1 "
        "25-42 mm, room2 39-74 mm. Without the echo check room2 seed 11 gave 195 mm: a "
        "gap-closed short-term map of 90 readings was corrected by 2.5 deg, beating no "
        "correction by 6 standard errors of the cell score, while at the true pose 86 of its "
        "159 occupied cells lie on cells the long-term map has seen free, since a reading's "
        "arc spans the whole 30 deg cone while only one point of it echoed. Its readings "
        "speak against that correction by 5.4 standard errors (a reading agrees when a point "
        "of its arc lies on an occupied cell, misses by 1 when none does on known ground, by "
        "0.5 when an occupied cell lies in its cone short of the echo): the cell score picks "
        "the correction and the echoes may veto it (`max_echo_contradiction`, 2 standard "
        "errors); a vetoed short-term map counts as registered, so the search stops growing "
        "(without that, seed 11 gave 121 mm). With default noise the medians of ATE / "
        "odometry (seeds 1-3; room1 1, 11, 12; room2 2, 11, 12) move by at most 0.012, with "
        "the prior room1 0.05 and 0.06, room2 0.10 and 0.08 (without the check 0.05, 0.06, "
        "0.10, 0.07), and the real logs map as before. Asking instead that the echoes favour "
        "the correction by one standard error kept perfect odometry within 63 mm but let "
        "ours without the prior drift (room2 seeds 1-3 median 0.45 instead of 0.18); scoring "
        "per reading alone (any point of the arc on an occupied cell) kept every seed within "
        "71 mm but no longer pinned the heading (room2 median 0.18 to 0.30); registering "
        "full short-term maps only gave 43 mm and 0.21 (seed 12: 0.79); penalties on the "
        "correction's size or heading, or a minimum relative gain, 105-154 mm. The veto was "
        "set on room2 seeds 1 and 11 and room1 seed 1."
    )
    for room, runs in search.items():
        best = min(runs, key=lambda k, r=runs: r[k].metrics["ate_rmse_mm"])
        ate = {k: r.metrics["ate_rmse_mm"] for k, r in runs.items()}
        larger = "worse" if ate[(2, 6.0)] > ate[(1, 3.0)] else "not worse"
        out.append(
            f"- Search space, {room}: the lowest ATE came from +-{best[0]} cells x "
            f"+-{best[1]:g} deg ({ate[best]:.0f} mm); the thesis's +-1 x +-3 gave "
            f"{ate[(1, 3.0)]:.0f} mm, the largest, +-2 x +-6, {ate[(2, 6.0)]:.0f} mm ({larger}, "
            f"where the thesis found larger searches worse), and +-1 cell x +-0 deg "
            f"{ate[(1, 0.0)]:.0f} mm against odometry's {ate[(0, 0.0)]:.0f} mm: the odometry "
            "error that matters is in the heading."
        )
    for room in ("room1", "room2"):
        ours, young = m(room, "ours (defaults)"), m(room, "ours, maturity 45")
        guard = m(room, "ours, no overlap guard")
        registrations = results[room]["ours (defaults)"].registrations
        # The first short-term map has nothing to register against: not counted.
        refused = sum(not r.accepted and r.candidates > 0 for r in registrations[1:])
        median = float(np.median(ratios[room]["ours (defaults)"]))
        out.append(
            f"- {room}: maturity 45 instead of 180 gives an ATE of {young['ate_rmse_mm']:.0f} mm "
            f"against {ours['ate_rmse_mm']:.0f} mm. The overlap guard refused "
            f"{refused} of the other {ours['registrations'] - 1} corrections (ATE without it "
            f"{guard['ate_rmse_mm']:.0f} mm). The median ratio over seeds, {median:.2f}, "
            f"{'meets' if median < 0.5 else 'misses'} the target of well under 0.5."
        )
        undone = ", ".join(
            f"{name.removeprefix('ours, ')} {m(room, name)['ate_rmse_mm']:.0f} mm"
            for name in (
                "ours, no reference delay",
                "ours, best candidate only",
                "ours, no drift learning",
                "ours, no gap split",
            )
        )
        out.append(
            f"- {room}: ATE with one of the newer changes undone (defaults "
            f"{ours['ate_rmse_mm']:.0f} mm): {undone}; median ratio over seeds without drift "
            f"learning {np.median(ratios[room]['ours, no drift learning']):.2f}."
        )
    out += [
        "- The open-area problem (section 5.7) is the figure above: room2's open centre gives "
        "long stretches with few in-range readings. A short-term map spanning such a gap joins "
        "readings from both sides with the heading error accumulated in between, which no "
        "rigid correction fits: ours closes the short-term map at the gap instead. Worse, "
        "registered against the whole long-term map, a short-term map mostly meets the one "
        "before it, so registration chains short-term maps and the map turns with the robot "
        "(even from perfect odometry); the reference delay removes that.",
        "- We do not know the thesis's errors (it reports maps, not numbers), and our sonar and "
        "odometry are simulated, so differences are of setting as much as of method. Rows that "
        "undo one change each often differ from the defaults by less than the spread between "
        "seeds: read single-run differences of less than about a factor of two as noise.",
    ]
    return out


if __name__ == "__main__":
    main()
