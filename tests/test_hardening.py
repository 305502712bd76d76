"""The second hardening pass: nothing written outside the output, nothing replaced that is not
ours, writers that do not tear each other's files, inputs refused where a cast would change
them. Each test reproduces a defect found by trying the commands as a careless user or an
attacker would, and failed before its fix."""
import multiprocessing
import zlib
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from mgtr_ref.cli import main
from mgtr_ref.io import write_scenarios
from mgtr_ref.samples import make_intersection_scene
from mgtr_ref.io.atomic import writable_target
from mgtr_ref.utils import atomic_file, safe_file_name, save_figure

CRAFTED_IDS = ["../../escaped", "/tmp/absolute-escape", "..", ".hidden", "a/b", "a_b",
               "x" * 300, "", "semi;colon and space", "ünïcode"]


# --- names built from file contents -------------------------------------------------------

def test_safe_file_names_stay_in_their_folder_and_never_collide():
    taken: set[str] = set()
    names = [safe_file_name(text, taken) for text in CRAFTED_IDS]
    assert len(set(names)) == len(names)                        # "a/b" and "a_b" apart
    for name in names:
        assert name and "/" not in name and not name.startswith(".")
        assert len(name) <= 100 + 9
        assert Path("/folder", name).parent == Path("/folder")
    assert safe_file_name("scene-000_1.2") == "scene-000_1.2"   # ordinary ids unchanged
    assert safe_file_name("../../escaped") == safe_file_name("../../escaped")  # deterministic


def test_predict_pictures_of_crafted_scenario_ids_stay_in_the_png_folder(tmp_path):
    base = make_intersection_scene(0)
    scenes = [replace(base, scenario_id=i) for i in ("../../escaped", str(tmp_path / "abs"),
                                                     "plain")]
    data = tmp_path / "crafted.tfrecord"
    write_scenarios(data, scenes)
    png = tmp_path / "deep" / "png"
    before = set(tmp_path.rglob("*"))
    assert main(["predict", "--checkpoint", "pretrained", "--data", str(data),
                 "--out", str(tmp_path / "p.npz"), "--png", str(png)]) == 0
    new = set(tmp_path.rglob("*")) - before
    pictures = sorted(p for p in new if p.suffix == ".png")
    assert len(pictures) == 3 and all(p.parent == png for p in pictures)
    assert (png / "plain.png").exists()
    assert not (tmp_path / "escaped.png").exists() and not (tmp_path / "abs.png").exists()


# --- outputs that are not regular files ---------------------------------------------------

@pytest.fixture()
def fifo(tmp_path):
    path = tmp_path / "fifo"
    os.mkfifo(path)
    return path


def test_atomic_writes_refuse_special_files_and_write_through_symlinks(tmp_path, fifo):
    with pytest.raises(ValueError, match="not a regular file"):
        with atomic_file(fifo) as fh:
            fh.write(b"x")
    with pytest.raises(ValueError, match="not a regular file"):
        write_scenarios(fifo, [make_intersection_scene(0)])     # TFRecordWriter
    assert fifo.exists() and not fifo.is_file()                 # still a FIFO
    with pytest.raises(ValueError, match="not a regular file"):
        writable_target(tmp_path)                               # a directory
    real = tmp_path / "real.txt"
    real.write_text("old")
    link = tmp_path / "link.txt"
    link.symlink_to(real)
    with atomic_file(link) as fh:
        fh.write(b"new")
    assert link.is_symlink() and real.read_text() == "new"


@pytest.mark.parametrize("command", [
    lambda out: ["show", "data_samples/handmade_intersection.tfrecord", "--out", out],
    lambda out: ["predict", "--checkpoint", "pretrained", "--data",
                 "data_samples/handmade_intersection.tfrecord", "--out", out],
])
def test_commands_refuse_a_special_file_as_their_output(fifo, command, capsys):
    assert main(command(str(fifo))) == 2
    assert "not a regular file" in capsys.readouterr().err
    assert fifo.exists() and not fifo.is_file()


def test_a_picture_that_fails_to_write_leaves_the_old_one(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = tmp_path / "picture.png"
    path.write_bytes(b"the old picture")
    fig, _ = plt.subplots()

    def fail(*args, **kwargs):
        args[0].write(b"half a picture")
        raise OSError(28, "No space left on device")

    fig.savefig = fail
    with pytest.raises(OSError):
        save_figure(fig, path, dpi=50)
    plt.close(fig)
    assert path.read_bytes() == b"the old picture"
    assert not list(tmp_path.glob(".*.part"))


def test_a_full_disk_is_one_line_and_exit_status_2(tmp_path, monkeypatch, capsys):
    import mgtr_ref.utils as utils

    def full(*args, **kwargs):
        raise OSError(28, "No space left on device", str(tmp_path / "p.npz"))

    monkeypatch.setattr(utils.os, "replace", full)
    assert main(["predict", "--checkpoint", "pretrained", "--data",
                 "data_samples/handmade_intersection.tfrecord",
                 "--out", str(tmp_path / "p.npz")]) == 2
    err = capsys.readouterr().err
    assert "No space left on device" in err and "Traceback" not in err
    assert not (tmp_path / "p.npz").exists()


# --- concurrent writers -------------------------------------------------------------------

def _write_many(path: str, payload: int, times: int) -> None:
    for _ in range(times):
        with atomic_file(path) as fh:
            fh.write(bytes([payload]) * 200_000)


def test_concurrent_writers_of_one_file_do_not_remove_each_other(tmp_path):
    """Before: each writer removed every ``.part`` of the file as stale, so another writer's
    rename failed (``FileNotFoundError``) or it wrote into a deleted file."""
    path = str(tmp_path / "entry.bin")
    context = multiprocessing.get_context("spawn")
    workers = [context.Process(target=_write_many, args=(path, i, 60)) for i in (1, 2, 3)]
    for w in workers:
        w.start()
    for w in workers:
        w.join(timeout=120)
    assert [w.exitcode for w in workers] == [0, 0, 0]
    data = Path(path).read_bytes()
    assert len(data) == 200_000 and len(set(data)) == 1        # one writer's whole file
    assert not list(tmp_path.glob(".*.part"))


def test_a_killed_writers_part_file_is_cleaned_up_by_the_next_write(tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    alive = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        stale = tmp_path / f".out.bin.{dead.pid}-abc.part"
        busy = tmp_path / f".out.bin.{alive.pid}-def.part"
        for part in (stale, busy):
            part.write_bytes(b"partial")
        with atomic_file(tmp_path / "out.bin") as fh:
            fh.write(b"whole")
        assert not stale.exists() and busy.exists()
    finally:
        alive.kill()
        alive.wait()


# --- LiDAR files --------------------------------------------------------------------------

def test_split_lidar_refuses_two_inputs_with_one_name(tmp_path, capsys):
    for folder in ("a", "b"):
        (tmp_path / folder).mkdir()
        write_scenarios(tmp_path / folder / "same.tfrecord", [make_intersection_scene(0)])
    assert main(["split-lidar", "--data", str(tmp_path / "a" / "same.tfrecord"),
                 str(tmp_path / "b" / "same.tfrecord"), "--out", str(tmp_path / "out")]) == 2
    assert "share the name same.tfrecord" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_merge_lidar_refuses_a_motion_scenario_given_twice(tmp_path, town_scene, capsys):
    write_scenarios(tmp_path / "town.tfrecord", [town_scene])
    assert main(["split-lidar", "--data", str(tmp_path / "town.tfrecord"),
                 "--out", str(tmp_path / "s")]) == 0
    motion = tmp_path / "s" / "motion" / "town.tfrecord"
    copy = tmp_path / "copy.tfrecord"
    copy.write_bytes(motion.read_bytes())
    assert main(["merge-lidar", "--motion", str(motion), str(copy), "--lidar",
                 str(tmp_path / "s" / "lidar" / "town.tfrecord"),
                 "--out", str(tmp_path / "m")]) == 2
    assert f"scenario {town_scene.scenario_id} is in {motion} already" in \
        capsys.readouterr().err
    assert not (tmp_path / "m").exists()


# --- predictions --------------------------------------------------------------------------

def test_fractional_track_ids_are_refused_not_truncated(tmp_path, capsys):
    from mgtr_ref.predictions import Predictions, PredictionsError

    def predictions(track_id):
        return Predictions(np.array(["s"]), np.array([track_id]), np.zeros((1, 6, 80, 2)),
                           np.full((1, 6), 1 / 6))

    assert predictions(3.0).track_id.tolist() == [3]
    with pytest.raises(PredictionsError, match=r"track_id at index \(0,\) is 2.5"):
        predictions(2.5)
    with pytest.raises(PredictionsError, match="expected integers"):
        predictions("7")


# --- one writer per folder ----------------------------------------------------------------

HOLD = ("import sys, time; from mgtr_ref.io.atomic import locked_folder\n"
        "with locked_folder(sys.argv[1], 'mgtr-ref train'):\n"
        "    print('held', flush=True); time.sleep(60)\n")


def test_a_second_training_into_a_locked_run_folder_is_refused(tmp_path, capsys):
    """Before: two ``train --out D`` at once both exited 0, ``metrics.jsonl`` mixing both."""
    run = tmp_path / "run"
    holder = subprocess.Popen([sys.executable, "-c", HOLD, str(run)], stdout=subprocess.PIPE,
                              text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        args = ["train", "--preset", "tiny", "--data",
                "data_samples/handmade_intersection.tfrecord", "--out", str(run),
                "--epochs", "1"]
        assert main(args) == 2
        err = capsys.readouterr().err
        assert f"mgtr-ref train (process {holder.pid}) is writing into this folder" in err
        assert not (run / "metrics.jsonl").exists()
    finally:
        holder.kill()
        holder.wait()
    assert main(args) == 0                    # the kernel released a killed holder's lock
    assert (run / "last.pt").exists()


def test_a_second_ablation_into_a_locked_folder_is_refused(tmp_path):
    from mgtr_ref.ablation.protocol import PROTOCOLS
    from mgtr_ref.ablation.runner import run_ablation
    from mgtr_ref.io.atomic import locked_folder

    with locked_folder(tmp_path, "mgtr-ref ablation"):
        with pytest.raises(ValueError, match="is writing into this folder"):
            run_ablation(PROTOCOLS["quick"], tmp_path, data=tmp_path / "none")
    assert [p.name for p in tmp_path.iterdir()] == [".lock"]      # nothing else written


# --- which files an input names -----------------------------------------------------------

def test_one_file_under_two_names_is_read_once(tmp_path):
    """Before: ``--data F link-to-F`` trained on every scene twice."""
    from mgtr_ref.io.womd import scenario_files

    data = tmp_path / "a.tfrecord"
    write_scenarios(data, [make_intersection_scene(0)])
    (tmp_path / "link.tfrecord").symlink_to(data)
    os.link(data, tmp_path / "hard.tfrecord")
    files = scenario_files([str(data), str(tmp_path / "link.tfrecord"),
                            str(tmp_path / "hard.tfrecord"), str(tmp_path)])
    assert files == [data]


def test_a_folder_gives_its_tfrecord_files_only(tmp_path):
    from mgtr_ref.io.womd import scenario_files

    for name in ("train.tfrecord-00000-of-00002", "train.tfrecord-00001-of-00002",
                 "notes.tfrecord.bak", "x.tfrecord.txt"):
        write_scenarios(tmp_path / name, [replace(make_intersection_scene(0),
                                                  scenario_id=name)])
    assert [f.name for f in scenario_files([str(tmp_path)])] == [
        "train.tfrecord-00000-of-00002", "train.tfrecord-00001-of-00002"]


@pytest.mark.parametrize("listing, message", [
    ({"files": ["../outside.tfrecord"]}, "not a file of its folder"),
    ({"files": ["/etc/hostname"]}, "not a file of its folder"),
    (["a.tfrecord"], "a JSON object whose 'files' is a list"),
    ({"files": "a.tfrecord"}, "a JSON object whose 'files' is a list"),
])
def test_a_manifest_lists_files_of_its_own_folder(tmp_path, listing, message, capsys):
    import json

    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "manifest_train.json").write_text(json.dumps(listing))
    write_scenarios(tmp_path / "outside.tfrecord", [make_intersection_scene(0)])
    assert main(["goals", "--data", str(tmp_path / "data"), "--k", "4",
                 "--out", str(tmp_path / "g.npz")]) == 2
    assert message in capsys.readouterr().err


# --- inputs with nothing in them ----------------------------------------------------------

def _scene_with_an_empty_lane():
    scene = make_intersection_scene(0)
    empty = replace(scene.map_features[0], polyline=np.zeros((0, 3), np.float32))
    return replace(scene, map_features=[empty, *scene.map_features[1:]])


def test_a_map_feature_without_points_draws_nothing(tmp_path):
    """Before: an IndexError in predict and train."""
    from mgtr_ref.inputs.sample import scene_samples
    from mgtr_ref.model.mgtr import tiny

    scene = _scene_with_an_empty_lane()
    full = make_intersection_scene(0)
    cfg = tiny().inputs
    a, b = scene_samples(scene, cfg), scene_samples(replace(full, map_features=list(
        full.map_features[1:])), cfg)
    assert len(a) == len(b) > 0
    for x, y in zip(a, b, strict=True):
        assert np.array_equal(x.map_points, y.map_points)   # as if the feature were absent
    data = tmp_path / "empty-lane.tfrecord"
    write_scenarios(data, [scene])
    assert main(["predict", "--checkpoint", "pretrained", "--data", str(data),
                 "--out", str(tmp_path / "p.npz")]) == 0


def test_nothing_to_predict_is_said_in_one_line(tmp_path, capsys):
    data = tmp_path / "no-targets.tfrecord"
    write_scenarios(data, [replace(make_intersection_scene(0), tracks_to_predict=[])])
    assert main(["predict", "--checkpoint", "pretrained", "--data", str(data),
                 "--out", str(tmp_path / "p.npz")]) == 2
    assert "has an agent to predict" in capsys.readouterr().err
    assert main(["train", "--preset", "tiny", "--data",
                 "data_samples/handmade_intersection.tfrecord", "--val", str(data),
                 "--out", str(tmp_path / "run"), "--epochs", "1"]) == 2
    assert "nothing to validate on" in capsys.readouterr().err


# --- checkpoints --------------------------------------------------------------------------

@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("tiny-run")
    assert main(["train", "--preset", "tiny", "--data",
                 "data_samples/handmade_intersection.tfrecord", "--out", str(run),
                 "--epochs", "1"]) == 0
    return run


@pytest.mark.parametrize("damage", ["garbage", "truncated", "tensor"])
def test_a_malformed_checkpoint_is_one_line_everywhere(tmp_path, tiny_run, damage, capsys):
    """Before: UnpicklingError, EOFError or TypeError tracebacks on --resume, and a
    tensor-only ``.pt`` crashed predict."""
    import shutil

    import torch

    run = tmp_path / "run"
    shutil.copytree(tiny_run, run)
    last = run / "last.pt"
    if damage == "garbage":
        last.write_bytes(b"\x80\x04not a checkpoint at all")
    elif damage == "truncated":
        last.write_bytes(last.read_bytes()[: 2000])
    else:
        torch.save(torch.zeros(3), last)
    data = "data_samples/handmade_intersection.tfrecord"
    assert main(["train", "--preset", "tiny", "--data", data, "--out", str(run),
                 "--epochs", "2", "--resume"]) == 2
    assert main(["predict", "--checkpoint", str(last), "--data", data,
                 "--out", str(tmp_path / "p.npz")]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.count("error:") == 2 and str(last) in err


def test_a_flipped_bit_in_a_checkpoint_is_found(tmp_path, tiny_run, capsys):
    import torch

    from mgtr_ref.training import load_checkpoint

    state = torch.load(tiny_run / "last.pt", weights_only=True)
    name = next(iter(state["state_dict"]))
    flipped = state["state_dict"][name].clone()
    flipped.view(torch.int32).view(-1)[0] ^= 1                    # the lowest bit of a weight
    state["state_dict"][name] = flipped
    torch.save(state, tmp_path / "flipped.pt")
    with pytest.raises(ValueError, match="do not match the SHA-256"):
        load_checkpoint(tmp_path / "flipped.pt")
    load_checkpoint(tiny_run / "last.pt")                         # the intact one loads


def test_a_failed_training_of_the_ablation_is_one_line(tmp_path, monkeypatch, capsys):
    """Before: a RuntimeError traceback. A protocol whose trainings cannot start (an unknown
    preset) fails at its first run."""
    import mgtr_ref.ablation.runner as runner

    def broken(*args, **kwargs):
        return [sys.executable, "-c", "import sys; sys.exit(3)"]

    monkeypatch.setattr(runner, "_train_command", broken)
    data = tmp_path / "data"
    data.mkdir()
    for split in ("train", "test"):
        write_scenarios(data / f"{split}.tfrecord-00000-of-00001",
                        [replace(make_intersection_scene(s), scenario_id=f"{split}-{s}")
                         for s in range(2)])
    assert main(["ablation", "run", "--protocol", "quick", "--data", str(data), "--out",
                 str(tmp_path / "out"), "--rows", "baseline", "--seeds", "0", "--epochs", "1",
                 "--train-scenes", "2", "--test-scenes", "2", "--val-scenes", "0"]) == 2
    err = capsys.readouterr().err
    assert "training baseline-seed0 failed (exit 3)" in err and "Traceback" not in err


def test_a_scenario_id_too_long_for_a_file_name_is_cached(tmp_path):
    """Before: OSError 'File name too long' from the sample cache."""
    from mgtr_ref.inputs.sample_cache import SampleCache
    from mgtr_ref.model.mgtr import tiny

    scene = replace(make_intersection_scene(0), scenario_id="ü" * 200 + "/x" * 100)
    cache = SampleCache(tmp_path / "cache", tiny().inputs)
    path, count = cache.entry(scene)
    assert count == len(scene.tracks_to_predict) and len(Path(path).name.encode()) < 255


def test_goals_that_are_not_numbers_are_refused(tmp_path, capsys):
    np.savez(tmp_path / "goals.npz", goals=np.full((3, 8, 2), "x"))
    assert main(["train", "--preset", "tiny", "--data",
                 "data_samples/handmade_intersection.tfrecord", "--goals",
                 str(tmp_path / "goals.npz"), "--out", str(tmp_path / "run")]) == 2
    assert "goals of dtype <U1, expected numbers" in capsys.readouterr().err


# --- one way to name inputs, one message per mistake --------------------------------------

def test_info_and_show_take_the_file_specs_data_takes(tmp_path, capsys):
    """Before: ``info DIR`` said 'no such TFRecord file'."""
    assert main(["info", "data_samples/town"]) == 0
    assert "16 scenario(s) in data_samples/town/samples.tfrecord" in capsys.readouterr().out
    assert main(["info", "data_samples/*.tfrecord", "--json"]) == 0
    assert main(["show", "data_samples/town", "--scenario", "samples-s7-town0002_001",
                 "--out", str(tmp_path / "s.png")]) == 0
    assert (tmp_path / "s.png").stat().st_size > 0
    assert main(["info", str(tmp_path / "nothing-here")]) == 2


@pytest.mark.parametrize("command", [
    ["train", "--preset", "tiny", "--data", "x", "--out", "y"],
    ["goals", "--data", "x", "--out", "y.npz"],
    ["simulate", "--scenes", "1", "--out", "y"],
    ["ablation", "run", "--seeds", "0"],
])
def test_a_negative_seed_is_refused_by_the_flag(command, capsys):
    """Before: three different library errors, depending on the command."""
    flag = "--seeds" if command[0] == "ablation" else "--seed"
    with pytest.raises(SystemExit) as exit_:
        main(command + [flag, "-1"])
    assert exit_.value.code == 2
    assert "must be an integer >= 0" in capsys.readouterr().err


# --- decoded sizes ------------------------------------------------------------------------

def _crafted_range_image(shape, runs) -> bytes:
    from mgtr_ref.io.womd_schema import DeltaEncodedDataProto

    message = DeltaEncodedDataProto()
    message.metadata.shape.extend(shape)
    message.metadata.quant_precision.extend([0.001] * shape[2])
    message.mask.extend(runs)
    return zlib.compress(message.SerializeToString())


def _zlib_bomb(megabytes: int) -> bytes:
    deflate = zlib.compressobj(9)
    chunk = bytes(1 << 20)
    return b"".join(deflate.compress(chunk) for _ in range(megabytes)) + deflate.flush()


@pytest.mark.parametrize("make, message", [
    (lambda: _crafted_range_image([20000, 20000, 4], [20000 * 20000 * 4]),
     "larger than a range image"),
    (lambda: _zlib_bomb(400), "inflates to more than"),
])
def test_a_range_image_that_declares_too_much_is_refused_before_allocating(
        make, message, town_scene, tmp_path, capsys):
    """Before: a 0.42 MB record declaring 20000 x 20000 x 4 drove ``info`` to 22.4 GB; a
    2 MB zlib bomb peaked at 3.4 GB."""
    import resource

    from mgtr_ref.io import encode_scenario
    from mgtr_ref.io.tfrecord import TFRecordWriter
    from mgtr_ref.io.womd_lidar import parse_frame
    from mgtr_ref.io.womd_schema import ScenarioProto

    msg = ScenarioProto.FromString(encode_scenario(town_scene))
    frame = parse_frame(msg.compressed_frame_laser_data[10], "f")
    frame.lasers[0].ri_return1.range_image_delta_compressed = make()
    msg.compressed_frame_laser_data[10] = frame.SerializeToString()
    path = tmp_path / "crafted.tfrecord"
    with TFRecordWriter(path) as writer:
        writer.write(msg.SerializeToString())
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss            # KiB
    assert main(["info", str(path)]) == 2
    grown = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before
    err = capsys.readouterr().err
    assert message in err and str(path) in err and "record 0" in err
    assert "compressed_frame_laser_data[10].lasers[0] (TOP).ri_return1" in err
    assert grown < 400_000                                                # < 0.4 GB


def test_a_nan_loss_names_the_step_and_the_term(tmp_path, monkeypatch, capsys):
    """Before: 'Out of range float values are not JSON compliant' from the run log."""
    from mgtr_ref.model.mgtr import MGTR

    real = MGTR.loss
    calls = []

    def poisoned(self, batch):
        parts = real(self, batch)
        calls.append(1)
        if len(calls) == 2:
            parts = {**parts, "gmm": parts["gmm"] * float("nan")}
            parts["total"] = parts["total"] + parts["gmm"]
        return parts

    monkeypatch.setattr(MGTR, "loss", poisoned)
    assert main(["train", "--preset", "tiny", "--data",
                 "data_samples/handmade_intersection.tfrecord", "--out", str(tmp_path / "r"),
                 "--epochs", "2"]) == 2                  # tiny: one full batch per epoch
    err = capsys.readouterr().err
    assert "the training loss is nan at step 2 (epoch 2)" in err and "gmm = nan" in err


def test_resume_into_the_wrong_folder_fails_before_any_work(tmp_path, tiny_run, capsys,
                                                            monkeypatch):
    """Before: the mistake surfaced only after every scene was preprocessed."""
    import mgtr_ref.training.loop as loop

    def never(*args, **kwargs):
        raise AssertionError("preprocessing started")

    monkeypatch.setattr(loop, "prepare", never)
    data = "data_samples/handmade_intersection.tfrecord"
    (tmp_path / "empty").mkdir()
    assert main(["train", "--preset", "tiny", "--data", data, "--out", str(tmp_path / "empty"),
                 "--resume"]) == 2
    assert "does not exist (nothing to resume)" in capsys.readouterr().err
    assert main(["train", "--preset", "small", "--data", data, "--out", str(tiny_run),
                 "--resume"]) == 2
    assert "trained with another configuration" in capsys.readouterr().err


def test_simulate_refuses_a_split_name_that_is_a_path(capsys):
    with pytest.raises(SystemExit):
        main(["simulate", "--scenes", "1", "--split", "a/b", "--out", "x"])
    assert "must be letters, digits, _ and -" in capsys.readouterr().err


def test_torch_threads_follow_omp_num_threads(monkeypatch):
    import torch

    from mgtr_ref.runtime import configure_threads

    before = torch.get_num_threads()
    try:
        monkeypatch.setenv("OMP_NUM_THREADS", "1")
        assert configure_threads() == 1 == torch.get_num_threads()
        assert configure_threads(2) == 2                          # --threads wins
    finally:
        torch.set_num_threads(before)


# --- simulate's swap ----------------------------------------------------------------------

def test_a_kill_during_simulates_swap_is_refused_by_readers_and_completed_by_a_rerun(
        tmp_path, monkeypatch, capsys):
    """Before: a kill after the old manifest was removed left shards with no manifest, read
    by globbing, and a rerun refused the folder until files were deleted by hand."""
    import mgtr_ref.town.simulate as sim
    from mgtr_ref.io import read_scenarios
    from mgtr_ref.io.womd import scenario_files

    config = sim.SimulationConfig(scenes_per_town=2, scenes_per_shard=1)
    sim.simulate(tmp_path, 2, seed=0, split="test", config=config, progress=False)
    old = [s.scenario_id for f in scenario_files([tmp_path]) for s in read_scenarios(f)]
    real_replace, real_swap = os.replace, sim._swap_in

    def swap_killed_midway(*args):
        moved = []

        def replace(src, dst):          # the journal, then one shard; then the process dies
            if len(moved) == 2:
                raise SystemExit("killed")
            moved.append(dst)
            real_replace(src, dst)

        monkeypatch.setattr(os, "replace", replace)
        try:
            real_swap(*args)
        finally:
            monkeypatch.setattr(os, "replace", real_replace)

    monkeypatch.setattr(sim, "_swap_in", swap_killed_midway)
    with pytest.raises(SystemExit):
        sim.simulate(tmp_path, 2, seed=1, split="test", config=config, progress=False)
    monkeypatch.undo()
    assert sim.swap_journal(tmp_path, "test").exists()
    with pytest.raises(ValueError, match="stopped while it swapped in its split 'test'"):
        scenario_files([tmp_path])
    with pytest.warns(UserWarning, match="completed the swap of split 'test'"):
        sim.simulate(tmp_path, 2, seed=1, split="test", config=config, progress=False)
    new = [s.scenario_id for f in scenario_files([tmp_path]) for s in read_scenarios(f)]
    assert len(new) == 2 and not set(new) & set(old)
    assert not list(tmp_path.glob(".simulate-*"))


def test_ctrl_c_of_simulate_is_one_line_and_stops_its_workers(tmp_path):
    """Before: every worker printed a KeyboardInterrupt traceback of its own. Ctrl-C in a
    terminal reaches the whole process group, as os.killpg does here."""
    import signal
    import time

    out = tmp_path / "town"
    proc = subprocess.Popen([sys.executable, "-m", "mgtr_ref.cli", "simulate", "--scenes",
                             "400", "--scenes-per-town", "2", "--workers", "2", "--out",
                             str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    deadline = time.monotonic() + 120
    while not any(out.glob(".simulate-train-*.part")):        # the split has begun
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.2)
    time.sleep(3.0)                                               # towns in the workers
    assert proc.poll() is None
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "mgtr-ref simulate: interrupted" in err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert not list(out.glob(".simulate-*"))                # the temporary split is gone


def test_merge_lidar_refuses_labels_that_do_not_match_the_points(tmp_path, town_scene, capsys):
    """Before: the merge exited 0 and wrote a file that info then refused."""
    from mgtr_ref.io import encode_scenario
    from mgtr_ref.io.tfrecord import TFRecordWriter
    from mgtr_ref.io.womd_lidar import split_record
    from mgtr_ref.io.womd_schema import ScenarioProto

    motion, lidar = split_record(encode_scenario(town_scene))
    bad = ScenarioProto.FromString(lidar)
    bad.mgtr_lidar_sweep.labels = bad.mgtr_lidar_sweep.labels[:-1]
    bad.mgtr_lidar_sweep.num_points -= 1
    with TFRecordWriter(tmp_path / "motion.tfrecord") as writer:
        writer.write(motion)
    with TFRecordWriter(tmp_path / "lidar.tfrecord") as writer:
        writer.write(bad.SerializeToString())
    assert main(["merge-lidar", "--motion", str(tmp_path / "motion.tfrecord"), "--lidar",
                 str(tmp_path / "lidar.tfrecord"), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "lidar.tfrecord" in err and "record 0" in err and "labels in mgtr_lidar_sweep" in err
    assert not (tmp_path / "out" / "motion.tfrecord").exists()


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="no /dev/full on this system")
def test_printing_to_a_full_standard_output_is_one_line():
    with open("/dev/full", "w") as full:
        done = subprocess.run([sys.executable, "-m", "mgtr_ref.cli", "info",
                               "data_samples/handmade_intersection.tfrecord"],
                              stdout=full, stderr=subprocess.PIPE, text=True)
    assert done.returncode == 2
    assert done.stderr.strip() == "mgtr-ref info: error: writing: No space left on device"


TOWN_FILE = "data_samples/town/samples.tfrecord-00000-of-00001"
FOLDER_OUTPUTS = {      # command -> (argv with {out} the folder output, the flag named)
    "train": (["train", "--preset", "tiny", "--data", TOWN_FILE, "--epochs", "1", "--out",
               "{out}"], "--out"),
    "train --cache": (["train", "--preset", "tiny", "--data", TOWN_FILE, "--epochs", "1",
                       "--out", "{tmp}/run", "--cache", "{out}"], "--cache"),
    "preprocess": (["preprocess", "--preset", "tiny", "--data", TOWN_FILE, "--cache", "{out}"],
                   "--cache"),
    "simulate": (["simulate", "--scenes", "1", "--out", "{out}"], ""),
    "ablation": (["ablation", "--protocol", "quick", "--out", "{out}"], ""),
    "demo": (["demo", "--data", TOWN_FILE, "--out", "{out}"], ""),
    "predict --png": (["predict", "--checkpoint", "pretrained", "--data", TOWN_FILE, "--out",
                       "{tmp}/p.npz", "--png", "{out}"], "--png"),
    "split-lidar": (["split-lidar", "--data", TOWN_FILE, "--out", "{out}"], "--out"),
    "merge-lidar": (["merge-lidar", "--motion", TOWN_FILE, "--lidar", TOWN_FILE, "--out",
                     "{out}"], "--out"),
}


@pytest.mark.parametrize("command", sorted(FOLDER_OUTPUTS))
def test_every_folder_output_that_names_a_file_is_one_line(command, tmp_path, capsys):
    """Before: FileExistsError tracebacks (simulate, demo, ablation), then 'afile/abfbf2eb3ea6:
    Not a directory' (preprocess, train --cache) and 'afile/motion: Not a directory'
    (split-lidar). A folder output naming an existing file is refused with the flag and the
    file named, before any work, and the file is left as it was."""
    argv, flag = FOLDER_OUTPUTS[command]
    victim = tmp_path / "a-file"
    victim.write_bytes(b"not a folder")
    argv = [a.format(out=victim, tmp=tmp_path) for a in argv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    errors = [line for line in err.splitlines() if line.startswith("mgtr-ref")]
    assert "Traceback" not in err and len(errors) == 1, err
    assert f"{flag} {victim}: exists and is not a folder".strip() in errors[0], err
    assert victim.read_bytes() == b"not a folder"


@pytest.mark.parametrize("command", ["train", "simulate", "demo", "split-lidar", "ablation"])
def test_a_read_only_file_system_is_one_line(command, tmp_path, monkeypatch, capsys):
    """A folder output on a read-only file system (mkdir fails with EROFS, as it does there
    even for root) is one line naming the folder, exit status 2."""
    import errno

    def read_only(self, *args, **kwargs):
        raise OSError(errno.EROFS, "Read-only file system", str(self))

    monkeypatch.setattr(Path, "mkdir", read_only)
    argv, _ = FOLDER_OUTPUTS[command]
    out = tmp_path / "out"
    assert main([a.format(out=out, tmp=tmp_path) for a in argv]) == 2
    err = capsys.readouterr().err
    errors = [line for line in err.splitlines() if line.startswith("mgtr-ref")]
    assert "Traceback" not in err and len(errors) == 1, err
    assert f"error: {out}" in errors[0] and errors[0].endswith(": Read-only file system"), err
    assert not out.exists()
