"""``mgtr-ref`` commands for WOMD-LiDAR files (``mgtr_ref.io.lidar_files``).

    mgtr-ref merge-lidar --motion M... --lidar L... --out DIR [--allow-missing]
    mgtr-ref split-lidar --data FILE... --out DIR
    mgtr-ref lidar FILE [--scenario ID] [--frame F] --out POINTS.npz

``merge-lidar`` writes each motion file into ``DIR`` under its own name, every scenario with
the LiDAR record of the same id added (field 12, and our labels where the LiDAR record has
them). A motion scenario with no LiDAR record, or a LiDAR record with no motion scenario, is an
error naming them unless ``--allow-missing``. ``split-lidar`` is the inverse: ``DIR/motion``
and ``DIR/lidar``. ``lidar`` exports one frame's decoded points (array names in
``mgtr_ref.io.lidar_files.export_points``).

Deviations from the paper: none (not part of the paper).
"""
from __future__ import annotations

from pathlib import Path

from mgtr_ref.cli_checks import (check_output_file, check_output_folder, nonnegative_int,
                                 refuse_overwriting_inputs)
from mgtr_ref.io.lidar_files import export_points, merge_lidar_files, split_lidar_files
from mgtr_ref.io.womd import scenario_files
from mgtr_ref.io.womd_lidar import LaserName


def _refuse_input_folder(out: Path, inputs: list[Path], flag: str) -> None:
    """No file written into ``out`` (one per input, by name) may be one of the inputs."""
    refuse_overwriting_inputs({f"--out ({path.name})": out / path.name for path in inputs},
                              {flag: inputs})


def _merge(args) -> None:
    motion = scenario_files(args.motion, "--motion")
    lidar = scenario_files(args.lidar, "--lidar")
    out = Path(args.out)
    check_output_folder("--out", out)
    _refuse_input_folder(out, motion + lidar, "--motion/--lidar")
    report = merge_lidar_files(motion, lidar, out, allow_missing=args.allow_missing)
    print(f"merged LiDAR into {report.merged} scenario(s), {len(report.files)} file(s) in {out}")
    if report.without_lidar:
        print(f"  {len(report.without_lidar)} scenario(s) kept without LiDAR: "
              f"{', '.join(report.without_lidar[:5])}")
    if report.unused_lidar:
        print(f"  {len(report.unused_lidar)} LiDAR record(s) matched no motion scenario: "
              f"{', '.join(report.unused_lidar[:5])}")


def _split(args) -> None:
    files = scenario_files(args.data, "--data")
    out = Path(args.out)
    check_output_folder("--out", out)
    for sub in ("motion", "lidar"):
        _refuse_input_folder(out / sub, files, "--data")
    count = split_lidar_files(files, out)
    print(f"split {count} scenario(s) of {len(files)} file(s) into {out}/motion and {out}/lidar")


def _export(args) -> None:
    check_output_file("--out", args.out)
    refuse_overwriting_inputs({"--out": args.out}, {"FILE": args.file})
    arrays = export_points(args.file, args.out, args.scenario, args.frame)
    lasers = sorted({int(n) for n in arrays["laser"]})
    named = ", ".join(LaserName(n).name for n in lasers) or "no laser: a pose-only frame"
    print(f"wrote {len(arrays['x'])} points of scenario {arrays['scenario_id']}, frame "
          f"{int(arrays['frame'])} ({named}) to {args.out}")


def add_commands(sub) -> None:
    merge = sub.add_parser("merge-lidar", help="add WOMD-LiDAR records to motion scenarios")
    merge.add_argument("--motion", nargs="+", required=True, help="motion TFRecord files")
    merge.add_argument("--lidar", nargs="+", required=True, help="WOMD-LiDAR TFRecord files")
    merge.add_argument("--out", required=True, help="folder for the merged files")
    merge.add_argument("--allow-missing", action="store_true",
                       help="keep scenarios without LiDAR (and ignore unused LiDAR records)")
    merge.set_defaults(run=_merge)
    split = sub.add_parser("split-lidar", help="write scenes as motion and WOMD-LiDAR files")
    split.add_argument("--data", nargs="+", required=True, help="scenario TFRecord files")
    split.add_argument("--out", required=True, help="folder: OUT/motion and OUT/lidar")
    split.set_defaults(run=_split)
    lidar = sub.add_parser("lidar", help="export the decoded LiDAR points of one scenario")
    lidar.add_argument("file")
    lidar.add_argument("--scenario", help="scenario id (default: the first in the file)")
    lidar.add_argument("--frame", type=nonnegative_int,
                       help="frame (= step) to export (default: the current step's)")
    lidar.add_argument("--out", required=True, help=".npz file to write")
    lidar.set_defaults(run=_export)
