"""``amigo slam``: map a recording offline (the thesis's part 2) and write the map and its metrics.

Writes ``DIR/map.png`` (the map, black occupied, white free, grey unknown, with axes in metres,
the estimated and odometry paths and the true one where known), ``DIR/map.pgm`` and
``DIR/map.yaml`` (a ROS ``map_server`` map), and ``DIR/metrics.json`` (see
``slam.mapping.map_log``; with the parameters used).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from amigo_env.recording import Log
    from slam.localization import LocalizationConfig
    from slam.particle_filter import ParticleFilterConfig
    from slam.pose_graph import PoseGraphConfig
    from slam.sensor_model import SonarModel
from slam.offline import (
    DEFAULT_METHOD,
    METHODS,
    default_rectilinear,
    long_range_options,
    method_config,
    plot_map,
    progress_bar,
    rectilinear_for,
    world_walls,
    write_ros_map,
)

HELP = "build a map from a recording (with or without continuous localization) and score it"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", type=Path, help="the recording (amigo-log JSON Lines)")
    parser.add_argument("--out", type=Path, required=True, help="directory to write into")
    parser.add_argument(
        "--method",
        choices=METHODS,
        default=DEFAULT_METHOD,
        help="ours: continuous localization with this project's changes; thesis: the thesis's "
        "(Appendix C); rbpf: a Rao-Blackwellized particle filter over multiscans; "
        "graph: pose-graph SLAM with loop closure (default: %(default)s)",
    )
    parser.add_argument(
        "--no-localization", action="store_true", help="map with odometry alone (figure 5.4)"
    )
    parser.add_argument(
        "--particles", type=int, default=None, help="rbpf: the number of particles (16)"
    )
    parser.add_argument("--seed", type=int, default=None, help="rbpf: seed of its draws (0)")
    parser.add_argument(
        "--sonar-range-mm",
        type=float,
        default=None,
        help="use sonar readings shorter than this (mm; 1000, the thesis's cut-off); longer "
        "ones carry only the angular part of the sensor model's certainty",
    )
    parser.add_argument(
        "--search-cells", type=int, default=None, help="pose generator range, +- cells (1)"
    )
    parser.add_argument(
        "--search-deg", type=float, default=None, help="pose generator range, +- degrees (3)"
    )
    parser.add_argument(
        "--maturity",
        type=int,
        default=None,
        help="in-range readings per short-term map (180; the thesis used 45)",
    )
    parser.add_argument("--cell-mm", type=float, default=35.0, help="grid cell size in mm (35)")
    parser.add_argument(
        "--fixed-search",
        action="store_true",
        help="never widen the search with the distance travelled (the thesis's pose generator)",
    )
    parser.add_argument(
        "--odometry-model",
        default="auto",
        help="the odometry error model that bounds every correction: a simulated preset "
        "(none, default, high, labmate-borenstein1996), auto (the preset the log names) or "
        "unknown (no bound)",
    )
    parser.add_argument(
        "--rectilinear",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="correct the odometry's heading from the walls the sonars trace, taking the walls "
        "to meet at right angles (slam.rectilinear), before the method maps (default: on for "
        "--method ours with localization, off otherwise); not with --method thesis",
    )
    parser.add_argument(
        "--sparse-wall-range-mm",
        type=float,
        default=None,
        help="with the rectilinear prior: where the sonars trace fewer than 0.03 walls per "
        "metre within the sensor model's range, trace them within this range instead (mm, "
        "3000; 0: never)",
    )
    parser.add_argument(
        "--no-progress", action="store_true", help="no progress bar on standard error"
    )


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if hasattr(value, "item"):  # numpy scalars
        return value.item()
    return value


def run(args: argparse.Namespace) -> int:

    from amigo_env.recording import read_log
    from slam.mapping import map_log

    try:
        log = read_log(args.log)
        if not len(log):
            raise ValueError(f"{args.log}: the recording holds no sweeps to map")
        config, sensor = _parameters(args, log)
        wanted = args.rectilinear
        if wanted is None:
            wanted = default_rectilinear(args.method) and not args.no_localization
        rectilinear = rectilinear_for(config) if wanted else None
        sparse = args.sparse_wall_range_mm
        if sparse is not None:
            if rectilinear is None:
                raise ValueError("--sparse-wall-range-mm applies only with the rectilinear prior")
            if not (math.isfinite(sparse) and sparse >= 0):
                raise ValueError(f"--sparse-wall-range-mm must be >= 0 mm, got {sparse!r}")
            rectilinear = dataclasses.replace(rectilinear, sparse_range_mm=sparse or None)
        args.out.mkdir(parents=True, exist_ok=True)
        show = not args.no_progress and len(log) >= 2000
        with progress_bar(len(log)) if show else contextlib.nullcontext() as bar:
            result = map_log(
                log,
                config=config,
                sensor=sensor,
                progress=None if bar is None else lambda n: bar.update(n - bar.n),
                truth_map=world_walls(log),
                source=str(args.log),
                rectilinear=rectilinear,
            )
        method = "odometry only" if args.no_localization else f"method {args.method}"
        if rectilinear is not None:
            method += ", rectilinear"
        plot_map(result, args.out / "map.png", f"{args.log.name}: {len(log)} sweeps, {method}")
        write_ros_map(result.grid, args.out)
        metrics = _jsonable(result.metrics) | {
            "log": str(args.log),
            "method": "odometry only" if args.no_localization else args.method,
            "localization": dataclasses.asdict(config),
            "rectilinear": None if rectilinear is None else dataclasses.asdict(rectilinear),
            "sensor_model": {
                "cell_mm": sensor.cell_mm,
                "model_range_mm": sensor.model_range_mm,
                "half_angle_deg": sensor.half_angle_deg,
                "tolerance_mm": sensor.tolerance_mm,
                "max_occupied": sensor.max_occupied,
                "in_range_mm": sensor.in_range_mm,
            },
        }
        text = json.dumps(metrics, indent=2) + "\n"
        (args.out / "metrics.json").write_text(text, encoding="utf-8")
    except (OSError, ValueError) as err:  # MapTooLargeError is a ValueError
        print(f"amigo slam: error: {err}", file=sys.stderr)
        return 2
    summary = f"{len(log)} sweeps mapped in {result.seconds:.2f} s"
    if "ate_rmse_mm" in metrics:
        summary += (
            f"; ATE {metrics['ate_rmse_mm']:.0f} mm "
            f"(odometry {metrics['odometry_ate_rmse_mm']:.0f} mm)"
        )
    if "map_score" in metrics:
        summary += f"; map score {metrics['map_score']:.3f}"
    print(f"{summary}; wrote {args.out}/map.png, map.pgm, map.yaml, metrics.json")
    return 0


def _parameters(
    args: argparse.Namespace, log: Log
) -> tuple[LocalizationConfig | ParticleFilterConfig | PoseGraphConfig, SonarModel]:
    """The mapping and sensor model parameters the command line asks for.

    Raises:
        ValueError: an option of another method than the one chosen, or a bad value.
    """
    from slam.localization import LocalizationConfig
    from slam.particle_filter import ParticleFilterConfig
    from slam.sensor_model import SonarModel

    config, sensor_options = method_config(
        "ours" if args.no_localization else args.method, log, args.odometry_model
    )
    search = {
        "--search-cells": args.search_cells,
        "--search-deg": args.search_deg,
        "--maturity": args.maturity,
        "--fixed-search": args.fixed_search or None,
    }
    particle = {"--particles": args.particles, "--seed": args.seed}
    if isinstance(config, LocalizationConfig):
        others = particle
    elif isinstance(config, ParticleFilterConfig):
        others = search
    else:
        others = search | particle
    if args.method == "thesis" and not args.no_localization:
        # The thesis's method stays as the thesis has it, the reference the others compare with.
        others = others | {"--rectilinear": args.rectilinear or None}
    given = [option for option, value in others.items() if value is not None]
    if given:
        raise ValueError(f"{', '.join(given)} does not apply to --method {args.method}")
    if isinstance(config, LocalizationConfig):
        overrides: dict[str, Any] = {"enabled": not args.no_localization}
        if args.search_cells is not None:
            overrides["search_cells"] = args.search_cells
            overrides["max_search_cells"] = max(args.search_cells, config.max_search_cells)
        if args.search_deg is not None:
            overrides["search_deg"] = args.search_deg
            overrides["max_search_deg"] = max(args.search_deg, config.max_search_deg)
        if args.maturity is not None:
            overrides["maturity"] = args.maturity
        if args.fixed_search:
            overrides["grow_every_mm"] = None
        config = dataclasses.replace(config, **overrides)
    elif isinstance(config, ParticleFilterConfig):
        if args.particles is not None:
            config = dataclasses.replace(config, particles=args.particles)
        if args.seed is not None:
            config = dataclasses.replace(config, seed=args.seed)
    if args.sonar_range_mm is not None:
        sensor_options |= long_range_options(args.sonar_range_mm)
    return config, SonarModel(log.sonar_poses, cell_mm=args.cell_mm, **sensor_options)
