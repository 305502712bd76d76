"""A training run's checkpoints: written atomically, read back weights-only.

``save_checkpoint`` writes the weights, the config, the goals and the history, the epochs done
and asked for (``finished`` says whether the run reached them) and, for ``last.pt``, what a
resumed run needs: the optimiser, the step, the torch RNG states and the epoch's running loss
sums, so that ``train --resume`` continues with bit-identical weights on the CPU.
``load_checkpoint`` builds the model of a checkpoint (or of the shipped weights,
``"pretrained"``), refusing pickled objects; ``resume_state`` reads the rest of a ``last.pt``.
Every checkpoint holds the SHA-256 of its contents (``content_sha256``: every tensor's bytes
and every other value, in key order), checked on loading, so that a flipped bit in the weights
or the optimiser state is an error instead of a silently different model.
``export_weights`` writes a finished run's model without its optimiser, for shipping
(``mgtr_ref.model.pretrained``).

Taught in notebook 09 (``notebooks/09_gmm_losses_nms.ipynb``).

Deviations from the paper: none (the paper does not describe checkpoints).
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

import torch

from mgtr_ref.model.mgtr import MGTR, MGTRConfig
from mgtr_ref.model.pretrained import WEIGHTS, checkpoint_path
from mgtr_ref.utils import atomic_file

RUN_FILES = ("last.pt", "best.pt", "metrics.jsonl",  # what a fresh run replaces
             "test_predictions.npz", "test_metrics.json")
RUN_DIRS = ("tensorboard",)                         # and these folders, with their files


def save_checkpoint(path: Path, model: MGTR, history: list[dict], epoch: int,
                    epochs: int | None = None, extra: dict | None = None) -> None:
    """Weights, config, goals and history, written atomically (weights-only loadable), with
    the epochs done and asked for: ``finished`` says whether the run reached them. ``extra``:
    what a resumed run needs (optimiser, RNG states, step)."""
    epochs = epoch if epochs is None else epochs
    state = {"state_dict": model.state_dict(), "config": model.config.to_dict(),
             "goals": model.decoder.goals.cpu(), "history": history, "epoch": epoch,
             "epochs": epochs, "finished": epoch >= epochs, **(extra or {})}
    state[DIGEST] = content_sha256(state)
    with atomic_file(path) as fh:
        torch.save(state, fh)


DIGEST = "content_sha256"


def content_sha256(state: dict) -> str:
    """SHA-256 of a checkpoint's contents but its digest: each tensor's dtype, shape and
    bytes, and every other value's ``repr``, by key in sorted order."""
    digest = hashlib.sha256()

    def visit(value, key: str) -> None:
        digest.update(key.encode())
        if isinstance(value, torch.Tensor):
            flat = value.detach().cpu().contiguous().reshape(-1)
            digest.update(f"{flat.dtype}{tuple(value.shape)}".encode())
            digest.update(flat.view(torch.uint8).numpy().tobytes())
        elif isinstance(value, dict):
            for k in sorted(value, key=str):
                visit(value[k], f"{key}/{k}")
        elif isinstance(value, (list, tuple)):
            for i, v in enumerate(value):
                visit(v, f"{key}[{i}]")
        else:
            digest.update(repr(value).encode())

    visit({k: v for k, v in state.items() if k != DIGEST}, "")
    return digest.hexdigest()


def _read(path: Path, device, flag: str = "", mmap: bool = False) -> dict:
    """A checkpoint's dict, loaded weights-only, its digest checked where it has one."""
    prefix = f"{flag}: " if flag else ""
    try:  # mmap: tensors are mapped from the file, so a crafted size cannot allocate memory
        state = torch.load(path, map_location=device, weights_only=True, mmap=mmap)
    except Exception as exc:  # noqa: BLE001 (torch raises several kinds: pickle, EOF, zip)
        raise ValueError(f"{prefix}{path}: not a weights-only MGTR checkpoint "
                         f"({type(exc).__name__}: {str(exc)[:200]})") from None
    if not isinstance(state, dict):
        raise ValueError(f"{prefix}{path}: holds a {type(state).__name__}, not an MGTR "
                         "checkpoint (a dict with the weights, config and goals)")
    if DIGEST in state and state[DIGEST] != content_sha256(state):
        raise ValueError(f"{prefix}{path}: its contents do not match the SHA-256 written with "
                         "them (a damaged copy: a flipped bit, a bad disk?)")
    return state


def load_checkpoint(path, device: str = "cpu") -> MGTR:
    """The model of a checkpoint written by ``train`` (refuses pickled objects and damaged
    contents); ``"pretrained"``: the shipped weights (``mgtr_ref.model.pretrained``)."""
    path = checkpoint_path(path)
    state = _read(path, device, mmap=True)
    try:
        model = MGTR(MGTRConfig.from_dict(state["config"]), state["goals"])
        model.load_state_dict(state["state_dict"])
    except (KeyError, TypeError, RuntimeError, ValueError, AssertionError) as exc:
        raise ValueError(f"{path}: not an MGTR checkpoint of this version of mgtr_ref "
                         f"({type(exc).__name__}: {str(exc)[:200]})") from exc
    model.history = state.get("history", [])
    model.checkpoint_info = {"epoch": state.get("epoch"), "epochs": state.get("epochs"),
                             "finished": state.get("finished", True)}
    return model.to(device).eval()


def resume_state(path: Path, device, config: MGTRConfig) -> dict:
    """Everything of ``last.pt`` a resumed run restores, checked: it exists, loads
    weights-only, holds the optimiser, step and RNG states, and was trained with ``config``.
    Errors name the file and say what is wrong."""
    if not path.exists():
        raise ValueError(f"--resume: {path} does not exist (nothing to resume)")
    state = _read(path, device, "--resume")
    try:
        for key in ("state_dict", "goals", "optimizer", "rng_torch", "rng_cuda", "history",
                    "epoch", "step", "step_in_epoch", "best_mAP", "epoch_sums",
                    "epoch_count", "config"):
            state[key]                                   # noqa: B018 (KeyError if missing)
        same = MGTRConfig.from_dict(state["config"]) == config
    except (KeyError, RuntimeError, ValueError, OSError, TypeError) as exc:
        raise ValueError(f"--resume: {path} is not a resumable checkpoint of this run "
                         f"({type(exc).__name__}: {str(exc)[:200]})") from exc
    if not same:
        raise ValueError(f"--resume: {path} was trained with another configuration")
    return state


def export_weights(run_checkpoint, about: dict, out: Path = WEIGHTS) -> Path:
    """Write ``out`` (weights, config, goals, history; no optimiser) from a finished run's
    checkpoint, and ``out.json`` with ``about`` plus the weights' SHA-256."""
    model = load_checkpoint(run_checkpoint)
    info = model.checkpoint_info
    if not info["finished"]:
        raise ValueError(f"{run_checkpoint}: an unfinished run (epoch {info['epoch']} of "
                         f"{info['epochs']}) is not exported")
    out = Path(out)
    save_checkpoint(out, model, model.history, info["epoch"], info["epochs"])
    digest = hashlib.sha256(out.read_bytes()).hexdigest()
    with atomic_file(out.with_name(out.name + ".json")) as fh:
        fh.write((json.dumps({**about, "sha256": digest}, indent=1) + "\n").encode())
    return out
