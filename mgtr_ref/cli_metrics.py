"""The evaluation commands of ``mgtr-ref`` (registered by ``mgtr_ref.cli``).

    mgtr-ref metrics INPUTS.npz [--json]      the official op, as a drop-in (oracle .npz layout)
    mgtr-ref evaluate --predictions P.npz --data FILE [FILE ...] [--json]
    mgtr-ref submit --predictions P.npz --account NAME --method NAME --out FILE.binproto

``metrics --json`` prints ``{metric: {"TYPE_VEHICLE_5": value, ...}}`` for minADE, minFDE,
MissRate, OverlapRate and mAP (the official op's outputs, in the layout of the golden
fixtures: -1 where a type has no objects), plus SoftmAP. ``evaluate --json`` prints the same
object with an ``"average"`` entry (metric -> mean over the type x horizon values of the types
that have objects). Without ``--json`` both print a table. ``evaluate`` scores the scenarios the
predictions name; scenarios of the data without predictions are listed on stderr.

Deviations from the paper: none (not part of the paper).
"""
from __future__ import annotations

import sys

from mgtr_ref.cli_checks import check_output_file, finite_json, refuse_overwriting_inputs
from mgtr_ref.metrics import METRICS, compute_motion_metrics, load_inputs


def _print_result(result, as_json: bool, averages: bool) -> None:
    if as_json:
        out = result.official_dict()
        if averages:
            out["average"] = {m: result.average(m) for m in METRICS}
        print(finite_json(out, indent=1))   # NaN / Infinity are not JSON: null
    else:
        print(result.table())


def _metrics(args) -> None:
    _print_result(compute_motion_metrics(load_inputs(args.inputs)), args.json, averages=False)


def _evaluate(args) -> None:
    from mgtr_ref.io import iter_scenarios, scenario_files
    from mgtr_ref.metrics.evaluate import evaluate_predictions
    from mgtr_ref.predictions import Predictions

    predictions = Predictions.load(args.predictions)
    wanted = set(predictions.scenario_id.tolist())
    scenarios, unscored = [], []
    for path in scenario_files(args.data):
        for scenario in iter_scenarios(path):
            (scenarios if scenario.scenario_id in wanted else unscored).append(scenario)
    if unscored:
        print(f"{len(unscored)} scenario(s) of the data have no predictions and are not scored: "
              + ", ".join(s.scenario_id for s in unscored[:5])
              + (" ..." if len(unscored) > 5 else ""), file=sys.stderr)
    if not scenarios:
        raise ValueError(f"{args.predictions}: none of its scenarios is in the data")
    _print_result(evaluate_predictions(scenarios, predictions), args.json, averages=True)


def _submit(args) -> None:
    from mgtr_ref.io.womd_submission import SubmissionInfo, write_submission
    from mgtr_ref.predictions import Predictions

    info = SubmissionInfo(account_name=args.account, unique_method_name=args.method,
                          authors=tuple(args.authors), affiliation=args.affiliation,
                          description=args.description, method_link=args.method_link,
                          uses_lidar_data=not args.no_lidar)
    check_output_file("--out", args.out)
    refuse_overwriting_inputs({"--out": args.out}, {"--predictions": args.predictions})
    predictions = Predictions.load(args.predictions)
    write_submission(args.out, predictions, info)
    print(f"wrote {args.out}: {len(predictions)} agent(s) in "
          f"{len(set(predictions.scenario_id.tolist()))} scenario(s)")


def add_commands(sub) -> None:
    """Register ``metrics``, ``evaluate`` and ``submit`` on an argparse subparsers object."""
    metrics = sub.add_parser("metrics", help="official WOMD motion metrics of op input arrays")
    metrics.add_argument("inputs", help=".npz with the op's input arrays (oracle layout)")
    metrics.add_argument("--json", action="store_true", help="print the oracle's JSON")
    metrics.set_defaults(run=_metrics)
    evaluate = sub.add_parser("evaluate", help="score a predictions .npz on WOMD scenarios")
    evaluate.add_argument("--predictions", required=True, help="predictions .npz")
    evaluate.add_argument("--data", required=True, nargs="+",
                          help="TFRecord files, directories or glob patterns")
    evaluate.add_argument("--json", action="store_true", help="print JSON instead of a table")
    evaluate.set_defaults(run=_evaluate)
    submit = sub.add_parser("submit", help="write a motion-challenge submission file")
    submit.add_argument("--predictions", required=True, help="predictions .npz")
    submit.add_argument("--out", required=True, help="file to write (serialized proto)")
    submit.add_argument("--account", required=True, help="account_name (your Waymo login)")
    submit.add_argument("--method", required=True, help="unique_method_name")
    submit.add_argument("--authors", nargs="*", default=[], help="author names")
    submit.add_argument("--affiliation", default="")
    submit.add_argument("--description", default="")
    submit.add_argument("--method-link", default="")
    submit.add_argument("--no-lidar", action="store_true", help="set uses_lidar_data = false")
    submit.set_defaults(run=_submit)
