"""The second hardening pass: nothing written outside the output, nothing replaced that is not
ours, writers that do not tear each other's files, inputs refused where a cast would change
them. Each test reproduces a defect found by trying the commands as a careless user or an
attacker would, and failed before its fix."""
import multiprocessing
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
