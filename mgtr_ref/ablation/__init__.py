"""Table III of the paper on a laptop: protocols, the resumable runner, results and subsets.

    mgtr-ref ablation --protocol quick --out runs/table3-quick
    mgtr-ref ablation --protocol laptop --seeds 0 1 2 --out runs/table3

``protocol`` names the data, model and training of each protocol; ``runner.run_ablation``
trains and scores every row for every seed (and the constant-velocity baseline), resuming
where it stopped; ``results`` pools them into means over seeds, paired differences with
bootstrap intervals, and the two subsets of ``subsets`` where LiDAR should matter;
``curves`` keeps each run's learning curve on validation towns; ``report`` writes ``results.md``
and ``ablation.png``; ``cli`` registers the command.
Taught in notebook 11 (``notebooks/11_ablation.ipynb``).
"""
from mgtr_ref.ablation.protocol import PAPER_TABLE_III, PROTOCOLS, ROW_TITLES, Protocol

__all__ = ["PAPER_TABLE_III", "PROTOCOLS", "ROW_TITLES", "Protocol"]
