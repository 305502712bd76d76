"""Data-parallel training (mgtr_ref.distributed): two CPU processes (gloo) compute the
gradient of one process, and torchrun trains one run with them."""
import json
import os
import socket
import subprocess
import sys

import numpy as np
import torch
import torch.multiprocessing as mp

from mgtr_ref.distributed import Group
from mgtr_ref.inputs.sample import collate, scene_samples
from mgtr_ref.model.mgtr import MGTR, tiny
from mgtr_ref.training import _LossOf, load_checkpoint, predict_scenarios, read_all

SAMPLES = "data_samples/handmade_intersection.tfrecord"
BATCH = np.arange(5)             # an odd batch: shards of 3 and 2 samples


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _model_and_samples():
    config = tiny()
    samples = [s for scene in read_all([SAMPLES]) for s in scene_samples(scene, config.inputs)]
    torch.manual_seed(0)
    goals = np.random.default_rng(0).normal(size=(3, config.decoder.num_goals, 2)) * 20
    return MGTR(config, goals.astype(np.float32)), samples, config


def _gradients(module, batch, weight: float) -> dict[str, torch.Tensor]:
    module.zero_grad()
    (module(batch)["total"] * weight).backward()
    return {n: p.grad.clone() for n, p in module.named_parameters() if p.grad is not None}


def _rank_main(rank: int, port: int, out: str) -> None:
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port), WORLD_SIZE="2",
                      RANK=str(rank), LOCAL_RANK=str(rank))
    torch.set_num_threads(1)
    group = Group.from_environment("cpu")
    model, samples, config = _model_and_samples()
    ddp = torch.nn.parallel.DistributedDataParallel(_LossOf(model))
    batch = collate([samples[i] for i in group.shard(BATCH)], config.inputs)
    grads = _gradients(ddp, batch, group.local_weight(BATCH))
    if group.main:
        torch.save(grads, out)
    # Both processes done with gloo before either tears it down: a process that exits while
    # the other still talks to it aborted once ("terminate called without an active exception").
    torch.distributed.barrier()
    torch.distributed.destroy_process_group()


def test_two_processes_with_half_batches_give_the_gradient_of_one_with_the_whole(tmp_path):
    """DDP's average of the two shards' weighted losses (3 and 2 samples) equals the
    gradient of the mean over all 5 in one process: to 1e-5 of each tensor's largest
    element, or 1e-5 where that is below 1 (the sums run in another order, and gradients
    that are 0 in exact arithmetic, such as the key biases, which cancel in the softmax,
    are rounding noise of 1e-7)."""
    out = str(tmp_path / "grads.pt")
    mp.spawn(_rank_main, args=(_free_port(), out), nprocs=2, join=True)
    model, samples, config = _model_and_samples()
    single = _gradients(_LossOf(model), collate([samples[i] for i in BATCH], config.inputs),
                        1.0)
    shared = torch.load(out, weights_only=True)
    assert shared.keys() == {f"module.{n}" for n in single}
    for name, g in single.items():
        torch.testing.assert_close(shared[f"module.{name}"], g, rtol=1e-5,
                                   atol=1e-5 * max(g.abs().max().item(), 1.0))


def test_torchrun_trains_one_run_written_by_rank_0(tmp_path):
    """torchrun with 2 processes: one run directory, one metrics line per epoch, validation
    scored once, and the run of one process: the same epoch loss (to 1e-5) and predictions
    to 1 mm after three steps. (Not the same weights: the key biases, whose gradient is 0 in
    exact arithmetic, take AdamW steps of rounding noise, which change no output.)"""
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node=2",
           "--master_port", str(_free_port()), "-m", "mgtr_ref.cli", "train", "--preset",
           "tiny", "--data", SAMPLES, "--val", SAMPLES, "--val-scenes", "2", "--epochs", "1",
           "--precision", "fp32"]
    done = subprocess.run(cmd + ["--out", str(tmp_path / "two")], capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.count("trained 1 epoch(s)") == 1                 # printed by rank 0
    one = subprocess.run([sys.executable, "-m", "mgtr_ref.cli", *cmd[8:],
                          "--out", str(tmp_path / "one")], capture_output=True, text=True,
                         timeout=300)
    assert one.returncode == 0, one.stderr[-2000:]
    logs = {name: [json.loads(x) for x in (tmp_path / name / "metrics.jsonl").read_text()
                   .splitlines()] for name in ("one", "two")}
    assert [x["epoch"] for x in logs["two"]] == [1] and "val" in logs["two"][0]
    np.testing.assert_allclose(logs["two"][0]["loss"]["total"], logs["one"][0]["loss"]["total"],
                               rtol=1e-5)
    scenes = read_all([SAMPLES])
    two = predict_scenarios(load_checkpoint(tmp_path / "two" / "last.pt"), scenes)
    one = predict_scenarios(load_checkpoint(tmp_path / "one" / "last.pt"), scenes)
    np.testing.assert_allclose(two.trajectory, one.trajectory, atol=1e-3)
    state = torch.load(tmp_path / "two" / "last.pt", weights_only=True)
    assert len(state["rng_torch_ranks"]) == 2
