"""The Table III protocols: which data, which model, how long, which seeds.

A protocol fixes everything an ablation number depends on except the row and the seed:

==========  =====  ===  ======  =====  ======  =====  ======================================
protocol    train  val  test    model  epochs  seeds  for
==========  =====  ===  ======  =====  ======  =====  ======================================
``quick``   400    50   100     small  8       0      a class or a first look (~20 min, 2 cores)
``laptop``  1,200  100  500     small  6       0 1 2  the committed results (~2 h, 2 cores)
==========  =====  ===  ======  =====  ======  =====  ======================================

The times are for the runner's default, runs side by side (``mgtr_ref.ablation.runner``),
simulation and preprocessing included: ``quick`` from its measured epochs (49 s each, two runs
at a time), ``laptop`` projected from them; the committed ``laptop`` results took 185 min one
run after the other with the earlier runner.

Scenes come from the sample town (``mgtr-ref simulate``): the first ``train_scenes`` of the
``train`` split and the first ``test_scenes`` of the ``test`` split, whose towns never train
(seed ``data_seed``). The first ``val_scenes`` of the ``val`` split, towns that neither train
nor test, score every run after every epoch (``train --val``): the learning curves of
``mgtr_ref.ablation.curves``, which show whether a row trained to a plateau. They choose
nothing: the test scores are the last epoch's, never the best validation epoch's. The model
is ``PRESETS[preset]`` with its epochs replaced (``ablation --epochs`` moves the learning
rate's halving with them, so that its decayed tail keeps its length: ``Protocol.with_epochs``;
``decay_start_epoch`` records it), the Table III row applied
(``mgtr_ref.model.mgtr.ablation``) and the seed set (which draws the weights, the dropout and
the batch order; the data stay the same). Every run is scored on the test split
with the official metrics at its last epoch; there is no model selection on the test split.

**What the protocol model can see** (``benchmarks/protocol_reach.py``, 16 sample-town scenes,
medians over their 35 targets). Map reach is the farthest kept map token from the search centre
in the multi-granular rows (both granularities share Ñ_m; the baseline's coarse polylines reach
about 2.3 times as far); LiDAR→target is the share of targets whose own token receives LiDAR
information in the encoder, on path the share of LiDAR tokens within 3 m of the true path (both
for the LiDAR row / the motion-aware row); s/step is one training step of a batch of 16 on 2
threads, the median of 3 to 5 and noisy (448 / 64 measured slower than 512 / 64 in two rows).

=====  =====  ==  =============  =============  ==========  =========================
Ñ_m    Ñ_l    k   map reach (m)  LiDAR→target   on path     s/step, the four rows
=====  =====  ==  =============  =============  ==========  =========================
128    64     16  22.5 / 23.0    100 % / 80 %   40 / 39 %   0.27 0.21 0.27 0.22
384    128    16  52.5 / 49.6    100 % / 66 %   25 / 26 %   0.55 0.47 0.86 0.81
448    64     16  62.7 / 57.1    100 % / 60 %   40 / 39 %   0.53 0.51 0.90 0.82
512    64     16  70.5 / 62.6    100 % / 60 %   40 / 39 %   0.77 0.59 0.74 0.71
768    256    32  95.4 / 89.7    100 % / 80 %   15 / 17 %   1.33 1.12 2.90 2.93
=====  =====  ==  =============  =============  ==========  =========================

The protocols keep ``small``'s 128 / 64 / 16 (first line): every target's own token hears the
LiDAR in the LiDAR row and 40 % of its LiDAR tokens lie on the true path, but the map reaches
22.5 m, not 60. The cheapest budgets found that reach 60 m in every row (512 / 64 / 16) cost
about three times as much a step (2.7 to 3.2 by row), so a protocol with them would train about
a third as many seeds in the same hours, and in the motion-aware row fewer targets' tokens hear
the LiDAR (60 % against 80 %: more map tokens crowd the kNN); more LiDAR tokens reach farther
but put fewer of them on the path.
Whether the farther map is worth two thirds of the seeds is for the planner to say with the
powered protocol's numbers; until then a run can be made with any budget by
``benchmarks/protocol_variant.py --set inputs.num_map_tokens=512``.

Every run has ``threads`` torch threads (1), whatever machine or schedule runs it: CPU kernels
split their reductions by thread, so the same seed trained with 1 and with 2 threads ends
apart (after one epoch of ``small`` on the sample town, 236 of 270 weight tensors differ, by
up to 1.6e-4). With one thread per run the runner fills the cores with runs side by side,
which also finishes more runs per hour (``mgtr_ref.ablation.runner``).
``PAPER_TABLE_III`` holds the paper's numbers for comparison.

Taught in notebook 11 (``notebooks/11_ablation.ipynb``).

Deviations from the paper: the paper trains on 20 % of WOMD-LiDAR with the full model for 30
epochs and reports one run per row on the validation set; the protocols train a smaller model
briefly on simulated scenes, repeat each row over seeds and score held-out test towns
(``book/deviations.md``).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace

from mgtr_ref.model.mgtr import ABLATION_ROWS, PRESETS, MGTRConfig, ablation

ROW_TITLES = {"baseline": "Baseline", "multi_granular_map": "+ multi-granular map",
              "multi_granular_lidar": "+ multi-granular LiDAR",
              "motion_aware_search": "+ motion-aware context search"}

# Table III of the paper: mAP on the WOMD-LiDAR validation set, one run per row.
PAPER_TABLE_III = {
    "baseline": {"vehicle": 0.3860, "pedestrian": 0.3682, "cyclist": 0.2881, "average": 0.3474},
    "multi_granular_map": {"vehicle": 0.3895, "pedestrian": 0.3730, "cyclist": 0.2900,
                           "average": 0.3508},
    "multi_granular_lidar": {"vehicle": 0.3896, "pedestrian": 0.3820, "cyclist": 0.2997,
                             "average": 0.3571},
    "motion_aware_search": {"vehicle": 0.3919, "pedestrian": 0.3935, "cyclist": 0.3025,
                            "average": 0.3626},
}


@dataclass(frozen=True)
class Protocol:
    """One named way of running Table III (module docstring)."""

    name: str
    train_scenes: int
    test_scenes: int
    epochs: int
    seeds: tuple[int, ...]
    preset: str = "small"
    precision: str = "fp32"     # the small model runs faster in fp32 than under bf16 autocast
    data_seed: int = 0
    bootstrap_draws: int = 1000
    threads: int = 1            # torch threads of every run (see below): results depend on it
    val_scenes: int = 0         # validation scenes scored after every epoch (0: none)
    decay_start_epoch: int | None = None  # epoch the learning rate starts halving (None:
    #                                       the preset's; ``with_epochs`` moves it)

    def config(self, row: str, seed: int) -> MGTRConfig:
        """The model and training config of one run."""
        base = PRESETS[self.preset]()
        train = replace(base.train, epochs=self.epochs, seed=seed)
        if self.decay_start_epoch is not None:
            train = replace(train, decay_start_epoch=self.decay_start_epoch)
        return ablation(replace(base, train=train), row)

    def with_epochs(self, epochs: int | None, decay_start_epoch: int | None = None
                    ) -> "Protocol":
        """A copy trained for ``epochs`` whose learning rate keeps its decayed tail: the
        halving starts as many epochs before the end as it did (``small``'s 8 epochs halve
        from epoch 4, so 16 epochs halve from 12), unless ``decay_start_epoch`` says when.
        Only the number of epochs changed would leave ``quick`` at 16 epochs halving its rate
        12 times, its last 12 epochs learning almost nothing."""
        if epochs is None and decay_start_epoch is None:
            return self
        if decay_start_epoch is None and epochs != self.epochs:
            start = (self.decay_start_epoch if self.decay_start_epoch is not None
                     else PRESETS[self.preset]().train.decay_start_epoch)
            decay_start_epoch = max(0, start + epochs - self.epochs)
        return self.with_overrides(epochs=epochs, decay_start_epoch=decay_start_epoch)

    def fixed(self) -> dict:
        """The fields every run of one output folder must share (all but the seeds)."""
        return {k: v for k, v in asdict(self).items() if k != "seeds"}

    def with_overrides(self, **changes) -> "Protocol":
        """A copy with the given fields changed (``None`` values ignored); a changed protocol
        keeps its name with a ``+custom`` suffix, so results never pass for the named one."""
        changes = {k: v for k, v in changes.items() if v is not None}
        unknown = set(changes) - {f.name for f in fields(self)}
        if unknown:
            raise ValueError(f"protocol: no field {sorted(unknown)[0]!r}")
        changes = {k: tuple(v) if k == "seeds" else v for k, v in changes.items()}
        changed = {k for k, v in changes.items() if getattr(self, k) != v and k != "seeds"}
        name = self.name if not changed or self.name.endswith("+custom") else \
            f"{self.name}+custom"
        return replace(self, name=name, **changes)


PROTOCOLS = {
    "quick": Protocol("quick", train_scenes=400, test_scenes=100, epochs=8, seeds=(0,),
                      val_scenes=50),
    "laptop": Protocol("laptop", train_scenes=1200, test_scenes=500, epochs=6,
                       seeds=(0, 1, 2), val_scenes=100),
}

# Fields added to Protocol after folders of runs were written, with the value those runs had:
# a protocol.json without the field was made with it (``mgtr_ref.ablation.runner``).
BEFORE_FIELD = {"val_scenes": 0, "decay_start_epoch": None}

__all__ = ["ABLATION_ROWS", "BEFORE_FIELD", "PAPER_TABLE_III", "PROTOCOLS", "Protocol",
           "ROW_TITLES"]
