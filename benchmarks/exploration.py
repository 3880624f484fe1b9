"""Exploration benchmark: frontier exploration against the avoid behaviour, one robot and two.

For each world, over several seeds of the simulator's noise, in lock-step simulated time:
frontier exploration (``slam.explorer``) and the avoid behaviour (the thesis's, with the same live
SLAM) for the same robot time; the median coverage at the end and the median robot time to 90 %
(room1, room2) or 80 % (office); and two robots exploring on their merged map (start poses known)
against one, with the speed-up of the time to the target. Prints the figures and writes the
coverage curves and maps to docs/figures/ (``--figures``).

    nice -n 10 python benchmarks/exploration.py --worlds room1 room2 --seeds 0 1 2
    nice -n 10 python benchmarks/exploration.py --worlds office --seeds 0 --team-seeds 0
    python benchmarks/exploration.py --replot runs/office-frontier.json runs/office-avoid.json

``--json`` keeps every run's coverage curve; ``--replot`` draws the coverage figures again from
such files (the curves of runs made apart, say frontier and avoid, in one figure per world).

    nice -n 10 python benchmarks/exploration.py --worlds office --seeds 10 --odometry none \
        --no-localization --behaviours frontier --team-seeds --figures /tmp/figures

``--odometry none --no-localization`` maps from odometry without noise (wheels still slip where
the robot scrapes a wall); ``--no-wall-compass`` leaves the estimate's heading to the
localization (``ExplorerConfig.wall_compass``); ``--silent-range-mm 0`` maps no silent beams
(``ExplorerConfig.silent_range_mm``, 2 m by default), for the explorer and the avoid behaviour.

The explorer was tuned on room1 and room2 with seeds 100 and 101 and on office seeds 10-15
(docs/exploration.md says which seeds each part was tried on). PPO on the coverage reward is
``benchmarks/learn_explore.py``.
"""

from __future__ import annotations

import argparse
import json
import statistics
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from slam.explore import ExplorationRun, explore_world, plot_coverage, plot_map
from slam.explorer import ExplorerConfig
from slam.localization import LocalizationConfig

TARGETS = {"room1": (0.9, 10.0), "room2": (0.9, 10.0), "office": (0.8, 30.0)}
"""World -> (target coverage, robot minutes allowed)."""


@dataclass
class SavedCurve:
    """A run's coverage curve read back from ``--json``: robot times (s) and fractions."""

    times: np.ndarray
    coverage: np.ndarray


LABELS = {
    "frontier": "frontier exploration",
    "avoid": "avoid behaviour",
    "frontier, 2": "frontier, two robots",
}
"""The runs' keys in ``--json`` and their labels in the figures."""


def replot(files: list[Path], figures: Path) -> None:
    """Draw each world's coverage figure from the curves in ``--json`` files (merged)."""
    curves: dict[str, dict[str, list[SavedCurve]]] = {}
    for path in files:
        for world, report in json.loads(path.read_text(encoding="utf-8")).items():
            for key, label in LABELS.items():
                for saved in report.get(key, {}).get("coverage_curves", []):
                    curve = SavedCurve(np.array(saved["time_s"]), np.array(saved["coverage"]))
                    curves.setdefault(world, {}).setdefault(label, []).append(curve)
    figures.mkdir(parents=True, exist_ok=True)
    for world, groups in curves.items():
        target, _ = TARGETS.get(world, (0.9, 10.0))
        seeds = max(len(group) for group in groups.values())
        plot_coverage(
            groups,
            figures / f"exploration-{world}-coverage.png",
            f"{world}: coverage over robot time (median and range of {seeds} seeds)",
            target=target,
        )


def median_or_none(values: list[float | None]) -> float | None:
    """The median, counting a run that never reached the target as infinitely slow."""
    ordered = sorted(float("inf") if v is None else v for v in values)
    m = statistics.median(ordered)
    return None if m == float("inf") else m


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--worlds", nargs="+", default=["room1", "room2"])
    parser.add_argument("--seeds", nargs="+", type=int, default=[0, 1, 2])
    parser.add_argument("--team-seeds", nargs="*", type=int, default=None)
    parser.add_argument(
        "--behaviours",
        nargs="+",
        choices=("frontier", "avoid"),
        default=["frontier", "avoid"],
        help="the one-robot runs (frontier is needed for the two robots' speed-up)",
    )
    parser.add_argument(
        "--odometry",
        choices=("none", "default", "high"),
        default="default",
        help="the simulator's odometry noise",
    )
    parser.add_argument(
        "--no-localization",
        action="store_true",
        help="map from odometry alone (LocalizationConfig(enabled=False))",
    )
    parser.add_argument(
        "--no-wall-compass",
        dest="wall_compass",
        action="store_false",
        help="leave the estimate's heading to the localization (ExplorerConfig.wall_compass)",
    )
    parser.add_argument(
        "--silent-range-mm",
        type=float,
        default=ExplorerConfig().silent_range_mm,
        help="beams that heard no echo mark their cones empty this far (mm; "
        "ExplorerConfig.silent_range_mm; 0: not at all)",
    )
    parser.add_argument("--figures", type=Path, default=Path("docs/figures"))
    parser.add_argument("--json", type=Path, default=None, help="also write the figures here")
    parser.add_argument(
        "--replot",
        nargs="+",
        type=Path,
        default=None,
        help="only draw the coverage figures again from these --json files",
    )
    args = parser.parse_args()
    if args.replot is not None:
        replot(args.replot, args.figures)
        return
    args.figures.mkdir(parents=True, exist_ok=True)
    options = {
        "config": ExplorerConfig(
            wall_compass=args.wall_compass, silent_range_mm=args.silent_range_mm
        ),
        "odometry": args.odometry,
        "localization": LocalizationConfig(enabled=False) if args.no_localization else None,
    }
    report: dict[str, dict[str, object]] = {}
    for world in args.worlds:
        target, minutes = TARGETS.get(world, (0.9, 10.0))
        runs: dict[str, list[ExplorationRun]] = {"frontier": [], "avoid": [], "frontier, 2": []}
        for seed in args.seeds:
            for behaviour in args.behaviours:
                run = explore_world(
                    world, behaviour=behaviour, minutes=minutes, seed=seed, **options
                )
                runs[behaviour].append(run)
                error = run.pose_error()
                print(
                    f"{world} seed {seed} {behaviour:8s}: coverage {run.final_coverage:6.1%} "
                    f"after {run.times[-1] / 60:4.1f} min, {target:.0%} at "
                    f"{run.time_to(target)} s, free precision "
                    f"{run.truth.free_precision(run.grid):.2f}, pose error median "
                    f"{error['position_mm_median']:.0f} mm {error['heading_deg_median']:.1f} deg "
                    f"({run.seconds:.0f} s wall)",
                    flush=True,
                )
        for seed in args.seeds if args.team_seeds is None else args.team_seeds:
            run = explore_world(world, robots=2, minutes=minutes, seed=seed, **options)
            runs["frontier, 2"].append(run)
            print(
                f"{world} seed {seed} 2 robots: coverage {run.final_coverage:6.1%}, {target:.0%} "
                f"at {run.time_to(target)} s ({run.seconds:.0f} s wall)",
                flush=True,
            )
        figures: dict[str, object] = {"target": target, "minutes": minutes}
        for label, group in runs.items():
            if not group:
                continue
            figures[label] = {
                "median_coverage": statistics.median(r.final_coverage for r in group),
                "median_time_to_target_s": median_or_none([r.time_to(target) for r in group]),
                "median_free_precision": statistics.median(
                    r.truth.free_precision(r.grid) for r in group
                ),
                "pose_error": [r.pose_error() for r in group],
                "seeds": args.team_seeds
                if label == "frontier, 2" and args.team_seeds is not None
                else args.seeds,
                "coverage_curves": [
                    {"time_s": run.times.tolist(), "coverage": run.coverage.tolist()}
                    for run in group
                ],
            }
        one = figures.get("frontier", {}).get("median_time_to_target_s")  # type: ignore[union-attr]
        two = figures.get("frontier, 2", {}).get("median_time_to_target_s")  # type: ignore[union-attr]
        if one and two:
            figures["team_speed_up"] = one / two
            per_seed = [
                a.time_to(target) / b.time_to(target)
                for a, b in zip(runs["frontier"], runs["frontier, 2"], strict=False)
                if a.time_to(target) and b.time_to(target)
            ]
            figures["team_speed_up_per_seed"] = per_seed
        report[world] = figures
        print(json.dumps({world: figures}, indent=1), flush=True)
        plot_coverage(
            {LABELS[key]: group for key, group in runs.items() if group},
            args.figures / f"exploration-{world}-coverage.png",
            f"{world}: coverage over robot time (median and range of {len(args.seeds)} seeds)",
            target=target,
        )
        for behaviour in args.behaviours:
            plot_map(runs[behaviour][0], args.figures / f"exploration-{world}-{behaviour}-map.png")
        if runs["frontier, 2"]:
            plot_map(runs["frontier, 2"][0], args.figures / f"exploration-{world}-team-map.png")
    if args.json is not None:
        args.json.write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
