"""Where and how the model computes: CPU threads and numeric precision (not in the paper).

**Threads.** PyTorch's intra-op threads are set from the cores this process may actually use
(its CPU affinity, which containers and ``taskset`` restrict), not from the machine's count;
``configure_threads`` also warns when the system load says another heavy process shares those
cores: two processes that each run one OpenMP thread per core slow each other several-fold.

**Precision.** ``--precision fp32`` computes everything in float32. ``bf16`` runs the forward
pass under ``torch.autocast`` with bfloat16 (matrix products and attention in bf16; weights,
optimiser state, normalisation and the losses stay float32, ``MGTR.loss``). ``auto`` picks bf16
only where the hardware computes it natively: a CUDA GPU that supports it, or a CPU with
AVX512-BF16 or AMX (x86) or the ARMv8.6 BF16 extension (Apple M2 and later); elsewhere bf16
would be emulated and slower, so ``auto`` keeps fp32. ``resolve_precision`` says which and why.

**Determinism.** ``deterministic()`` is the context training runs in:
``torch.use_deterministic_algorithms`` (kernels that accumulate through indices add in a fixed
order), without torch's debugging aid that then also fills every new tensor with NaN before
its kernel writes it (``torch.utils.deterministic.fill_uninitialized_memory``): no code here
reads memory it did not write, so the fill only cost time (several thousand fills a step,
about 3 % of a ``small`` step).

Deviations from the paper: none (the paper trains on GPUs and does not state its precision).
"""
from __future__ import annotations

import contextlib
import os
import platform
import subprocess
import warnings
from dataclasses import dataclass

import torch

PRECISIONS = ("auto", "fp32", "bf16")


def available_cores() -> int:
    """Cores this process may run on (its affinity where the OS reports one)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # macOS and Windows have no sched_getaffinity
        return max(1, os.cpu_count() or 1)


def _omp_threads() -> int | None:
    """``OMP_NUM_THREADS`` as a positive int, or None where it is unset or not one."""
    value = os.environ.get("OMP_NUM_THREADS", "").strip()
    return int(value) if value.isdigit() and int(value) > 0 else None


def configure_threads(threads: int | None = None) -> int:
    """Set torch's intra-op threads: ``threads``, else ``OMP_NUM_THREADS`` where the user set
    it, else the available cores, shared out among the processes torchrun starts on this
    machine (``LOCAL_WORLD_SIZE``); warn if the cores are busy. Returns the number set."""
    n = threads or _omp_threads() or max(
        1, available_cores() // int(os.environ.get("LOCAL_WORLD_SIZE", "1")))
    torch.set_num_threads(n)
    try:
        load = os.getloadavg()[0]
    except (AttributeError, OSError):
        load = 0.0
    if load > available_cores() + 0.5:
        warnings.warn(f"system load {load:.1f} on {available_cores()} core(s): another heavy "
                      "process shares them, and this run will be several times slower",
                      RuntimeWarning, stacklevel=2)
    return n


@contextlib.contextmanager
def deterministic():
    """Deterministic kernels within, without the NaN fill of new tensors (module docstring);
    both settings are restored on leaving."""
    previous = (torch.are_deterministic_algorithms_enabled(),
                torch.utils.deterministic.fill_uninitialized_memory)
    torch.use_deterministic_algorithms(True)
    torch.utils.deterministic.fill_uninitialized_memory = False
    try:
        yield
    finally:
        torch.use_deterministic_algorithms(previous[0])
        torch.utils.deterministic.fill_uninitialized_memory = previous[1]


def _cpu_flags() -> set[str]:
    """The CPU's feature flags (Linux /proc/cpuinfo, macOS sysctl); empty if unknown."""
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith(("flags", "Features")):
                    return set(line.split(":", 1)[1].split())
    except OSError:
        pass
    if platform.system() == "Darwin":
        try:
            out = subprocess.run(["sysctl", "-n", "hw.optional.arm.FEAT_BF16"],
                                 capture_output=True, text=True, timeout=5).stdout.strip()
            return {"bf16"} if out == "1" else set()
        except (OSError, subprocess.SubprocessError):
            pass
    return set()


def native_bf16(device: str | torch.device) -> tuple[bool, str]:
    """Whether ``device`` computes bfloat16 natively, and the evidence in words."""
    device = torch.device(device)
    if device.type == "cuda":
        ok = torch.cuda.is_available() and torch.cuda.is_bf16_supported()
        return ok, f"CUDA device {'supports' if ok else 'does not support'} bf16"
    found = sorted(_cpu_flags() & {"avx512_bf16", "amx_bf16", "bf16"})
    if found:
        return True, f"CPU has {', '.join(found)}"
    return False, "CPU has no native bf16 (no AVX512-BF16, AMX or ARM BF16)"


@dataclass(frozen=True)
class Precision:
    """The resolved choice: ``dtype`` of autocast (None: fp32) and why."""

    name: str                 # "fp32" or "bf16"
    reason: str

    @property
    def autocast_dtype(self) -> torch.dtype | None:
        return torch.bfloat16 if self.name == "bf16" else None


def resolve_precision(precision: str, device: str | torch.device) -> Precision:
    """``auto`` / ``fp32`` / ``bf16`` -> the ``Precision`` to use on ``device`` (docstring)."""
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {PRECISIONS}, got {precision!r}")
    native, why = native_bf16(device)
    if precision == "fp32":
        return Precision("fp32", "asked for fp32")
    if precision == "bf16":
        return Precision("bf16", f"asked for bf16 ({why})")
    return Precision("bf16" if native else "fp32", f"auto: {why}")


def autocast(precision: Precision, device: str | torch.device):
    """The context that computes the forward pass in ``precision`` on ``device``."""
    dtype = precision.autocast_dtype
    if dtype is None:
        return contextlib.nullcontext()
    return torch.autocast(device_type=torch.device(device).type, dtype=dtype)
