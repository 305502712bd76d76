"""Table III machinery: weighted pooling and the bootstrap, the constant-velocity baseline, the
LiDAR subsets, protocols, and the resumable runner end to end on the sample town."""
import json
import shutil
from dataclasses import replace
from pathlib import Path
from unittest import mock

import numpy as np
import pytest
import torch

from mgtr_ref.metrics import check_inputs, compute_motion_metrics
from mgtr_ref.metrics.bootstrap import check_paired, interval, scenario_draws
from mgtr_ref.metrics.config import METRICS
from mgtr_ref.metrics.motion_metrics import aggregate, group_statistics
from mgtr_ref.metrics.synthetic import random_inputs

ROOT = Path(__file__).resolve().parents[1]
TOWN = ROOT / "data_samples" / "town" / "samples.tfrecord-00000-of-00001"


def _rows(arrays: dict, rows: np.ndarray) -> dict:
    """The op inputs of the scenes ``rows`` (repeats allowed), each a scene of its own."""
    out = {k: v[rows] for k, v in arrays.items()}
    out["scenario_id"] = np.array([f"draw{i}" for i in range(len(rows))])
    return out


def test_weighted_pooling_equals_repeating_the_scenes():
    """A bootstrap draw counts each scene as often as it was drawn: pooling the groups with
    those weights gives exactly the metrics of the inputs with those scenes repeated."""
    rng = np.random.default_rng(0)
    arrays = random_inputs(rng, batch=6, agents=5, noise=2.0, predict=3)
    stats = group_statistics(check_inputs(arrays))
    assert aggregate(stats).values.keys() == set(METRICS)
    plain = compute_motion_metrics(check_inputs(arrays))
    for m in METRICS:                                        # weights of one: unchanged
        np.testing.assert_array_equal(aggregate(stats).values[m], plain.values[m])
    counts = np.array([2, 0, 1, 3, 0, 1])
    repeated = compute_motion_metrics(check_inputs(_rows(arrays, np.repeat(np.arange(6),
                                                                            counts))))
    weighted = aggregate(stats, counts[stats.row])
    for m in METRICS:
        np.testing.assert_allclose(weighted.values[m], repeated.values[m], atol=1e-6,
                                   err_msg=m)
    np.testing.assert_array_equal(weighted.num_groups, repeated.num_groups)


def test_bootstrap_interval_is_paired_and_covers_the_difference():
    rng = np.random.default_rng(1)
    arrays = random_inputs(rng, batch=20, agents=4, noise=1.0)
    worse = dict(arrays, prediction_trajectory=arrays["prediction_trajectory"] + 1.5)
    a, b = group_statistics(check_inputs(arrays)), group_statistics(check_inputs(worse))
    check_paired(a, b)
    draws = scenario_draws(20, 200, seed=0)
    assert draws.shape == (200, 20) and (draws.sum(1) == 20).all()

    def fde_gain(w):
        return aggregate(b, w).average("minFDE") - aggregate(a, w).average("minFDE")
    low, high = interval(fde_gain, a, draws)
    point = fde_gain(np.ones(len(a.row), np.int64))
    assert 0 < low <= point <= high                          # worse by a measured margin
    other = group_statistics(check_inputs(random_inputs(rng, batch=20, agents=3)))
    with pytest.raises(ValueError, match="different prediction groups"):
        check_paired(a, other)


def test_constant_velocity_follows_a_straight_agent(sample_scene):
    from mgtr_ref.baselines import SPEED_FACTORS, constant_velocity
    from mgtr_ref.metrics.evaluate import evaluate_predictions

    scene = sample_scene
    p = constant_velocity([scene])
    assert p.trajectory.shape == (len(scene.tracks_to_predict), 6, 80, 2)
    np.testing.assert_allclose(p.score.sum(1), 1.0, rtol=1e-6)
    np.testing.assert_allclose(SPEED_FACTORS[[0, -1]], [0.6, 1.4])
    required = scene.tracks_to_predict[0].track_index
    now = scene.tracks.states[required, scene.current_time_index]
    mode = int(np.argmin(np.abs(SPEED_FACTORS - 1.0)))
    expected = now[:2] + SPEED_FACTORS[mode] * now[7:9] * 8.0           # after 8 s
    np.testing.assert_allclose(p.trajectory[0, mode, -1], expected, rtol=1e-5)
    # An agent moving in a straight line at constant speed: the nearest factors (0.92 and
    # 1.08) miss it by 8 % of the distance it travels, nothing more.
    straight = replace(scene.tracks, states=scene.tracks.states.copy())
    t = (np.arange(scene.num_steps) - scene.current_time_index) * 0.1
    straight.states[required, :, 0] = now[0] + now[7] * t
    straight.states[required, :, 1] = now[1] + now[8] * t
    straight.valid[required] = True
    one = replace(scene, tracks=straight, tracks_to_predict=scene.tracks_to_predict[:1])
    metrics = evaluate_predictions([one], constant_velocity([one]))
    speed = float(np.hypot(*now[7:9]))
    assert speed > 1.0
    np.testing.assert_allclose(metrics.values["minFDE"][0], 0.08 * speed * np.array([3, 5, 8]),
                               rtol=1e-4)


def test_subsets_pick_agents_where_lidar_matters():
    from mgtr_ref.ablation.subsets import restrict, subset_tracks
    from mgtr_ref.io import iter_scenarios
    from mgtr_ref.scenario import ObjectType

    scenes = list(iter_scenarios(TOWN))
    tracks = [subset_tracks(s) for s in scenes]
    for scene, chosen in zip(scenes, tracks, strict=True):
        predicted = {r.track_index for r in scene.tracks_to_predict}
        assert set(chosen["pedestrian_unmapped"]) <= predicted
        types = scene.tracks.object_types
        assert all(types[i] == ObjectType.PEDESTRIAN for i in chosen["pedestrian_unmapped"])
        assert all(types[i] == ObjectType.VEHICLE for i in chosen["vehicle_construction"])
    assert sum(len(c["pedestrian_unmapped"]) for c in tracks) > 0
    assert sum(len(c["vehicle_construction"]) for c in tracks) > 0
    kept = restrict(scenes, tracks, "vehicle_construction")
    assert 0 < len(kept) <= len(scenes)
    for scene in kept:
        assert all(scene.tracks.object_types[r.track_index] == ObjectType.VEHICLE
                   for r in scene.tracks_to_predict)
    with pytest.raises(ValueError, match="subset must be one of"):
        restrict(scenes, tracks, "cyclists")
    # Without a sweep nothing can be seen: no agent qualifies.
    assert subset_tracks(replace(scenes[0], lidar=None)) == {"pedestrian_unmapped": [],
                                                            "vehicle_construction": []}


def test_protocol_overrides_rename_and_configs_follow_rows():
    from mgtr_ref.ablation.protocol import PROTOCOLS

    quick = PROTOCOLS["quick"]
    assert quick.with_overrides(seeds=[3, 4]).name == "quick"
    custom = quick.with_overrides(epochs=1, seeds=None)
    assert custom.name == "quick+custom" and custom.epochs == 1
    with pytest.raises(ValueError, match="no field"):
        quick.with_overrides(colour="red")
    base, full = quick.config("baseline", 0), quick.config("motion_aware_search", 7)
    assert base.inputs.num_lidar_tokens == 0 and not base.encoder.use_lidar
    assert base.inputs.context_search == "fixed_offset"
    assert full.inputs.context_search == "motion_aware" and full.train.seed == 7
    assert full.train.epochs == quick.epochs


def test_more_epochs_keep_the_learning_rates_decayed_tail():
    from mgtr_ref.ablation.protocol import PROTOCOLS
    from mgtr_ref.training import learning_rate

    quick = PROTOCOLS["quick"]
    preset = quick.config("baseline", 0).train
    longer = quick.with_epochs(16)
    assert longer.name == "quick+custom" and longer.epochs == 16
    tail = preset.epochs - preset.decay_start_epoch
    config = longer.config("baseline", 0)
    assert config.train.decay_start_epoch == 16 - tail
    rates = [learning_rate(config, e) for e in range(16)]
    assert rates[: 16 - tail] == [preset.learning_rate] * (16 - tail)
    assert rates[-1] == learning_rate(quick.config("baseline", 0), preset.epochs - 1)
    assert quick.with_epochs(16, decay_start_epoch=3).config("baseline", 0) \
        .train.decay_start_epoch == 3
    assert quick.with_epochs(None) is quick
    assert quick.with_epochs(quick.epochs).decay_start_epoch is None
    assert quick.with_epochs(1).decay_start_epoch == 0     # never before the first epoch


def test_train_takes_the_decay_start_the_runner_passes():
    import argparse

    from mgtr_ref.cli_model import _config

    args = argparse.Namespace(preset="small", batch_size=None, seed=None, ablation=None,
                              decay_start_epoch=12)
    assert _config(args).train.decay_start_epoch == 12
    args.decay_start_epoch = None
    assert _config(args).train.decay_start_epoch == 4       # small's own


def _town_data(root: Path) -> Path:
    """The 16 sample-town scenes as a train split and as a test split (a test of the
    machinery, not of generalisation)."""
    root.mkdir()
    shutil.copy(TOWN, root / "train.tfrecord-00000-of-00001")
    shutil.copy(TOWN, root / "test.tfrecord-00000-of-00001")
    shutil.copy(TOWN, root / "val.tfrecord-00000-of-00001")
    return root


@pytest.fixture(scope="module")
def ablation_run(tmp_path_factory):
    """Two rows of a tiny protocol, trained and scored once for the tests below."""
    from mgtr_ref.ablation.protocol import Protocol
    from mgtr_ref.ablation.runner import run_ablation

    tmp = tmp_path_factory.mktemp("ablation")
    protocol = Protocol("test", train_scenes=12, test_scenes=3, epochs=1, seeds=(0,),
                        preset="tiny", bootstrap_draws=20, val_scenes=2)
    rows = ("baseline", "multi_granular_map")
    data, out = _town_data(tmp / "data"), tmp / "out"
    said = []
    results = run_ablation(protocol, out, data=data, rows=rows, workers=0, say=said.append,
                           command="mgtr-ref ablation (test)", progress=False)
    return protocol, rows, data, out, results, said


def test_ablation_runs_scores_and_writes_results(ablation_run):
    protocol, rows, data, out, results, said = ablation_run
    for row in rows:
        run = out / "runs" / f"{row}-seed0"
        assert (run / "last.pt").exists() and (run / "test_predictions.npz").exists()
        metrics = json.loads((run / "test_metrics.json").read_text())
        assert set(metrics["average"]) == set(METRICS)
    assert results["scenes"] == 3 and results["row_order"] == list(rows)
    on_disk = json.loads((out / "results.json").read_text())
    assert on_disk["protocol"]["name"] == "test" and on_disk["meta"]["git_commit"]
    assert on_disk["meta"]["command"] == "mgtr-ref ablation (test)"   # not a training's
    assert on_disk["meta"]["step_commits"] == [on_disk["meta"]["git_commit"]]
    first = on_disk["rows"]["baseline"]["mAP/average"]
    assert first["std"] == 0.0 and len(first["values"]) == 1
    diff = on_disk["differences"]["multi_granular_map"]["mAP/average"]
    assert diff["mean"] == pytest.approx(on_disk["rows"]["multi_granular_map"]["mAP/average"]
                                         ["mean"] - first["mean"])
    assert set(on_disk["subsets"]) == {"pedestrian_unmapped", "vehicle_construction"}
    # The failed-run rule read each run's training log, kept so a summary can be restated.
    assert on_disk["failed_run_rule"]["applied"] and on_disk["failed_run_rule"]["failed"] == []
    assert on_disk["training"]["baseline-seed0"]["epochs"] == 1
    assert np.isfinite(on_disk["training"]["baseline-seed0"]["last_loss"])
    assert diff["variance"]["source"] == "bootstrap draws" and diff["variance"]["scenes"] == 3
    assert diff["seed_level"]["verdict"] == "not resolved: one seed gives no seed-level test"
    assert "constant velocity" in (out / "results.md").read_text()
    assert (out / "ablation.png").stat().st_size > 10_000
    assert any("[1/2] baseline, seed 0: training" in line for line in said)
    assert "trained 1 epoch(s)" in (out / "logs" / "baseline-seed0.log").read_text()
    # Every run was scored on the validation scenes after its epoch: the learning curves.
    for row in rows:
        (point,) = on_disk["learning_curves"][f"{row}-seed0"]
        assert point["epoch"] == 1 and 0 <= point["val_mAP"] <= 1
        assert point["val_minFDE"] > 0 and point["loss"] == pytest.approx(
            on_disk["training"][f"{row}-seed0"]["last_loss"])
    assert "validation: 2 scene(s)" in (out / "logs" / "baseline-seed0.log").read_text()
    assert "## Learning curves" in (out / "results.md").read_text()
    assert (out / "learning_curves.png").stat().st_size > 10_000


def test_ablation_resumes_without_retraining(ablation_run):
    """A second call trains nothing (finished runs are skipped) and gives the same results;
    an unfinished run is resumed; another protocol in the same folder is refused."""
    from mgtr_ref.ablation.runner import _train_mode, run_ablation
    from mgtr_ref.training import load_checkpoint, save_checkpoint

    protocol, rows, data, out, results, _ = ablation_run
    said = []
    with mock.patch("mgtr_ref.ablation.runner._train_command",
                    side_effect=AssertionError("trained again")):
        again = run_ablation(protocol, out, data=data, rows=rows, workers=0, say=said.append,
                             command="mgtr-ref ablation (test)")
    assert any("seed 0: trained" in line for line in said)
    assert again["rows"] == results["rows"]
    assert again["differences"] == json.loads(json.dumps(results["differences"]))
    run = out / "runs" / "baseline-seed0"
    model = load_checkpoint(run / "last.pt")
    save_checkpoint(run / "unfinished.pt", model, [], 0, 2)
    staged = out / "staged"
    staged.mkdir()
    shutil.copy(run / "unfinished.pt", staged / "last.pt")
    assert _train_mode(staged) == "resume" and _train_mode(run) == "done"
    (staged / "last.pt").unlink()
    (staged / "metrics.jsonl").write_text("")
    assert _train_mode(staged) == "overwrite" and _train_mode(out / "nowhere") == ""
    with pytest.raises(ValueError, match="epochs = 1, not 2"):
        run_ablation(replace(protocol, epochs=2), out, data=data, rows=rows, workers=0,
                     say=said.append)


def test_seeds_run_into_a_folder_by_separate_calls_are_summarised_together(ablation_run,
                                                                           tmp_path):
    """`--seeds 1` into the folder of seed 0's runs: the results hold both seeds, with a
    seed-level interval, and say which seed came from the earlier call."""
    from mgtr_ref.ablation.runner import folder_seeds, run_ablation

    protocol, rows, data, out, results, _ = ablation_run
    folder = tmp_path / "out"
    shutil.copytree(out, folder)
    said = []
    both = run_ablation(protocol.with_overrides(seeds=(1,)), folder, data=data, rows=rows,
                        workers=0, say=said.append, progress=False)
    assert both["protocol"]["seeds"] == [0, 1] and both["protocol"]["name"] == "test"
    assert len(both["rows"]["baseline"]["mAP/average"]["values"]) == 2
    assert both["rows"]["baseline"]["mAP/average"]["values"][0] == pytest.approx(
        results["rows"]["baseline"]["mAP/average"]["values"][0])       # seed 0 as before
    step = both["differences"]["multi_granular_map"]["mAP/average"]
    assert [x["seed"] for x in step["per_seed"]] == [0, 1]
    assert step["seed_level"]["seeds"] == 2 and step["seed_level"]["ci95"] is not None
    assert any("seed(s) 0 scored in this folder by an earlier call" in line for line in said)
    assert json.loads((folder / "results.json").read_text())["protocol"]["seeds"] == [0, 1]
    # A seed whose rows are not all scored (a stopped call) is left out, not half counted.
    (folder / "runs" / "multi_granular_map-seed1" / "test_metrics.json").unlink()
    assert folder_seeds(folder, rows, ()) == (0,)
    assert folder_seeds(folder, rows, (3,)) == (0, 3)


def test_runs_side_by_side_give_the_weights_and_scores_of_runs_one_by_one(ablation_run,
                                                                          tmp_path):
    """The fixture trained its two runs side by side on this machine's cores (``auto``, one
    thread each where there are two or more cores); one at a time with every core gives the
    same weights, bit for bit, and the same test metrics and summary."""
    from mgtr_ref.ablation.runner import run_ablation, side_by_side
    from mgtr_ref.runtime import available_cores

    protocol, rows, data, out, results, said = ablation_run
    assert side_by_side("auto", "cpu", 1, 2) == min(2, available_cores())
    assert side_by_side("auto", "cuda", 1, 4) == 1 and side_by_side("auto", "cpu", 2, 4) == 1
    assert side_by_side(3, "cpu", 1, 2) == 2                       # never more than the runs
    if available_cores() > 1:
        assert any("2 side by side with" in line for line in said)
    serial = tmp_path / "serial"
    again = run_ablation(protocol, serial, data=data, rows=rows, workers=0, say=lambda _: None,
                         command="mgtr-ref ablation (test)", progress=False, parallel=1)
    for row in rows:
        a, b = (torch.load(folder / "runs" / f"{row}-seed0" / "last.pt", weights_only=True)
                ["state_dict"] for folder in (out, serial))
        assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a), row
        assert ((out / "runs" / f"{row}-seed0" / "test_metrics.json").read_text()
                == (serial / "runs" / f"{row}-seed0" / "test_metrics.json").read_text())
    assert again["rows"] == results["rows"]
    timings = [json.loads(line) for line in (out / "timings.jsonl").read_text().splitlines()]
    trained = [t for t in timings if t["step"].startswith("train ")]
    assert len(trained) == 2 and all(t["parallel"] == side_by_side("auto", "cpu", 1, 2)
                                     for t in trained)
    assert any(t["step"] == "elapsed" for t in timings)


def test_training_commands_pass_torchrun_and_the_device_through(tmp_path):
    from mgtr_ref.ablation.protocol import PROTOCOLS
    from mgtr_ref.ablation.runner import _train_command

    quick = PROTOCOLS["quick"]
    one = _train_command(quick, "baseline", 1, [tmp_path / "t"], tmp_path / "run",
                         tmp_path / "cache", "cpu", 1, "")
    assert one[1:4] == ["-m", "mgtr_ref.cli", "train"] and "torch.distributed.run" not in one
    for flag, value in (("--seed", "1"), ("--epochs", str(quick.epochs)),
                        ("--scenes", str(quick.train_scenes)), ("--ablation", "baseline"),
                        ("--precision", "fp32"), ("--device", "cpu")):
        assert one[one.index(flag) + 1] == value
    two = _train_command(quick, "baseline", 1, [tmp_path / "t"], tmp_path / "run",
                         tmp_path / "cache", "cuda", 2, "resume")
    assert two[1:6] == ["-m", "torch.distributed.run", "--nproc_per_node=2", "-m",
                        "mgtr_ref.cli"]
    assert two[two.index("--device") + 1] == "cuda" and two[-1] == "--resume"
    assert "--test" not in one and "--threads" not in one
    scored = _train_command(quick, "baseline", 1, [tmp_path / "t"], tmp_path / "run",
                            tmp_path / "cache", "cpu", 1, "", [tmp_path / "test"], threads=1,
                            sample_memory=3 << 29)
    at = scored.index("--test")
    assert scored[at + 1: at + 4] == [str(tmp_path / "test"), "--test-scenes",
                                      str(quick.test_scenes)]
    assert scored[scored.index("--threads") + 1] == "1"
    assert scored[scored.index("--sample-memory") + 1] == "1536"          # MiB
    assert "--sample-memory" not in one
    assert "--val" not in one and "--decay-start-epoch" not in one
    longer = _train_command(quick.with_epochs(16), "baseline", 1, [tmp_path / "t"],
                            tmp_path / "run", tmp_path / "cache", "cpu", 1, "")
    assert longer[longer.index("--epochs") + 1] == "16"
    assert longer[longer.index("--decay-start-epoch") + 1] == "12"
    validated = _train_command(quick, "baseline", 1, [tmp_path / "t"], tmp_path / "run",
                               tmp_path / "cache", "cpu", 1, "", val_files=[tmp_path / "v"])
    at = validated.index("--val")
    assert validated[at + 1: at + 4] == [str(tmp_path / "v"), "--val-scenes",
                                         str(quick.val_scenes)]


def test_ablation_refuses_data_without_splits(tmp_path):
    from mgtr_ref.ablation.protocol import PROTOCOLS
    from mgtr_ref.ablation.runner import run_ablation

    (tmp_path / "data").mkdir()
    shutil.copy(TOWN, tmp_path / "data" / "train.tfrecord-00000-of-00001")
    with pytest.raises(ValueError, match="no test.tfrecord-\\* shards"):
        run_ablation(PROTOCOLS["quick"], tmp_path / "out", data=tmp_path / "data")
    shutil.copy(TOWN, tmp_path / "data" / "test.tfrecord-00000-of-00001")
    with pytest.raises(ValueError, match="no val.tfrecord-.* --val-scenes 0 runs without"):
        run_ablation(PROTOCOLS["quick"], tmp_path / "out", data=tmp_path / "data")


def test_a_folder_of_an_earlier_runner_is_not_mixed_with_new_runs(tmp_path):
    """A folder whose protocol.json predates a fixed field (the thread count) is refused:
    its runs had another thread count, so new seeds would not be comparable."""
    from mgtr_ref.ablation.protocol import PROTOCOLS
    from mgtr_ref.ablation.runner import check_protocol

    quick = PROTOCOLS["quick"]
    old = {k: v for k, v in quick.fixed().items() if k != "threads"}
    (tmp_path / "protocol.json").write_text(json.dumps(old))
    with pytest.raises(ValueError, match="earlier version of the runner, which did not fix "
                                         "threads"):
        check_protocol(tmp_path, quick)


def test_a_folder_made_before_validation_resumes_without_it(tmp_path):
    """A protocol.json written before protocols had validation scenes holds runs made without
    any: it matches a protocol with none, and is refused for one with validation."""
    from mgtr_ref.ablation.protocol import PROTOCOLS
    from mgtr_ref.ablation.runner import check_protocol

    laptop = PROTOCOLS["laptop"]
    old = {k: v for k, v in laptop.fixed().items() if k != "val_scenes"}
    (tmp_path / "protocol.json").write_text(json.dumps(old))
    check_protocol(tmp_path, replace(laptop, val_scenes=0))
    with pytest.raises(ValueError, match="val_scenes = 0, not 100"):
        check_protocol(tmp_path, laptop)


def test_outside_git_the_code_is_named_by_the_digest_of_its_sources(tmp_path, monkeypatch):
    """A copy of the package outside git (runs made from it recorded "unknown" before) names
    its code by the SHA-256 of its sources: the same for an identical copy, another for a
    changed one."""
    import subprocess

    import mgtr_ref
    from mgtr_ref.ablation import records

    package = Path(mgtr_ref.__file__).parent
    copy = tmp_path / "mgtr_ref"
    shutil.copytree(package, copy, ignore=shutil.ignore_patterns("__pycache__", "weights"))
    assert records.source_digest(copy) == records.source_digest()
    (copy / "utils.py").write_text((copy / "utils.py").read_text() + "\n# changed\n")
    assert records.source_digest(copy) != records.source_digest()

    def no_git(*args, **kwargs):
        raise subprocess.CalledProcessError(128, args[0])

    monkeypatch.setattr(records.subprocess, "run", no_git)
    assert records.git_commit() == ("unknown (not a git checkout; mgtr_ref sources sha256:"
                                    f"{records.source_digest()[:16]})")


def test_plateau_tells_a_rising_run_from_a_noisy_flat_one():
    from mgtr_ref.ablation.curves import curves_markdown, plateau

    def curve(maps):
        return [{"epoch": e, "loss": 10.0 - e, "val_mAP": m} for e, m in enumerate(maps, 1)]

    rising = plateau(curve([0.10, 0.12, 0.14, 0.16, 0.18, 0.20]))
    assert rising["verdict"] == "still rising" and rising["slope"] == pytest.approx(0.02)
    assert rising["epochs"] == 3
    # Noise of +-0.02 between epochs around a plateau: no verdict either way.
    noisy = plateau(curve([0.20, 0.24, 0.21, 0.25, 0.22, 0.24, 0.21, 0.23]))
    assert noisy["verdict"] == "flat" and noisy["epochs"] == 4
    assert plateau(curve([0.30, 0.29, 0.27, 0.25, 0.23, 0.21]))["verdict"] == "falling"
    assert plateau(curve([0.1, 0.2, 0.3])) is None and plateau([{"epoch": 1}]) is None
    lines = "\n".join(curves_markdown({"baseline-seed3": curve([0.10, 0.12, 0.14, 0.16])},
                                       {"baseline": "Baseline"}))
    assert ("| Baseline, seed 3 | 9.0 → 6.0 | 0.100 0.120 0.140 0.160 | +0.0200 ± 0.0000 over "
            "3: *still rising* |") in lines
    assert curves_markdown({"baseline-seed0": [{"epoch": 1, "loss": 3.0}]}, {}) == []


def test_after_a_failed_training_no_new_one_starts_and_the_running_ones_finish(tmp_path):
    """Runs side by side: one child fails; the one running beside it finishes and records its
    time, none starts after the failure, and the failure names the run and its log."""
    import sys

    from mgtr_ref.ablation.runner import _Trainings

    (tmp_path / "runs").mkdir()
    said, started = [], []
    trainings = _Trainings(tmp_path, 2, 1, 1, 4, said.append, False)
    for name, code in (("slow", "import time; time.sleep(1.0)"),
                       ("broken", "import sys; print('no such row'); sys.exit(3)"),
                       ("next", "pass"), ("last", "pass")):
        if not trainings.free_slot():
            break
        trainings.start(name, [sys.executable, "-c", code])
        started.append(name)
    trainings.finish()
    assert started == ["slow", "broken"]
    assert len(trainings.failed) == 1 and "training broken failed (exit 3)" in said[0]
    assert "no such row" in (tmp_path / "logs" / "broken.log").read_text()
    steps = [json.loads(line)["step"] for line in (tmp_path / "timings.jsonl").open()]
    assert steps == ["train slow"]


def test_results_md_names_each_steps_code_without_cutting_its_marks():
    """A step run with uncommitted changes keeps its ``+uncommitted``, and one run outside a
    git checkout shows its sources' digest (both were cut to 12 characters)."""
    from mgtr_ref.ablation.report import short_commit

    sha = "615c3ba834964bc04b67f93002da85a491e1098f"
    assert short_commit(sha) == "615c3ba83496"
    assert short_commit(sha + "+uncommitted") == "615c3ba83496+uncommitted"
    assert short_commit("unknown (not a git checkout; mgtr_ref sources sha256:cc618fbca1f208ab)"
                        ) == "sources cc618fbca1f208ab"
