"""The training engine (issue 14): streaming samples, validation with the official metrics,
checkpoints a run can resume from bit-exactly, and run directories that are never clobbered."""
from dataclasses import replace
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from mgtr_ref.cli import main
from mgtr_ref.inputs.sample import scene_samples
from mgtr_ref.inputs.sample_cache import SampleCache
from mgtr_ref.model.mgtr import ABLATION_ROWS, ablation
from mgtr_ref.model.mgtr import tiny as tiny_preset
from mgtr_ref.training import (SampleDataset, _Run, epoch_batches, load_checkpoint, prepare,
                               read_all, train)

SAMPLES = "data_samples/handmade_intersection.tfrecord"
TOWN = "data_samples/town/samples.tfrecord-00000-of-00001"


def tiny():
    """The tiny preset in batches of 4 (it trains full-batch): these tests need several steps
    an epoch."""
    cfg = tiny_preset()
    return replace(cfg, train=replace(cfg.train, batch_size=4))


def _weights(path):
    return torch.load(path, weights_only=True)["state_dict"]


def _assert_same_weights(a, b):
    assert a.keys() == b.keys()
    for key in a:
        assert torch.equal(a[key], b[key]), key


def _kill_after(monkeypatch, steps: int) -> None:
    """The next run is interrupted (as by Ctrl-C) when it starts step ``steps + 1``."""
    real_step, done = _Run._step, []

    def step(self, batch, weight=1.0):
        if len(done) == steps:
            raise KeyboardInterrupt
        done.append(1)
        return real_step(self, batch, weight)

    monkeypatch.setattr(_Run, "_step", step)


def test_the_dataset_streams_the_cached_samples(tmp_path):
    """The dataset holds (file, row) pairs only; its items equal the samples themselves."""
    config = tiny().inputs
    cache = SampleCache(tmp_path, config)
    entries, endpoints, kept = prepare([SAMPLES], cache, limit=2, keep=True)
    data = SampleDataset(entries)
    direct = [s for scene in read_all([SAMPLES])[:2] for s in scene_samples(scene, config)]
    assert len(kept) == 2 and len(data) == len(direct) == 8
    for got, want in zip((data[j] for j in range(len(data))), direct, strict=True):
        assert got.scenario_id == want.scenario_id
        for name, value in vars(want).items():
            if name != "scenario_id":
                np.testing.assert_array_equal(getattr(got, name), value, err_msg=name)
    assert all(isinstance(path, str) for path, _ in data.index)


def test_the_dataset_keeps_what_it_read_within_its_budget_and_read_only(tmp_path):
    """Kept samples equal the ones read from the cache, cannot be changed in place, and
    never exceed the budget; a budget below one sample keeps none."""
    from mgtr_ref.training.data import sample_bytes

    entries, _, _ = prepare([SAMPLES], SampleCache(tmp_path, tiny().inputs), limit=2)
    plain = SampleDataset(entries)
    size = sample_bytes(plain[0])
    keeping = SampleDataset(entries, keep_bytes=3 * size)
    for j in range(len(plain)):
        got = keeping[j]
        for name, value in vars(plain[j]).items():
            if isinstance(value, np.ndarray):
                np.testing.assert_array_equal(getattr(got, name), value, err_msg=name)
    assert 0 < keeping.kept_bytes <= 3 * size and len(keeping.kept) < len(plain)
    kept = keeping[next(iter(keeping.kept))]
    assert kept is keeping[next(iter(keeping.kept))]            # not read again
    with pytest.raises(ValueError, match="read-only"):
        kept.map_points[...] = 0
    tight = SampleDataset(entries, keep_bytes=size - 1)
    tight[0]
    assert tight.kept == {} and tight.kept_bytes == 0


def test_batches_depend_on_the_seed_and_epoch_only():
    config = tiny()
    first = epoch_batches(config, 12, 3)
    assert [b.tolist() for b in first] == [b.tolist() for b in epoch_batches(config, 12, 3)]
    assert sorted(np.concatenate(first).tolist()) == list(range(12))
    assert [len(b) for b in first] == [4, 4, 4]
    assert np.concatenate(first).tolist() != np.concatenate(epoch_batches(config, 12, 4)).tolist()


def test_resuming_gives_the_weights_of_an_uninterrupted_run(tmp_path, monkeypatch):
    """4 epochs in one go == 2 epochs, then --resume to 4 == killed mid-epoch after a
    --checkpoint-every checkpoint, then resumed: bit-identical weights and optimiser. The
    whole run keeps its samples in memory after epoch 1, the split one reads them every
    epoch: that changes nothing either."""
    cache = tmp_path / "cache"
    train(tiny(), [SAMPLES], tmp_path / "whole", epochs=4, progress=False, cache_dir=cache,
          sample_memory=1 << 30)
    train(tiny(), [SAMPLES], tmp_path / "split", epochs=2, progress=False, cache_dir=cache,
          sample_memory=0)
    train(tiny(), [SAMPLES], tmp_path / "split", epochs=4, progress=False, cache_dir=cache,
          resume=True, sample_memory=0)
    whole = torch.load(tmp_path / "whole" / "last.pt", weights_only=True)
    split = torch.load(tmp_path / "split" / "last.pt", weights_only=True)
    _assert_same_weights(whole["state_dict"], split["state_dict"])
    assert split["finished"] and split["step"] == whole["step"] == 12
    assert [h["loss"] for h in split["history"]] == [h["loss"] for h in whole["history"]]

    _kill_after(monkeypatch, 6)                               # in epoch 3, before its 1st step
    with pytest.raises(KeyboardInterrupt):
        train(tiny(), [SAMPLES], tmp_path / "killed", epochs=4, progress=False,
              cache_dir=cache, checkpoint_every=2)
    monkeypatch.undo()
    state = torch.load(tmp_path / "killed" / "last.pt", weights_only=True)
    assert (state["step"], state["epoch"], state["step_in_epoch"]) == (6, 2, 0)
    train(tiny(), [SAMPLES], tmp_path / "killed", epochs=4, progress=False, cache_dir=cache,
          resume=True, checkpoint_every=2)
    killed = torch.load(tmp_path / "killed" / "last.pt", weights_only=True)
    _assert_same_weights(whole["state_dict"], killed["state_dict"])
    for a, b in zip(whole["optimizer"]["state"].values(),
                    killed["optimizer"]["state"].values(), strict=True):
        assert torch.equal(a["exp_avg_sq"], b["exp_avg_sq"])
    lines = [json.loads(x) for x in (tmp_path / "killed" / "metrics.jsonl").read_text()
             .splitlines()]
    assert [x["step"] for x in lines if x["kind"] == "epoch"] == [3, 6, 9, 12]
    assert [x["step"] for x in lines if x["kind"] == "train"] == [2, 4, 8, 10]


def test_a_checkpoint_mid_epoch_resumes_inside_the_epoch(tmp_path, monkeypatch):
    cache = tmp_path / "cache"
    train(tiny(), [SAMPLES], tmp_path / "whole", epochs=2, progress=False, cache_dir=cache)
    _kill_after(monkeypatch, 2)                               # in epoch 1, after 2 of 3 steps
    with pytest.raises(KeyboardInterrupt):
        train(tiny(), [SAMPLES], tmp_path / "run", epochs=2, progress=False, cache_dir=cache,
              checkpoint_every=1)
    monkeypatch.undo()
    state = torch.load(tmp_path / "run" / "last.pt", weights_only=True)
    assert (state["epoch"], state["step_in_epoch"], state["finished"]) == (0, 2, False)
    train(tiny(), [SAMPLES], tmp_path / "run", epochs=2, progress=False, cache_dir=cache,
          resume=True)
    whole = torch.load(tmp_path / "whole" / "last.pt", weights_only=True)
    run = torch.load(tmp_path / "run" / "last.pt", weights_only=True)
    _assert_same_weights(whole["state_dict"], run["state_dict"])
    assert [h["loss"] for h in run["history"]] == [h["loss"] for h in whole["history"]]


def test_validation_logs_the_official_metrics_and_keeps_the_best(tmp_path):
    run = tmp_path / "run"
    model = train(tiny(), [SAMPLES], run, epochs=2, progress=False, val_files=[SAMPLES],
                  val_scenes=2)
    lines = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    assert [x["epoch"] for x in lines] == [1, 2]
    for line in lines:
        assert set(line["loss"]) >= {"total"} and line["lr"] > 0 and line["samples_per_s"] > 0
        val = line["val"]
        assert 0.0 <= val["mAP"] <= 1.0 and val["minADE"] > 0
        assert set(val["by_type_and_horizon"]["mAP"]) >= {"TYPE_VEHICLE_15", "TYPE_CYCLIST_5"}
    best_epoch = max(lines, key=lambda x: x["val"]["mAP"])["epoch"]
    best = load_checkpoint(run / "best.pt")
    assert best.checkpoint_info["epoch"] == best_epoch
    assert [h["val_mAP"] for h in model.history] == [x["val"]["mAP"] for x in lines]


def test_run_directories_are_never_clobbered(tmp_path, capsys):
    run = tmp_path / "run"
    args = ["train", "--preset", "tiny", "--data", SAMPLES, "--out", str(run), "--epochs", "1"]
    assert main(args) == 0
    first = _weights(run / "last.pt")
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "already holds" in err and "--resume" in err and "--overwrite" in err
    _assert_same_weights(first, _weights(run / "last.pt"))            # untouched
    with pytest.raises(SystemExit) as exc:                              # one or the other
        main(args + ["--resume", "--overwrite"])
    assert exc.value.code == 2
    assert main(args + ["--overwrite"]) == 0                            # same seed, same run
    _assert_same_weights(first, _weights(run / "last.pt"))
    assert main([*args[:-1], "2", "--resume"]) == 0
    assert load_checkpoint(run / "last.pt").checkpoint_info == {"epoch": 2, "epochs": 2,
                                                                "finished": True}
    empty = tmp_path / "fresh"
    assert main([*args[:6], str(empty), "--resume"]) == 2
    assert "last.pt does not exist" in capsys.readouterr().err


def _scalars(run_dir, tag):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(run_dir / "tensorboard"))
    events.Reload()
    return [(e.step, e.value) for e in events.Scalars(tag)]


def test_tensorboard_holds_the_logged_numbers_and_a_resume_purges_later_events(
        tmp_path, monkeypatch):
    """Every metrics.jsonl record is in the event files at its step; events written after
    the checkpoint a run resumes from are dropped, as the log's later lines are."""
    from mgtr_ref.run_log import TensorBoardLog

    run = tmp_path / "run"
    _kill_after(monkeypatch, 2)                               # in epoch 1, after 2 of 3 steps
    with pytest.raises(KeyboardInterrupt):
        train(tiny(), [SAMPLES], run, epochs=2, progress=False, val_files=[SAMPLES],
              val_scenes=1, checkpoint_every=2)
    monkeypatch.undo()
    stale = TensorBoardLog(run)                   # as if logged after the step-2 checkpoint
    stale.record({"step": 3, "lr": 1.0, "samples_per_s": 1.0, "loss": {"total": -1.0}})
    stale.close()
    train(tiny(), [SAMPLES], run, epochs=2, progress=False, val_files=[SAMPLES],
          val_scenes=1, checkpoint_every=2, resume=True)
    lines = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    assert [x["step"] for x in lines] == [2, 3, 4, 6]
    logged = _scalars(run, "train/loss/total")
    assert [s for s, _ in logged] == [2, 3, 4, 6]
    np.testing.assert_allclose([v for _, v in logged], [x["loss"]["total"] for x in lines],
                               rtol=1e-6)
    epochs = [x for x in lines if x["kind"] == "epoch"]
    np.testing.assert_allclose([v for _, v in _scalars(run, "val/mAP")],
                               [x["val"]["mAP"] for x in epochs], rtol=1e-6)
    assert [s for s, _ in _scalars(run, "val/minFDE/TYPE_VEHICLE_15")] == [3, 6]


def test_plot_run_draws_the_curves_and_names_a_bad_log(tmp_path, capsys):
    run = tmp_path / "run"
    train(tiny(), [SAMPLES], run, epochs=2, progress=False, val_files=[SAMPLES], val_scenes=1)
    png = tmp_path / "curves.png"
    assert main(["plot-run", str(run), "--out", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "2 record(s), epoch 2, step 6" in capsys.readouterr().out
    log = run / "metrics.jsonl"
    good = log.read_text()
    log.write_text(good + '{"kind": "train", "ste')            # torn by a kill: left out
    assert main(["plot-run", str(run), "--out", str(png)]) == 0
    log.write_text(good.replace("\n", "\n{}\n", 1))            # a record without its fields
    assert main(["plot-run", str(run), "--out", str(png)]) == 2
    err = capsys.readouterr().err
    assert "metrics.jsonl, line 2: not a training record" in err
    assert main(["plot-run", str(tmp_path / "nothing"), "--out", str(png)]) == 2
    assert "metrics.jsonl: no such file" in capsys.readouterr().err


def test_batch_size_flag_overrides_the_preset(tmp_path):
    run = tmp_path / "run"
    assert main(["train", "--preset", "tiny", "--data", SAMPLES, "--out", str(run),
                 "--epochs", "1", "--batch-size", "5"]) == 0
    state = torch.load(run / "last.pt", weights_only=True)
    assert state["config"]["train"]["batch_size"] == 5
    assert state["step"] == 3                                           # 12 samples: 5, 5, 2


def test_scenes_and_seed_flags_pick_the_data_and_the_weights(tmp_path, capsys):
    """--scenes trains on the first N scenes only (and refuses more than there are); --seed
    replaces the preset's seed, so another seed gives other weights."""
    runs = {}
    for seed in (0, 5):
        run = tmp_path / f"seed{seed}"
        assert main(["train", "--preset", "tiny", "--data", TOWN, "--out", str(run),
                     "--epochs", "1", "--scenes", "6", "--seed", str(seed)]) == 0
        state = torch.load(run / "last.pt", weights_only=True)
        assert state["config"]["train"]["seed"] == seed
        runs[seed] = state["state_dict"]
    assert "data: 6 scene(s)" in capsys.readouterr().out
    assert not torch.equal(runs[0]["decoder.reg_heads.0.0.weight"],
                           runs[5]["decoder.reg_heads.0.0.weight"])
    assert main(["train", "--preset", "tiny", "--data", TOWN, "--out",
                 str(tmp_path / "more"), "--scenes", "99"]) == 2
    assert "16 scene(s), fewer than the 99 asked for" in capsys.readouterr().err


def test_preprocessing_workers_fill_the_cache_as_one_process_does(tmp_path):
    config = tiny().inputs
    one = prepare([SAMPLES], SampleCache(tmp_path / "one", config))
    two = prepare([SAMPLES], SampleCache(tmp_path / "two", config), workers=2)
    assert [(p.split("/")[-1], n) for p, n in one[0]] == [(p.split("/")[-1], n) for p, n in
                                                         two[0]]
    for key in one[1]:
        np.testing.assert_array_equal(one[1][key], two[1][key])
    for (a, n), (b, _) in zip(one[0], two[0], strict=True):
        for i in range(n):
            x, y = SampleCache.load(a, i), SampleCache.load(b, i)
            for name, value in vars(x).items():
                np.testing.assert_array_equal(getattr(y, name), value, err_msg=name)


def _samples_of(entries):
    return [SampleCache.load(path, i) for path, n in entries for i in range(n)]


def test_one_pass_fills_every_row_as_separate_passes_do(tmp_path):
    """``prepare(also=...)`` shares each scene's map, LiDAR and agent work between the rows'
    caches (in workers too): every row's samples equal those of a pass of its own."""
    configs = [ablation(tiny(), row).inputs for row in ABLATION_ROWS]
    alone = [prepare([SAMPLES], SampleCache(tmp_path / "alone", c))[0] for c in configs]
    caches = [SampleCache(tmp_path / "together", c) for c in configs]
    first = prepare([SAMPLES], caches[0], also=caches[1:], workers=2)[0]
    assert [p.split("/")[-1] for p, _ in first] == [p.split("/")[-1] for p, _ in alone[0]]
    for cache, entries in zip(caches, alone, strict=True):
        assert len(list(cache.directory.glob("*.zip"))) == len(entries)
        together = [(str(cache.directory / Path(p).name), n) for p, n in entries]
        for x, y in zip(_samples_of(entries), _samples_of(together), strict=True):
            for name, value in vars(x).items():
                np.testing.assert_array_equal(getattr(y, name), value, err_msg=name)
    assert _samples_of(alone[0])[0].lidar_features.shape[0] == 0     # baseline: no LiDAR


def test_preprocess_fills_the_cache_train_then_reads(tmp_path, capsys):
    cache = tmp_path / "cache"
    assert main(["preprocess", "--preset", "tiny", "--data", SAMPLES, "--cache", str(cache),
                 "--ablation", "baseline", "motion_aware_search"]) == 0
    out = capsys.readouterr().out
    assert "3 scene(s), 12 sample(s) per input config" in out
    assert "baseline: " in out and "motion_aware_search: " in out
    files = sorted(cache.rglob("*.zip"))
    assert len(files) == 6                                  # two rows, two input configs
    stamps = [f.stat().st_mtime_ns for f in files]
    assert main(["train", "--preset", "tiny", "--ablation", "motion_aware_search", "--data",
                 SAMPLES, "--cache", str(cache), "--out", str(tmp_path / "run"),
                 "--epochs", "1"]) == 0
    assert sorted(cache.rglob("*.zip")) == files              # every entry was a hit
    assert [f.stat().st_mtime_ns for f in files] == stamps
