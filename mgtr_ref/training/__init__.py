"""Training and running MGTR, in the order a run goes (each part has one job):

==========================  ===========================================================
``training.data``           scenes -> cached samples (once), streamed in a seeded order
``training.loop``           ``train``: epochs of AdamW steps, validation, test scores
``training.checkpoints``    ``last.pt`` / ``best.pt`` written atomically, read weights-only
``mgtr_ref.run_log``        ``metrics.jsonl`` and TensorBoard: what the run did
``training.predict``        a trained model -> ``Predictions``; a run scored on a test split
==========================  ===========================================================

The imports go one way: ``loop`` uses the other parts, which do not use ``loop`` or each other
(``predict`` reads a checkpoint through ``checkpoints``). Everything a user calls is here.

Taught in notebook 09 (``notebooks/09_gmm_losses_nms.ipynb``).

Deviations from the paper: see ``mgtr_ref.training.loop``.
"""
from mgtr_ref.training.checkpoints import (RUN_DIRS, RUN_FILES, export_weights,
                                           load_checkpoint, save_checkpoint)
from mgtr_ref.training.data import SampleDataset, epoch_batches, prepare, read_all
from mgtr_ref.training.loop import _LossOf, _Run, learning_rate, optimizer, train
from mgtr_ref.training.predict import (concatenate_predictions, predict_samples,
                                       predict_scenarios, score_run, write_scores)

__all__ = ["RUN_DIRS", "RUN_FILES", "SampleDataset", "concatenate_predictions",
           "epoch_batches", "export_weights", "learning_rate", "load_checkpoint", "optimizer",
           "predict_samples", "predict_scenarios", "prepare", "read_all", "save_checkpoint",
           "score_run", "train", "write_scores", "_LossOf", "_Run"]
