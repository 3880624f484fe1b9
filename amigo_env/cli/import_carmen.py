"""``amigo import-carmen``: a CARMEN laser log as a recording with pseudo-sonar."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from slam.carmen import IMPORT_ODOMETRY_NOISE, import_carmen

HELP = "convert a CARMEN laser log (FLASER scans) into a recording with pseudo-sonar"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", type=Path, help="CARMEN log (.gz or plain text) with FLASER scans")
    parser.add_argument("--out", type=Path, required=True, help="the recording to write (.jsonl)")
    parser.add_argument(
        "--odometry-noise",
        default=IMPORT_ODOMETRY_NOISE,
        help="odometry error preset: none, default, high or labmate-borenstein1996 "
        "(default: %(default)s, calibrated on a real robot)",
    )
    parser.add_argument("--seed", type=int, default=None, help="seed of the odometry error")
    parser.add_argument("--model", default="amigo-sh", help="robot model (default: %(default)s)")
    parser.add_argument("--max-scans", type=int, default=None, help="import only the first N scans")


def run(args: argparse.Namespace) -> int:
    try:
        out = import_carmen(
            args.log,
            args.out,
            model=args.model,
            odometry_noise=args.odometry_noise,
            seed=args.seed,
            max_scans=args.max_scans,
        )
    except (ValueError, OSError) as err:  # AmigoError's bad-input children are ValueErrors
        print(f"amigo import-carmen: error: {err}", file=sys.stderr)
        return 2
    from amigo_env.recording import read_log

    recording = read_log(out)
    print(
        f"wrote {out}: {len(recording)} sweeps over {recording.times[-1]:.0f} s "
        f"(sweep period {recording.sweep_period:.2f} s)"
    )
    return 0
