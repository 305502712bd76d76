"""The command line against its user's mistakes: bad counts and devices are refused with a
message naming the flag, and no output may replace one of the command's inputs."""
import hashlib
import os
import json
import shutil
import signal
import time
from pathlib import Path

import numpy as np
import pytest

from mgtr_ref.cli import main

SAMPLES = "data_samples/handmade_intersection.tfrecord"


def _run(argv, capsys) -> tuple[int, str]:
    try:
        code = main(argv)
    except SystemExit as stop:                       # argparse refuses a flag's value
        code = stop.code
    return code, capsys.readouterr().err


def _md5(path) -> str:
    return hashlib.md5(open(path, "rb").read()).hexdigest()


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A copy of the samples, a 1-epoch tiny checkpoint and its predictions."""
    root = tmp_path_factory.mktemp("cli")
    data = root / "scenes.tfrecord"
    shutil.copy(SAMPLES, data)
    assert main(["train", "--preset", "tiny", "--data", str(data), "--out", str(root / "run"),
                 "--epochs", "1", "--precision", "fp32"]) == 0
    checkpoint = root / "run" / "last.pt"
    predictions = root / "p.npz"
    assert main(["predict", "--checkpoint", str(checkpoint), "--data", str(data),
                 "--out", str(predictions), "--precision", "fp32"]) == 0
    return root, data, checkpoint, predictions


BAD_FLAGS = [
    (["train", "--preset", "tiny", "--data", "{data}", "--out", "{root}/x", "--epochs", "0"],
     "--epochs: must be a positive integer, got 0"),
    (["train", "--preset", "tiny", "--data", "{data}", "--out", "{root}/x", "--epochs", "-1"],
     "--epochs: must be a positive integer, got -1"),
    (["train", "--preset", "tiny", "--data", "{data}", "--out", "{root}/x", "--device", "gpu"],
     "--device 'gpu': expected cpu, cuda or cuda:N"),
    (["goals", "--data", "{data}", "--k", "0", "--out", "{root}/g.npz"],
     "--k: must be a positive integer, got 0"),
    (["lidar-pretrain", "--train", "{data}", "--val", "{data}", "--out", "{root}/x.pt",
      "--batch", "-2"], "--batch: must be a positive integer, got -2"),
    (["lidar-pretrain", "--train", "{data}", "--val", "{data}", "--out", "{root}/x.pt",
      "--batch", "0"], "--batch: must be a positive integer, got 0"),
    (["lidar-pretrain", "--train", "{data}", "--val", "{data}", "--out", "{root}/x.pt",
      "--lr", "0"], "--lr: must be a positive number, got 0"),
    (["simulate", "--scenes", "0", "--out", "{root}/s"],
     "--scenes: must be a positive integer, got 0"),
    (["simulate", "--workers", "0", "--out", "{root}/s"],
     "--workers: must be a positive integer, got 0"),
    (["show", "{data}", "--out", "{root}/x.png", "--step", "-1"],
     "--step -1: scenario handmade_0000 has steps 0 to 90"),
    (["show", "{data}", "--out", "{root}/x.png", "--step", "91"],
     "--step 91: scenario handmade_0000 has steps 0 to 90"),
]


@pytest.mark.parametrize("argv, message", BAD_FLAGS, ids=[" ".join(a[:1] + a[-2:])
                                                           for a, _ in BAD_FLAGS])
def test_bad_flags_are_refused_with_the_flag_named(run, capsys, argv, message):
    root, data, _, _ = run
    argv = [a.format(root=root, data=data) for a in argv]
    code, err = _run(argv, capsys)
    assert code == 2 and message in err, err
    assert not (root / "x").exists() and not (root / "s").exists()     # nothing was written


OVERWRITES = [
    (["predict", "--checkpoint", "{checkpoint}", "--data", "{data}", "--out", "{data}"],
     "data", "--out {data} is the same file as --data {data}"),
    (["predict", "--checkpoint", "{checkpoint}", "--data", "{data}", "--out", "{checkpoint}"],
     "checkpoint", "is the same file as --checkpoint"),
    (["submit", "--predictions", "{predictions}", "--account", "a", "--method", "m",
      "--out", "{predictions}"], "predictions", "is the same file as --predictions"),
    (["lidar-pretrain", "--train", "{data}", "--val", "{root}/other.tfrecord",
      "--out", "{data}"], "data", "is the same file as --train"),
    (["goals", "--data", "{data}", "--out", "{data}"], "data", "is the same file as --data"),
    (["show", "{data}", "--out", "{data}"], "data", "is the same file as FILE"),
]


@pytest.mark.parametrize("argv, victim, message", OVERWRITES,
                         ids=[a[0] + " " + v for a, v, _ in OVERWRITES])
def test_an_output_never_replaces_an_input(run, capsys, argv, victim, message):
    root, data, checkpoint, predictions = run
    shutil.copy(data, root / "other.tfrecord")
    paths = {"root": root, "data": data, "checkpoint": checkpoint, "predictions": predictions}
    before = _md5(paths[victim])
    code, err = _run([a.format(**paths) for a in argv], capsys)
    assert code == 2 and message.format(**paths) in err, err
    assert _md5(paths[victim]) == before                                  # the input is intact


def test_predict_refuses_a_picture_that_would_replace_an_input(run, capsys, tmp_path):
    root, data, checkpoint, _ = run
    named_like_a_picture = tmp_path / "handmade_0000.png"
    shutil.copy(data, named_like_a_picture)
    before = _md5(named_like_a_picture)
    code, err = _run(["predict", "--checkpoint", str(checkpoint), "--data",
                      str(named_like_a_picture), "--out", str(tmp_path / "p.npz"),
                      "--png", str(tmp_path)], capsys)
    assert code == 2 and "--png" in err and "same file as --data" in err
    assert _md5(named_like_a_picture) == before and not (tmp_path / "p.npz").exists()


def test_evaluate_json_is_strict_json(run, capsys):
    root, data, _, predictions = run
    assert main(["evaluate", "--predictions", str(predictions), "--data", str(data),
                 "--json"]) == 0
    text = capsys.readouterr().out

    def refuse(constant):
        raise AssertionError(f"not JSON: {constant}")

    parsed = json.loads(text, parse_constant=refuse)
    assert set(parsed) >= {"minADE", "mAP", "average"}


def test_finite_json_turns_non_finite_numbers_into_null():
    from mgtr_ref.cli_checks import finite_json

    assert json.loads(finite_json({"a": float("inf"), "b": [1.0, float("nan")]})) == {
        "a": None, "b": [1.0, None]}


def _with_nan(tmp_path, where: str):
    import copy

    from mgtr_ref.io import read_scenarios, write_scenarios

    scenes = read_scenarios(SAMPLES)
    bad = copy.deepcopy(scenes[1])
    if where == "valid state":
        bad.tracks.states[3, 10, 7] = float("nan")                     # vx of a valid step
        assert bad.tracks.valid[3, 10]
    elif where == "invalid state":
        t = np.flatnonzero(~bad.tracks.valid[0])
        if len(t) == 0:
            bad.tracks.valid[0, 0] = False
            t = np.array([0])
        bad.tracks.states[0, t[0], 0] = float("nan")
    elif where == "lidar":
        bad.lidar.points[5, 2] = float("inf")
    else:
        bad.map_features[2].polyline[0, 0] = float("nan")
    path = tmp_path / f"{where.replace(' ', '_')}.tfrecord"
    write_scenarios(path, [scenes[0], bad, scenes[2]])
    return path


@pytest.mark.parametrize("where, field", [
    ("valid state", "field 'tracks[3] (id"),
    ("lidar", "field 'lidar.points[5, 2]'"),
    ("map", "field 'map_features[2]"),
])
def test_non_finite_data_is_named_by_file_record_and_field(tmp_path, capsys, where, field):
    path = _with_nan(tmp_path, where)
    code, err = _run(["info", str(path)], capsys)
    assert code == 2 and str(path) in err and "record 1" in err and field in err, err
    if where == "valid state":
        assert "states[10].vx" in err
    code, err = _run(["info", str(path), "--skip-corrupt"], capsys)
    assert code == 0 and "skipped 1 corrupt record" in err


def test_nan_at_an_invalid_step_is_padding_and_allowed(tmp_path, capsys):
    path = _with_nan(tmp_path, "invalid state")
    assert main(["info", str(path)]) == 0


@pytest.mark.parametrize("goals, message", [
    ("nan", "is not finite"), ("wrong_k", "goals per type, the --preset tiny model needs K = 8"),
])
def test_bad_goals_files_are_refused_before_training(run, capsys, tmp_path, goals, message):
    root, data, _, _ = run
    values = np.random.default_rng(0).normal(size=(3, 8 if goals == "nan" else 5, 2))
    if goals == "nan":
        values[1, 3, 0] = np.nan
    path = tmp_path / "goals.npz"
    np.savez(path, goals=values.astype(np.float32))
    code, err = _run(["train", "--preset", "tiny", "--data", str(data), "--goals", str(path),
                      "--out", str(tmp_path / "run")], capsys)
    assert code == 2 and str(path) in err and message in err, err
    assert not (tmp_path / "run" / "last.pt").exists()


@pytest.mark.parametrize("content", ["empty", "truncated", "text", "other_tensors"])
def test_unreadable_checkpoints_are_named(run, capsys, tmp_path, content):
    import torch

    root, data, checkpoint, _ = run
    bad = tmp_path / "bad.pt"
    raw = checkpoint.read_bytes()
    if content == "other_tensors":
        torch.save({"weights": torch.zeros(3)}, bad)
    else:
        bad.write_bytes({"empty": b"", "truncated": raw[: len(raw) // 2],
                         "text": b"not a checkpoint\n"}[content])
    code, err = _run(["predict", "--checkpoint", str(bad), "--data", str(data),
                      "--out", str(tmp_path / "p.npz")], capsys)
    assert code == 2 and str(bad) in err and "checkpoint" in err, err
    assert not (tmp_path / "p.npz").exists()


@pytest.mark.parametrize("content", ["empty", "truncated", "huge_header", "deflate_bomb"])
def test_unreadable_npz_files_are_named(run, capsys, tmp_path, content):
    import io
    import struct
    import zipfile

    root, data, _, predictions = run
    bad = tmp_path / "bad.npz"
    if content == "deflate_bomb":           # a compressed member claiming 4 GB from ~100 B
        with zipfile.ZipFile(bad, "w", zipfile.ZIP_DEFLATED) as archive:
            archive.writestr("trajectory.npy", b"\0" * 10_000)
        raw = bytearray(bad.read_bytes())
        at = raw.index(b"PK\x01\x02") + 24                  # central directory: file size
        raw[at: at + 4] = struct.pack("<I", 0xF0000000)
        bad.write_bytes(bytes(raw))
    elif content == "huge_header":          # declares 8 PB of float64, holds 64 bytes
        header = io.BytesIO()
        np.lib.format.write_array_header_1_0(header, {"descr": "<f8", "fortran_order": False,
                                                      "shape": (10 ** 9, 10 ** 6)})
        with zipfile.ZipFile(bad, "w") as archive:
            archive.writestr("trajectory.npy", header.getvalue() + b"\0" * 64)
    else:
        raw = predictions.read_bytes()
        bad.write_bytes(b"" if content == "empty" else raw[: len(raw) // 2])
    code, err = _run(["evaluate", "--predictions", str(bad), "--data", str(data)], capsys)
    assert code == 2 and str(bad) in err and "cannot read as .npz" in err, err
    if content == "deflate_bomb":
        assert "claims 4,026,531,840 bytes" in err, err


def test_a_closed_pipe_stops_quietly(tmp_path):
    """``mgtr-ref info FILE | head -1``: no BrokenPipeError traceback."""
    import subprocess
    import sys

    big = tmp_path / "many.tfrecord"
    big.write_bytes(open(SAMPLES, "rb").read() * 20)                    # 60 scenes
    proc = subprocess.run(f"'{sys.executable}' -m mgtr_ref.cli info '{big}' | head -1",
                          shell=True, capture_output=True, text=True, timeout=120)
    assert proc.stdout.startswith("scenario handmade_0000")
    assert "Traceback" not in proc.stderr and "BrokenPipe" not in proc.stderr, proc.stderr


def test_an_inconsistent_tf_example_is_a_named_corrupt_record(tmp_path, capsys):
    """A tf.Example whose columns do not fit together is a corrupt record (named, skippable),
    not a reshape traceback."""
    from mgtr_ref.io.tfrecord import TFRecordWriter
    from mgtr_ref.io.womd_schema import ExampleProto

    example = ExampleProto()
    feature = example.features.feature
    feature["state/id"].float_list.value.extend([1.0, 2.0, 3.0])
    feature["state/current/x"].float_list.value.extend([0.0, 0.0, 0.0])
    for part, n in (("past", 7), ("current", 3), ("future", 240)):  # past: 7 for 3 agents
        feature[f"state/{part}/valid"].int64_list.value.extend([1] * n)
    path = tmp_path / "odd.tfrecord"
    with TFRecordWriter(path) as writer:
        writer.write(example.SerializeToString())
    code, err = _run(["info", str(path)], capsys)
    assert code == 2 and "record 0" in err and "inconsistent fields" in err, err
    code, err = _run(["info", str(path), "--skip-corrupt"], capsys)
    assert code == 0 and "skipped 1 corrupt record" in err


def test_outputs_are_checked_before_the_work(run, capsys, tmp_path):
    root, data, checkpoint, predictions = run
    cases = [
        (["predict", "--checkpoint", str(checkpoint), "--data", str(data), "--out",
          str(tmp_path / "missing" / "p.npz")], "the folder"),
        (["show", str(data), "--out", str(tmp_path)], "is a directory"),
        (["submit", "--predictions", str(predictions), "--account", "a", "--method", "m",
          "--out", str(tmp_path / "no" / "s.bin")], "does not exist"),
    ]
    for argv, message in cases:
        code, err = _run(argv, capsys)
        assert code == 2 and message in err, (argv, err)


def test_goals_are_written_to_exactly_the_path_given(run, capsys, tmp_path):
    root, data, _, _ = run
    with pytest.warns(UserWarning, match="filling"):      # 3 pedestrians, 3 cyclists: K = 4
        assert main(["goals", "--data", str(data), "--k", "4", "--out", str(tmp_path / "g")]) == 0
    out = capsys.readouterr()
    assert (tmp_path / "g").exists() and not (tmp_path / "g.npz").exists()
    assert f"wrote {tmp_path / 'g'}:" in out.out


def test_a_killed_write_leaves_no_file_that_is_read(tmp_path):
    """A write killed midway leaves only a hidden .part file, which the next write of the
    same file removes (its writer's process is gone) and no directory reader reads."""
    import subprocess
    import sys

    from mgtr_ref.io import read_scenarios, write_scenarios
    from mgtr_ref.lidar_net.pretrain import tfrecords

    scenes = read_scenarios(SAMPLES)
    killed = subprocess.Popen([sys.executable, "-c", "pass"])
    killed.wait()
    stale = tmp_path / f".scenes.tfrecord.{killed.pid}-abc123.part"
    stale.write_bytes(open(SAMPLES, "rb").read()[:1000])              # as SIGKILL leaves it
    with pytest.raises(FileNotFoundError):
        tfrecords(tmp_path)                                             # nothing to read yet
    write_scenarios(tmp_path / "scenes.tfrecord", scenes)
    assert not stale.exists()
    assert [f.name for f in tfrecords(tmp_path)] == ["scenes.tfrecord"]


def _kill_when(proc, ready, timeout: float = 120.0) -> None:
    """SIGKILL ``proc`` as soon as ``ready()`` holds (fails if it never does)."""
    import signal
    import time

    deadline = time.monotonic() + timeout
    while not ready():
        assert proc.poll() is None, "the command ended before it could be killed"
        assert time.monotonic() < deadline, "the command never reached the point to kill"
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)


def _alive(pid: int) -> bool:
    """The process exists and is not a zombie."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(") ")[1][0] != "Z"
    except (OSError, IndexError):
        return False


def _cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process (Linux /proc), 0 once it is gone."""
    import os

    try:
        fields = Path(f"/proc/{pid}/stat").read_text().split(") ")[1].split()
    except (OSError, IndexError):
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _children(pid: int) -> set[int]:
    path = Path(f"/proc/{pid}/task/{pid}/children")
    return {int(p) for p in path.read_text().split()} if path.exists() else set()


def _assert_workers_end(workers: set[int], seconds: float = 20.0) -> None:
    """The worker processes of a killed command end by themselves (they notice within a
    second); any still alive after ``seconds`` are killed and the test fails."""
    deadline = time.monotonic() + seconds
    while any(_alive(p) for p in workers):
        if time.monotonic() > deadline:
            for p in workers:
                if _alive(p):
                    os.kill(p, signal.SIGKILL)
            pytest.fail(f"worker processes {workers} outlived their command by {seconds} s")
        time.sleep(0.2)


@pytest.mark.parametrize("moment", ["in_a_town", "after_a_shard"])
def test_sigkill_of_simulate_leaves_nothing_a_later_command_reads(tmp_path, moment):
    """Killed while a worker simulates a town, or after a shard is written, simulate leaves no
    split a reader takes, and its workers end within seconds (a worker holds both ends of the
    pool's pipes, so without a watch on its parent it waited for work forever)."""
    import subprocess
    import sys

    from mgtr_ref.lidar_net.pretrain import tfrecords

    out = tmp_path / "town"
    cmd = [sys.executable, "-m", "mgtr_ref.cli", "simulate", "--scenes", "6", "--seed", "5",
           "--split", "val", "--scenes-per-town", "2", "--workers", "1", "--out", str(out)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    workers: set[int] = set()

    def ready() -> bool:  # note the worker processes while waiting (Linux /proc)
        workers.update(_children(proc.pid))
        if moment == "in_a_town":    # past its imports: the worker is simulating
            return any(_cpu_seconds(p) >= 3.0 for p in workers)
        return any(out.glob(".simulate-val-*.part/val.tfrecord-*"))

    _kill_when(proc, ready)
    _assert_workers_end(workers)
    assert not (out / "manifest_val.json").exists()
    with pytest.raises(FileNotFoundError):
        tfrecords(out)                                   # the half-written split is invisible
    assert main(["simulate", "--scenes", "1", "--seed", "5", "--split", "val",
                 "--scenes-per-town", "1", "--workers", "1", "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["manifest_val.json",
                                                     "val.tfrecord-00000-of-00001"]


def test_sigkill_of_preprocess_leaves_no_worker_behind(tmp_path):
    """The sample cache's worker processes end with the command that started them."""
    import subprocess
    import sys

    cmd = [sys.executable, "-m", "mgtr_ref.cli", "preprocess", "--preset", "tiny", "--data",
           SAMPLES, "--cache", str(tmp_path / "cache"), "--workers", "1"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    workers: set[int] = set()

    def ready() -> bool:           # the pool's worker has written a scene's entry
        workers.update(_children(proc.pid))
        return any((tmp_path / "cache").glob("*/*.zip"))

    _kill_when(proc, ready)
    _assert_workers_end(workers)


def test_sigkill_of_train_keeps_a_whole_checkpoint(tmp_path):
    import subprocess
    import sys

    from mgtr_ref.training import load_checkpoint

    run_dir = tmp_path / "run"
    cmd = [sys.executable, "-m", "mgtr_ref.cli", "train", "--preset", "tiny", "--data",
           SAMPLES, "--out", str(run_dir), "--precision", "fp32"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _kill_when(proc, lambda: (run_dir / "last.pt").exists())
    model = load_checkpoint(run_dir / "last.pt")                 # complete and loadable
    assert model.history and model.history[-1]["epoch"] >= 1
    visible = [p for p in run_dir.rglob("*") if p.is_file() and not p.name.startswith(".")]
    for path in visible:                                               # no torn visible file
        if path.parent.name == "tensorboard":   # append-only, as metrics.jsonl: still readable
            assert path.name.startswith("events.out.tfevents."), path
        else:
            assert path.suffix in (".pt", ".npz", ".zip", ".json", ".jsonl"), path
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(run_dir / "tensorboard"))
    events.Reload()
    assert events.Scalars("train/loss/total")[0].step >= 1
    lines = (run_dir / "metrics.jsonl").read_text().splitlines()
    assert [json.loads(line)["epoch"] for line in lines[:1]] == [1]    # one line an epoch


def test_simulate_never_replaces_shards_it_did_not_write(tmp_path, capsys):
    """A folder of someone's own ``val.tfrecord-*`` shards (no simulate manifest) is refused."""
    own = tmp_path / "val.tfrecord-00000-of-00001"
    shutil.copy(SAMPLES, own)
    before = _md5(own)
    code, err = _run(["simulate", "--scenes", "1", "--split", "val", "--out", str(tmp_path)],
                     capsys)
    assert code == 2 and "no simulate manifest lists" in err, err
    assert _md5(own) == before and sorted(p.name for p in tmp_path.iterdir()) == [own.name]


def test_ctrl_c_stops_with_one_line(tmp_path):
    import signal
    import subprocess
    import sys

    run_dir = tmp_path / "run"
    cmd = [sys.executable, "-m", "mgtr_ref.cli", "train", "--preset", "tiny", "--data",
           SAMPLES, "--out", str(run_dir), "--precision", "fp32"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    import time

    deadline = time.monotonic() + 120
    while not (run_dir / "last.pt").exists():
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    err = proc.communicate(timeout=60)[1]
    assert proc.returncode == 130 and "mgtr-ref train: interrupted" in err
    assert "Traceback" not in err, err


def test_data_may_be_files_directories_or_glob_patterns(run, capsys, tmp_path):
    """--data takes a folder of shards (not its hidden or .part files) or a pattern; an
    input that names nothing is one line naming the flag."""
    root, data, checkpoint, _ = run
    shards = tmp_path / "shards"
    shards.mkdir()
    from mgtr_ref.io import read_scenarios, write_scenarios

    scenes = read_scenarios(data)
    write_scenarios(shards / "a.tfrecord-00000-of-00002", scenes[:2])
    write_scenarios(shards / "a.tfrecord-00001-of-00002", scenes[2:])
    for name in (".hidden.tfrecord", "c.tfrecord.part"):                  # never read
        shutil.copy(data, shards / name)
    for spec in (str(shards), str(shards / "a.tfrecord-*")):
        code, err = _run(["predict", "--checkpoint", str(checkpoint), "--data", spec, "--out",
                          str(tmp_path / "p.npz"), "--precision", "fp32"], capsys)
        assert code == 0 and "--data: 2 TFRecord file(s)" in err, err
        assert main(["evaluate", "--predictions", str(tmp_path / "p.npz"), "--data", spec,
                     "--json"]) == 0
        capsys.readouterr()
    for spec, message in ((str(tmp_path / "nothing"), "no such file or directory"),
                          (str(shards / "b*.tfrecord"), "no TFRecord files there")):
        code, err = _run(["evaluate", "--predictions", str(tmp_path / "p.npz"), "--data", spec],
                         capsys)
        assert code == 2 and f"--data {spec}: {message}" in err, err


def test_predict_warns_on_a_checkpoint_of_an_unfinished_run(run, capsys, tmp_path):
    """A run killed (or still going) at epoch 1 of 150 leaves a checkpoint that says so."""
    import torch

    from mgtr_ref.training.checkpoints import DIGEST, content_sha256

    root, data, checkpoint, _ = run
    state = torch.load(checkpoint, weights_only=True)
    assert state["finished"] and state["epoch"] == state["epochs"] == 1
    state.update(epochs=150, finished=False)
    state[DIGEST] = content_sha256(state)              # as train writes it
    partial = tmp_path / "partial.pt"
    torch.save(state, partial)
    code, err = _run(["predict", "--checkpoint", str(partial), "--data", str(data),
                      "--out", str(tmp_path / "p.npz"), "--precision", "fp32"], capsys)
    assert code == 0 and "is from an unfinished run (epoch 1 of 150)" in err, err
    code, err = _run(["predict", "--checkpoint", str(checkpoint), "--data", str(data),
                      "--out", str(tmp_path / "q.npz"), "--precision", "fp32"], capsys)
    assert code == 0 and "unfinished" not in err
