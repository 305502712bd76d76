"""What a training epoch pays to load its batches, with and without the samples kept in memory
(``SampleDataset(keep_bytes=...)``, ``train --sample-memory``), side by side in one process.

    python benchmarks/sample_loading.py [--data DIR] [--scenes 400] [--preset small]
                                        [--cache DIR] [--epochs 2]

``--data``: a folder of ``train.tfrecord-*`` shards (e.g. the quick protocol's); default the
shipped sample town. Its first ``--scenes`` scenes are cached (``--cache``, default a temporary
folder; a warm one is reused), then each mode iterates a ``DataLoader`` over every sample in the
batches of ``epoch_batches`` for ``--epochs`` epochs, collating as ``train`` does, and prints
milliseconds per batch by epoch. Reading a sample from the cache (open the entry, check its
layout, inflate) is paid every epoch without keeping and in the first epoch only with it.

Run it alone: another process on the same cores slows every figure.
"""
from __future__ import annotations

import argparse
import functools
import tempfile
import time
from pathlib import Path

import torch
from torch.utils.data import DataLoader

from mgtr_ref.inputs.sample import collate
from mgtr_ref.inputs.sample_cache import SampleCache
from mgtr_ref.model.mgtr import PRESETS
from mgtr_ref.training.data import SampleDataset, epoch_batches, prepare, sample_bytes

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", type=Path, default=ROOT / "data_samples" / "town")
    ap.add_argument("--scenes", type=int, default=400)
    ap.add_argument("--preset", default="small", choices=sorted(PRESETS))
    ap.add_argument("--cache", type=Path)
    ap.add_argument("--epochs", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(1)
    config = PRESETS[args.preset]()
    files = sorted(args.data.glob("train.tfrecord-*")) or sorted(args.data.glob("*.tfrecord*"))
    with tempfile.TemporaryDirectory() as tmp:
        cache = SampleCache(args.cache or Path(tmp), config.inputs)
        entries, _, _ = prepare(files, cache, limit=args.scenes)
        plain = SampleDataset(entries)
        print(f"{len(entries)} scenes, {len(plain)} samples of {args.preset}, "
              f"{sample_bytes(plain[0]) / 1024:.0f} KiB each, batch {config.train.batch_size}")
        for name, keep in (("read every epoch", 0), ("kept in memory", 1 << 40)):
            data = SampleDataset(entries, keep)
            for epoch in range(args.epochs):
                loader = DataLoader(data, batch_sampler=epoch_batches(config, len(data), epoch),
                                    collate_fn=functools.partial(collate, config=config.inputs))
                tic = time.perf_counter()
                for _ in loader:
                    pass
                ms = (time.perf_counter() - tic) / len(loader) * 1000
                print(f"  {name:<17} epoch {epoch + 1}: {ms:6.1f} ms a batch")
            if keep:
                print(f"  kept: {data.kept_bytes / 2 ** 20:.0f} MiB")


if __name__ == "__main__":
    main()
