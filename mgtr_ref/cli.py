"""The ``mgtr-ref`` command line.

    mgtr-ref info FILE [--json]                      summarise every scenario of a TFRecord file
    mgtr-ref show FILE [--scenario ID] --out PNG     draw one scenario in bird's-eye view
    mgtr-ref metrics | evaluate | submit             evaluation (``mgtr_ref.cli_metrics``)
    mgtr-ref goals | describe | train | predict      the model (``mgtr_ref.cli_model``)
    mgtr-ref simulate --scenes N --seed S --out DIR  sample-town scenes (``mgtr_ref.town``)
    mgtr-ref lidar-pretrain --train D --val D --out F  the LiDAR extractor (``mgtr_ref.lidar_net``)
    mgtr-ref ablation --protocol quick --out DIR     Table III, resumable (``mgtr_ref.ablation``)
    mgtr-ref merge-lidar | split-lidar | lidar      WOMD-LiDAR files (``mgtr_ref.cli_lidar``)

``info --json`` prints a JSON list with one object per scenario, with exactly these keys (a
stable contract for scripts):

    scenario_id            str
    num_steps              int   time steps (91 in WOMD)
    current_time_index     int   (10 in WOMD)
    tracks_per_type        {"TYPE_VEHICLE": int, "TYPE_PEDESTRIAN": int, "TYPE_CYCLIST": int,
                            "TYPE_OTHER": int, "TYPE_UNSET": int}
    sdc_track_index        int
    tracks_to_predict      [{"track_index": int, "object_type": "TYPE_...",
                             "difficulty": "NONE" | "LEVEL_1" | "LEVEL_2"}, ...]
    map_features_per_type  {"lane", "road_line", "road_edge", "stop_sign", "crosswalk",
                            "speed_bump", "driveway"} -> int
    num_dynamic_map_states int   number of dynamic map states (steps with signal data)
    has_lidar              bool  a LiDAR sweep (ours) or WOMD-LiDAR range images are present
    lidar_frames           int   WOMD-LiDAR frames (field 12; one per step up to the current
                                 one in WOMD-LiDAR, 11)
    lidar_lasers_per_frame [[str]] laser names of each frame ("TOP", "FRONT", "SIDE_LEFT",
                                 "SIDE_RIGHT", "REAR"; frames may hold none)
    lidar_points           int   points of the sweep the model reads (0 without LiDAR)

Errors (a missing file, a corrupt record) print one line naming the file, the record and its
byte offset, and exit with status 2; nothing is printed on stdout then. Every command refuses,
before it works, counts that are not positive, unknown devices, and an output that is the same
file as one of its inputs (``mgtr_ref.cli_checks``). ``info
--skip-corrupt`` summarises the good records instead and lists the skipped ones on stderr.

Deviations from the paper: none (not part of the paper).
"""
from __future__ import annotations

import argparse
import errno
import json
import os
import sys
import warnings
from collections import Counter

from mgtr_ref.ablation.cli import add_command as add_ablation_command
from mgtr_ref.cli_checks import check_output_file, refuse_overwriting_inputs
from mgtr_ref.cli_lidar import add_commands as add_lidar_commands
from mgtr_ref.cli_metrics import add_commands
from mgtr_ref.cli_model import add_commands as add_model_commands
from mgtr_ref.lidar_net.cli import add_command as add_pretrain_command
from mgtr_ref.town.simulate import add_command as add_simulate_command
from mgtr_ref.io import RecordError, SkipReport, iter_scenarios, read_scenario, scenario_files
from mgtr_ref.io.womd_lidar import lasers_per_frame
from mgtr_ref.scenario import MAP_FEATURE_KINDS, Difficulty, ObjectType, Scenario

# Errors of the machine rather than of the program: said in one line, like a bad flag.
FULL_OR_READ_ONLY = {errno.ENOSPC, errno.EFBIG, errno.EROFS, errno.EDQUOT}


def _type_name(value: int) -> str:
    """'TYPE_VEHICLE' etc., as WOMD spells object types (the number if it is unknown)."""
    known = value in ObjectType._value2member_map_
    return f"TYPE_{ObjectType(value).name}" if known else str(value)


def _difficulty_name(value: int) -> str:
    known = value in Difficulty._value2member_map_
    return Difficulty(value).name if known else str(value)


def scenario_summary(scenario: Scenario) -> dict:
    """The ``info --json`` object of one scenario (keys documented in the module docstring)."""
    types = Counter(int(t) for t in scenario.tracks.object_types)
    kinds = Counter(MAP_FEATURE_KINDS[type(f)] for f in scenario.map_features)
    lasers = lasers_per_frame(scenario)
    return {
        "scenario_id": scenario.scenario_id,
        "num_steps": int(scenario.tracks.valid.shape[1]),
        "current_time_index": int(scenario.current_time_index),
        "tracks_per_type": {_type_name(t): types.get(t.value, 0) for t in
                            (ObjectType.VEHICLE, ObjectType.PEDESTRIAN, ObjectType.CYCLIST,
                             ObjectType.OTHER, ObjectType.UNSET)},
        "sdc_track_index": int(scenario.sdc_track_index),
        "tracks_to_predict": [
            {"track_index": int(r.track_index),
             "object_type": _type_name(int(scenario.tracks.object_types[r.track_index])),
             "difficulty": _difficulty_name(r.difficulty)}
            for r in scenario.tracks_to_predict],
        "map_features_per_type": {k: kinds.get(k, 0) for k in MAP_FEATURE_KINDS.values()},
        "num_dynamic_map_states": int(scenario.signals.num_steps),
        "has_lidar": bool(scenario.has_lidar),
        "lidar_frames": len(lasers),
        "lidar_lasers_per_frame": lasers,
        "lidar_points": 0 if scenario.lidar is None else len(scenario.lidar.points),
    }


def _print_summary(s: dict) -> None:
    tracks = ", ".join(f"{v} {k[5:].lower()}" for k, v in s["tracks_per_type"].items() if v)
    features = ", ".join(f"{v} {k}" for k, v in s["map_features_per_type"].items() if v)
    predict = ", ".join(f"{p['track_index']} ({p['object_type'][5:].lower()}, "
                        f"{p['difficulty'].lower()})" for p in s["tracks_to_predict"])
    lidar = "no"
    if s["has_lidar"]:
        named = sorted({n for names in s["lidar_lasers_per_frame"] for n in names})
        lidar = f"{s['lidar_points']} points"
        if s["lidar_frames"]:
            lidar += f", {s['lidar_frames']} WOMD-LiDAR frame(s)" + (
                f" ({', '.join(named)})" if named else "")
    print(f"scenario {s['scenario_id']}: {s['num_steps']} steps, current index "
          f"{s['current_time_index']}, LiDAR {lidar}")
    print(f"  tracks: {tracks}; sdc index {s['sdc_track_index']}")
    print(f"  to predict: {predict or 'none'}")
    print(f"  map features: {features or 'none'}; dynamic map states: "
          f"{s['num_dynamic_map_states']}")


def _info(args) -> None:
    files = scenario_files(args.file, "FILE")
    report = SkipReport() if args.skip_corrupt else None
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the skip report is printed below instead
        summaries = [scenario_summary(s) for f in files
                     for s in iter_scenarios(f, report=report)]
    if args.json:
        print(json.dumps(summaries, indent=2))
    else:
        for summary in summaries:
            _print_summary(summary)
        where = files[0] if len(files) == 1 else f"{len(files)} files"
        print(f"{len(summaries)} scenario(s) in {where}")
    if report is not None and report.skipped:
        print(f"skipped {report.num_skipped} corrupt record(s):", file=sys.stderr)
        for error in report.skipped:
            print(f"  {error}", file=sys.stderr)


def _find_scenario(files, scenario_id: str | None) -> Scenario:
    """The scenario with ``scenario_id`` in any of ``files``, or the first of the first."""
    if scenario_id is None:
        return read_scenario(files[0])
    for path in files:
        for scenario in iter_scenarios(path):
            if scenario.scenario_id == scenario_id:
                return scenario
    raise KeyError(f"no scenario with id {scenario_id!r} in {', '.join(map(str, files))}")


def _show(args) -> None:
    from mgtr_ref.viz import save_scenario_png

    check_output_file("--out", args.out)
    files = scenario_files([args.file], "FILE")
    refuse_overwriting_inputs({"--out": args.out}, {"FILE": files})
    scenario = _find_scenario(files, args.scenario)
    if args.step is not None and not 0 <= args.step < scenario.num_steps:
        raise ValueError(f"--step {args.step}: scenario {scenario.scenario_id} has steps 0 to "
                         f"{scenario.num_steps - 1}")
    save_scenario_png(scenario, args.out, lidar=not args.no_lidar, time_index=args.step)
    print(f"wrote {args.out} (scenario {scenario.scenario_id})")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mgtr-ref", description="MGTR reference implementation")
    sub = parser.add_subparsers(dest="command", required=True)
    info = sub.add_parser("info", help="summarise the scenarios of WOMD TFRecord files")
    info.add_argument("file", nargs="+", help="TFRecord files, directories (their shards) or "
                      "glob patterns, as --data takes them")
    info.add_argument("--json", action="store_true", help="print a JSON list, one object each")
    info.add_argument("--skip-corrupt", action="store_true",
                      help="skip corrupt records (listed on stderr) instead of stopping")
    info.set_defaults(run=_info)
    show = sub.add_parser("show", help="draw a scenario in bird's-eye view as a PNG")
    show.add_argument("file", help="a TFRecord file, directory or glob pattern, as --data "
                      "takes them")
    show.add_argument("--scenario", help="scenario id (default: the first in the file)")
    show.add_argument("--out", required=True, help="PNG file to write")
    show.add_argument("--step", type=int, help="time step to draw (default: the current one)")
    show.add_argument("--no-lidar", action="store_true", help="leave the LiDAR points out")
    show.set_defaults(run=_show)
    add_commands(sub)
    add_model_commands(sub)
    add_simulate_command(sub)
    add_pretrain_command(sub)
    add_ablation_command(sub)
    add_lidar_commands(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run one command: 0 on success; 2 with one line on stderr for a user's mistake (a bad
    file, flag or value); 130 when interrupted (Ctrl-C). A bug keeps its traceback."""
    args = build_parser().parse_args(argv)
    standard = warnings.formatwarning
    warnings.formatwarning = (  # one line per warning, named by the command
        lambda message, *_args, **_kw: f"mgtr-ref {args.command}: warning: {message}\n")
    try:
        return _run(args)
    finally:
        warnings.formatwarning = standard


def _run(args) -> int:
    try:
        args.run(args)
    except (RecordError, FileNotFoundError, KeyError, ValueError) as error:
        message = error.args[0] if isinstance(error, KeyError) else str(error)
        print(f"mgtr-ref {args.command}: error: {message}", file=sys.stderr)
        return 2
    except (PermissionError, IsADirectoryError, NotADirectoryError) as error:
        print(f"mgtr-ref {args.command}: error: {error.filename}: {error.strerror}",
              file=sys.stderr)
        return 2
    except FileExistsError as error:    # a folder output named a file that exists
        print(f"mgtr-ref {args.command}: error: {error.filename}: exists and is not a folder",
              file=sys.stderr)
        return 2
    except BrokenPipeError:  # the reader went away (| head): stop quietly
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0
    except OSError as error:
        if error.errno not in FULL_OR_READ_ONLY:
            raise
        print(f"mgtr-ref {args.command}: error: {error.filename or 'writing'}: "
              f"{error.strerror}", file=sys.stderr)
        if error.filename is None:      # most likely the standard output: nothing more to it
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        return 2
    except KeyboardInterrupt:
        print(f"mgtr-ref {args.command}: interrupted", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
