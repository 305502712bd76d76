"""The model commands of ``mgtr-ref`` (registered by ``mgtr_ref.cli``).

    mgtr-ref goals --data FILE [FILE ...] --k 64 --out goals.npz     K-means intention goals
    mgtr-ref describe --preset paper|laptop|small|tiny [--ablation ROW] [--json]
    mgtr-ref train --preset tiny --data FILE|DIR|GLOB ... --out RUN_DIR [--epochs N]
                   [--batch-size N] [--scenes N] [--seed S] [--device cuda]
                   [--val FILE|DIR|GLOB ... [--val-scenes N]] [--resume | --overwrite]
                   [--checkpoint-every N] [--cache DIR] [--workers N] [--sample-memory MIB]
    mgtr-ref predict --checkpoint RUN_DIR/best.pt|pretrained --data FILE --out P.npz [--png DIR]
    mgtr-ref demo --data data_samples/town --out DIR   the pretrained model vs constant velocity
    mgtr-ref preprocess --preset P [--ablation ROW ...|all] --data ... --cache DIR [--workers N]
    mgtr-ref plot-run RUN_DIR --out curves.png               loss and validation curves

``train`` writes into RUN_DIR: ``last.pt`` (after every epoch, and every ``--checkpoint-every``
steps: what ``--resume`` continues from), ``best.pt`` (the epoch of the highest average mAP on
``--val``), ``metrics.jsonl`` (one JSON line per epoch and per intermediate checkpoint: epochs
and steps done, learning rate, mean loss terms, samples/s, and the validation metrics) and
``tensorboard/`` (the same numbers as TensorBoard event files: ``tensorboard --logdir
RUN_DIR``) and ``cache/`` (the content-keyed sample cache, unless ``--cache`` names a shared
one). It refuses
a RUN_DIR that already holds a run unless ``--resume`` (continue it) or ``--overwrite``
(start again; the cache is kept, as its entries are keyed by content).

``describe --json`` prints ``{"config": {...every field...}, "parameters": {module: count},
"total_parameters": int}``. ``predict`` writes the ``Predictions`` file of
``mgtr_ref.predictions`` (arrays ``scenario_id`` (P,), ``track_id`` (P,) WOMD track ids,
``track_index`` (P,) indices into the scenario's tracks, ``trajectory`` (P, 6, 80, 2) in the
world frame, ``score`` (P, 6) probabilities summing to 1), and with ``--png`` one picture per
scenario.

Under ``torchrun --nproc_per_node=N -m mgtr_ref.cli train ...`` the N processes train one run
together (``mgtr_ref.distributed``): ``--batch-size`` is then the batch of a step over all N.

Deviations from the paper: none (not part of the paper).
"""
from __future__ import annotations

import json
import os
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

from mgtr_ref.cli_checks import (check_device, check_output_file, check_output_folder,
                                 nonnegative_int, positive_int, refuse_overwriting_inputs)

DATA_HELP = "TFRecord files, directories (their shards) or glob patterns"
PRECISIONS = ("auto", "fp32", "bf16")  # mgtr_ref.runtime.PRECISIONS (torch is imported lazily)


def _data_files(data: list[str], flag: str = "--data") -> list:
    """--data as files (files, directories, glob patterns), said on stderr before the work."""
    from mgtr_ref.io import scenario_files

    files = scenario_files(data)
    print(f"{flag}: {len(files)} TFRecord file(s)", file=sys.stderr)
    return files


def _config(args, row: str | None = None):
    """The ``--preset`` config, with ``--batch-size``, ``--seed``, ``--decay-start-epoch``
    and the Table III row (``row``, else ``--ablation``) applied."""
    from mgtr_ref.model.mgtr import PRESETS, ablation

    config = PRESETS[args.preset]()
    if getattr(args, "batch_size", None):
        config = replace(config, train=replace(config.train, batch_size=args.batch_size))
    if getattr(args, "seed", None) is not None:
        config = replace(config, train=replace(config.train, seed=args.seed))
    if getattr(args, "decay_start_epoch", None) is not None:
        config = replace(config, train=replace(config.train,
                                               decay_start_epoch=args.decay_start_epoch))
    row = row or getattr(args, "ablation", None)
    return ablation(config, row) if row else config


def _goals(args) -> None:
    from mgtr_ref.model.intention_goals import compute_goals, endpoints_by_type, save_goals
    from mgtr_ref.training import read_all

    check_output_file("--out", args.out)
    args.data = _data_files(args.data)
    refuse_overwriting_inputs({"--out": args.out}, {"--data": args.data})
    goals = compute_goals(endpoints_by_type(read_all(args.data)), args.k, args.seed)
    written = save_goals(args.out, goals)
    print(f"wrote {written}: {goals.shape[1]} goals for vehicle, pedestrian, cyclist")


def parameter_counts(model) -> dict[str, int]:
    """Parameters per top-level part of the encoder and decoder."""
    counts = {}
    for part in ("encoder", "decoder"):
        for name, module in getattr(model, part).named_children():
            counts[f"{part}.{name}"] = sum(p.numel() for p in module.parameters())
    return counts


def _describe(args) -> None:
    from mgtr_ref.model.mgtr import MGTR

    config = _config(args)
    model = MGTR(config, np.zeros((3, config.decoder.num_goals, 2), np.float32))
    counts = parameter_counts(model)
    total = sum(p.numel() for p in model.parameters())
    if args.json:
        print(json.dumps({"config": config.to_dict(), "parameters": counts,
                          "total_parameters": total}, indent=1))
        return
    for part, values in config.to_dict().items():
        print(f"[{part}]")
        for key, value in values.items():
            print(f"  {key} = {value}")
    print("[parameters]")
    for name, count in counts.items():
        print(f"  {name:<28}{count:>12,d}")
    print(f"  {'total':<28}{total:>12,d}")


def _train(args) -> None:
    from mgtr_ref.model.intention_goals import load_goals
    from mgtr_ref.training import RUN_FILES, train

    from mgtr_ref.runtime import configure_threads

    check_device(args.device)
    out = Path(args.out)
    check_output_folder("--out", out)
    check_output_folder("--cache", args.cache)
    held = (sorted(p.name for p in out.iterdir()                      # hidden: the lock, parts
                   if p.name != "cache" and not p.name.startswith(".")) if out.is_dir() else [])
    if held and not (args.resume or args.overwrite):
        raise ValueError(f"--out {out} already holds {', '.join(held[:5])}: give --resume "
                         f"to continue that run or --overwrite to start it again")
    args.data = _data_files(args.data)
    args.val = _data_files(args.val, "--val") if args.val else None
    args.test = _data_files(args.test, "--test") if args.test else None
    for name in RUN_FILES:
        refuse_overwriting_inputs({"--out": out / name},
                                  {"--data": args.data, "--val": args.val,
                                   "--test": args.test, "--goals": args.goals})
    configure_threads(args.threads)
    goals = load_goals(args.goals) if args.goals else None
    wanted = _config(args).decoder.num_goals
    if goals is not None and goals.shape[1] != wanted:
        raise ValueError(f"--goals {args.goals}: {goals.shape[1]} goals per type, the "
                         f"--preset {args.preset} model needs K = {wanted}")
    if args.resume:     # checked before any preprocessing: a run of this configuration
        from mgtr_ref.training.checkpoints import resume_state

        resume_state(out / "last.pt", "cpu", _config(args))
    model = train(_config(args), args.data, out, goals=goals, device=args.device,
                  epochs=args.epochs, precision=args.precision, val_files=args.val,
                  val_scenes=args.val_scenes, resume=args.resume,
                  checkpoint_every=args.checkpoint_every, cache_dir=args.cache,
                  workers=args.workers, scenes=args.scenes, test_files=args.test,
                  test_scenes=args.test_scenes,
                  sample_memory=None if args.sample_memory is None
                  else args.sample_memory << 20)
    last = model.history[-1]
    best = f"; best.pt: val mAP {max(h['val_mAP'] for h in model.history):.4f}" \
        if "val_mAP" in last else ""
    if os.environ.get("RANK", "0") == "0":   # under torchrun: the writing process only
        print(f"trained {last['epoch']} epoch(s): loss {last['loss']:.2f}, "
              f"{last['samples_per_s']:.1f} samples/s; wrote {out / 'last.pt'}{best}")


def _predict(args) -> None:
    from mgtr_ref.training import load_checkpoint, predict_scenarios, read_all

    from mgtr_ref.runtime import configure_threads

    from mgtr_ref.model.pretrained import checkpoint_path

    check_device(args.device)
    args.data = _data_files(args.data)
    inputs = {"--data": args.data, "--checkpoint": checkpoint_path(args.checkpoint)}
    check_output_file("--out", args.out)
    refuse_overwriting_inputs({"--out": args.out}, inputs)
    configure_threads()
    model = load_checkpoint(args.checkpoint, args.device)
    info = model.checkpoint_info
    if not info["finished"]:
        print(f"mgtr-ref predict: warning: {args.checkpoint} is from an unfinished run "
              f"(epoch {info['epoch']} of {info['epochs']})", file=sys.stderr)
    scenarios = read_all(args.data)
    pictures = []
    if args.png:
        from mgtr_ref.viz import picture_paths

        if Path(args.png).exists() and not Path(args.png).is_dir():
            raise ValueError(f"--png {args.png}: exists and is not a folder")
        pictures = picture_paths(args.png, scenarios)
    for picture in pictures:  # every picture, before any work
        refuse_overwriting_inputs({"--png": picture}, inputs)
    predictions = predict_scenarios(model, scenarios, precision=args.precision)
    predictions.save(args.out)
    print(f"wrote {args.out}: {len(predictions)} agent(s) in {len(scenarios)} scenario(s)")
    if args.png:
        from mgtr_ref.demo import predictions_by_track
        from mgtr_ref.viz import save_scenario_png

        Path(args.png).mkdir(parents=True, exist_ok=True)
        for scenario, picture in zip(scenarios, pictures, strict=True):  # one picture each
            save_scenario_png(scenario, picture,
                              predictions=predictions_by_track(scenario, predictions))
        print(f"wrote {len(scenarios)} picture(s) to {args.png}")


def _demo(args) -> None:
    import time

    from mgtr_ref.demo import comparison_table, demo
    from mgtr_ref.model.pretrained import checkpoint_path
    from mgtr_ref.runtime import configure_threads
    from mgtr_ref.training import load_checkpoint, read_all

    tic = time.perf_counter()
    args.data = _data_files(args.data)
    refuse_overwriting_inputs({"--out": Path(args.out) / "predictions.npz"},
                              {"--data": args.data,
                               "--checkpoint": checkpoint_path(args.checkpoint)})
    configure_threads()
    model = load_checkpoint(args.checkpoint)
    scenarios = read_all(args.data)
    results = demo(model, scenarios, args.out, args.pictures)
    agents = sum(len(s.tracks_to_predict) for s in scenarios)
    print(f"{len(scenarios)} scene(s), {agents} agent(s) to predict, official WOMD metrics "
          f"(averages over types and 3/5/8 s):")
    print(comparison_table(results))
    print(f"wrote {min(args.pictures, len(scenarios))} picture(s) and predictions.npz to "
          f"{args.out} in {time.perf_counter() - tic:.0f} s")


def _preprocess(args) -> None:
    import time

    from mgtr_ref.inputs.sample_cache import SampleCache
    from mgtr_ref.model.mgtr import ABLATION_ROWS
    from mgtr_ref.training import prepare

    check_output_folder("--cache", args.cache)
    args.data = _data_files(args.data)
    rows = ABLATION_ROWS if "all" in (args.ablation or []) else (args.ablation or [None])
    rows_of = {}                                   # rows with equal inputs share one cache
    for row in rows:
        rows_of.setdefault(_config(args, row).inputs, []).append(row or args.preset)
    caches = {SampleCache(args.cache, inputs): names for inputs, names in rows_of.items()}
    first, *others = caches
    tic = time.perf_counter()
    entries, _, _ = prepare(args.data, first, progress=True, also=others,
                            desc=f"{len(caches)} input config(s)", workers=args.workers)
    print(f"{len(entries)} scene(s), {sum(n for _, n in entries)} sample(s) per input config, "
          f"in {time.perf_counter() - tic:.0f} s")
    for cache, names in caches.items():
        size = sum(f.stat().st_size for f in cache.directory.iterdir() if f.is_file())
        print(f"{', '.join(names)}: {cache.directory} holds {size / 1e6:.1f} MB")


def _plot_run(args) -> None:
    from mgtr_ref.run_log import plot_run, read_metrics

    check_output_file("--out", args.out)
    refuse_overwriting_inputs({"--out": args.out},
                              {"RUN_DIR": [Path(args.run_dir) / "metrics.jsonl"]})
    records = read_metrics(args.run_dir)
    plot_run(records, args.out, title=str(args.run_dir))
    last = records[-1]
    print(f"wrote {args.out}: {len(records)} record(s), epoch {last['epoch']}, "
          f"step {last['step']}")


def add_commands(sub) -> None:
    """Register ``goals``, ``describe``, ``train``, ``predict``, ``demo``, ``preprocess``
    and ``plot-run``."""
    from mgtr_ref.model.mgtr import ABLATION_ROWS, PRESETS

    goals = sub.add_parser("goals", help="K-means intention goals from a training split")
    goals.add_argument("--data", required=True, nargs="+", help=DATA_HELP)
    goals.add_argument("--k", type=positive_int, default=64,
                       help="goals per agent type (paper: 64)")
    goals.add_argument("--seed", type=nonnegative_int, default=0)
    goals.add_argument("--out", required=True, help=".npz file to write")
    goals.set_defaults(run=_goals)
    for name, run, text in (("describe", _describe, "print a preset's config and parameters"),
                            ("train", _train, "train MGTR on scenario files")):
        p = sub.add_parser(name, help=text)
        p.add_argument("--preset", choices=sorted(PRESETS), default="tiny")
        p.add_argument("--ablation", choices=ABLATION_ROWS, help="a row of Table III")
        p.set_defaults(run=run)
        if name == "describe":
            p.add_argument("--json", action="store_true")
        else:
            p.add_argument("--data", required=True, nargs="+", help=DATA_HELP)
            p.add_argument("--out", required=True, help="run directory")
            p.add_argument("--epochs", type=positive_int, help="override the preset's epochs")
            p.add_argument("--decay-start-epoch", type=nonnegative_int, metavar="N",
                           help="override the epoch the learning rate starts halving (the "
                           "preset's is for its own epochs: small halves from 4 of 8)")
            p.add_argument("--batch-size", type=positive_int, metavar="N",
                           help="override the preset's batch: agent samples per step, over "
                           "all processes under torchrun")
            p.add_argument("--scenes", type=positive_int, metavar="N",
                           help="train on the first N scenes of --data only")
            p.add_argument("--seed", type=nonnegative_int,
                           help="override the preset's seed (weights, dropout, batch order)")
            p.add_argument("--goals", help="goals .npz (default: K-means on --data)")
            p.add_argument("--device", default="cpu", help="cpu or cuda")
            p.add_argument("--precision", choices=PRECISIONS, default="auto",
                           help="bf16 autocast where native (auto), or force fp32 / bf16")
            p.add_argument("--val", nargs="+", help="validation scenarios, scored with the "
                           "official metrics after every epoch (" + DATA_HELP + ")")
            p.add_argument("--val-scenes", type=positive_int,
                           help="score the first N validation scenes only")
            run_dir = p.add_mutually_exclusive_group()
            run_dir.add_argument("--resume", action="store_true",
                                 help="continue the run in --out from its last.pt")
            run_dir.add_argument("--overwrite", action="store_true",
                                 help="start the run in --out again (keeps its cache)")
            p.add_argument("--checkpoint-every", type=positive_int, metavar="N",
                           help="also write last.pt every N steps")
            p.add_argument("--cache", help="sample cache directory (default RUN_DIR/cache)")
            p.add_argument("--workers", type=nonnegative_int, default=0,
                           help="worker processes for preprocessing and the DataLoader "
                           "(default 0: in the main one)")
            p.add_argument("--sample-memory", type=nonnegative_int, metavar="MIB",
                           help="MiB of training samples kept in memory after their first "
                           "read, so that later epochs do not read them again (default: an "
                           "eighth of the machine's memory; 0: none)")
            p.add_argument("--threads", type=positive_int, help="torch threads (default: the "
                           "available cores, shared among torchrun's processes)")
            p.add_argument("--test", nargs="+", help="after training, score last.pt on these "
                           "scenarios with the official metrics: RUN_DIR/test_metrics.json "
                           "and test_predictions.npz (" + DATA_HELP + ")")
            p.add_argument("--test-scenes", type=positive_int,
                           help="score the first N test scenes only")
    pred = sub.add_parser("predict", help="predict 6 trajectories per agent to predict")
    pred.add_argument("--checkpoint", required=True,
                      help="a train checkpoint, or 'pretrained' (the shipped model)")
    pred.add_argument("--data", required=True, nargs="+", help=DATA_HELP)
    pred.add_argument("--out", required=True, help="predictions .npz to write")
    pred.add_argument("--png", help="directory for one picture per scenario")
    pred.add_argument("--device", default="cpu")
    pred.add_argument("--precision", choices=PRECISIONS, default="auto",
                      help="bf16 autocast where native (auto), or force fp32 / bf16")
    pred.set_defaults(run=_predict)
    show = sub.add_parser("demo", help="the pretrained model on scenes, against constant "
                          "velocity, with pictures")
    show.add_argument("--data", required=True, nargs="+", help=DATA_HELP)
    show.add_argument("--out", required=True, help="folder for the pictures and predictions")
    show.add_argument("--checkpoint", default="pretrained",
                      help="a train checkpoint (default: the shipped pretrained model)")
    show.add_argument("--pictures", type=nonnegative_int, default=4,
                      help="scenes to draw (default 4)")
    show.set_defaults(run=_demo)
    pre = sub.add_parser("preprocess", help="fill the sample cache that train reads")
    pre.add_argument("--preset", choices=sorted(PRESETS), default="tiny")
    pre.add_argument("--ablation", nargs="+", choices=(*ABLATION_ROWS, "all"),
                     help="rows of Table III to prepare (all: the four)")
    pre.add_argument("--data", required=True, nargs="+", help=DATA_HELP)
    pre.add_argument("--cache", required=True, help="cache directory (train --cache DIR)")
    pre.add_argument("--workers", type=nonnegative_int, default=0,
                     help="worker processes (default 0: in this one)")
    pre.set_defaults(run=_preprocess)
    plot = sub.add_parser("plot-run", help="draw a training run's loss and validation curves")
    plot.add_argument("run_dir", metavar="RUN_DIR", help="run directory of 'mgtr-ref train'")
    plot.add_argument("--out", required=True, help="PNG file to write")
    plot.set_defaults(run=_plot_run)
