"""Seed-level inference of Table III on synthetic steps whose truth is known: interval
coverage, false-positive rates, the MDE against simulated power; exact small cases of the
sign-flip test and Holm; the failed-run rule; restating stored results; the planner."""
import json
import math

import numpy as np
import pytest

from mgtr_ref.ablation import inference as inf
from mgtr_ref.ablation.failed_runs import failed_runs, kept_seeds, training_summary

TRIALS = 2000


def _step(rng, seeds, scenes, effect, sd_seed, sd_shared, sd_interaction, draws=200):
    """One synthetic step: per-scene differences x[s, j] = effect + u_s + a_j + b_sj (seed
    noise u, scene noise a shared by every seed, interaction b), the per-seed differences
    (means over scenes) and their scenario-bootstrap draws (the same draws for every seed)."""
    u = rng.normal(0, sd_seed, seeds)
    a = rng.normal(0, sd_shared, scenes)
    b = rng.normal(0, sd_interaction, (seeds, scenes))
    x = effect + u[:, None] + a[None, :] + b                          # (n, m)
    counts = rng.multinomial(scenes, np.full(scenes, 1 / scenes), size=draws)   # (D, m)
    d = x.mean(1)
    return d, inf.variance_parts(d, counts @ x.T / scenes, scenes)


def _true_parts(seeds, scenes, sd_seed, sd_shared, sd_interaction):
    return inf.VarianceParts(seeds, scenes, sd_seed ** 2 + sd_interaction ** 2 / scenes,
                             sd_shared ** 2 / scenes,
                             (sd_shared ** 2 + sd_interaction ** 2) / scenes, "truth")


def _simulate(case, effect, seed):
    rng = np.random.default_rng(seed)
    covered = rejected = 0
    for _ in range(TRIALS):
        d, parts = _step(rng, case[0], case[1], effect, *case[2:])
        r = inf.seed_level(d, parts, mde=False)
        covered += r["ci95"][0] <= effect <= r["ci95"][1]
        rejected += r["p"] < 0.05
    return covered / TRIALS, rejected / TRIALS


# (seeds, test scenes, sd of seed noise, sd of shared scene noise, sd of interaction)
MIXED = (8, 100, 0.01, 0.02, 0.1)          # all three parts matter
FEW_SEEDS = (3, 200, 0.003, 0.05, 0.02)    # 3 seeds, as the laptop protocol
SCENES_RULE = (5, 200, 0.005, 0.1, 0.05)   # the shared scene noise dominates


@pytest.mark.parametrize("case", [MIXED, FEW_SEEDS])
def test_interval_covers_the_true_step_and_p_holds_its_level(case):
    """95 % intervals cover the true step in 95 % ± 2 % of 2,000 synthetic steps, and with no
    effect p < 0.05 happens in 5 % ± 2 % of them (seed and scene noise both present)."""
    coverage, false_positives = _simulate(case, effect=0.0, seed=1)
    assert 0.93 <= coverage <= 0.97
    assert 0.03 <= false_positives <= 0.07
    coverage, _ = _simulate(case, effect=0.02, seed=2)
    assert 0.93 <= coverage <= 0.97


def test_scene_only_interval_undercovers_when_seeds_vary():
    """The interval with the seeds held fixed (the old starred one) covers far less than 95 %
    when training noise is present: the reason it is not a verdict."""
    rng = np.random.default_rng(3)
    covered = 0
    for _ in range(500):
        d, parts = _step(rng, 3, 200, 0.0, 0.01, 0.02, 0.05)
        half = 1.96 * math.sqrt(parts.scene_shared + (parts.scene_within
                                                      - parts.scene_shared) / 3)
        covered += abs(d.mean()) <= half
    assert covered / 500 < 0.8


@pytest.mark.parametrize("case", [MIXED, SCENES_RULE])
def test_mde_has_the_power_it_states(case):
    """A true step equal to the MDE computed from the true variance parts is found (p < 0.05)
    in 80 % ± 4 % of simulated protocols."""
    se, df = inf.plan_parts(_true_parts(*case), case[0], case[1])
    mde = inf.minimum_detectable_effect(se, df)
    _, power = _simulate(case, effect=mde, seed=4)
    assert abs(power - 0.80) <= 0.04
    assert inf.power_at(mde / se, df) == pytest.approx(0.80, abs=1e-6)


def test_sign_flip_is_exact():
    assert inf.sign_flip_p([1.0, 2.0, 3.0]) == 0.25          # the floor 2/2^3
    assert inf.sign_flip_p([1.0, -1.0]) == 1.0
    # |sum| >= 2.5 for the 4 of 16 patterns that keep the three 1s together, whatever -0.5 does
    assert inf.sign_flip_p([1.0, 1.0, 1.0, -0.5]) == pytest.approx(4 / 16)
    assert inf.sign_flip_p([2.0, 2.0, 1.0, 0.5]) == pytest.approx(2 / 16)
    assert inf.seed_level([0.1, 0.2, 0.3], inf.VarianceParts(3, 100, 0.01, 0.0, 0.0, "x"))[
        "sign_flip_floor"] == 0.25
    rng = np.random.default_rng(5)                           # no shared noise: exact level
    rate = np.mean([inf.sign_flip_p(rng.normal(0, 1, 10)) < 0.05 for _ in range(TRIALS)])
    assert 0.03 <= rate <= 0.07


def test_holm_step_down():
    adjusted = inf.holm({"a": 0.01, "b": 0.04, "c": 0.03, "d": None})
    assert adjusted == {"a": pytest.approx(0.03), "b": pytest.approx(0.06),
                        "c": pytest.approx(0.06), "d": None}
    assert inf.holm({"a": 0.6, "b": 0.9}) == {"a": 1.0, "b": 1.0}


def test_variance_parts_from_draws_and_from_stored_intervals():
    rng = np.random.default_rng(6)
    cov = np.array([[4.0, 1.0, 1.0], [1.0, 5.0, 1.0], [1.0, 1.0, 3.0]]) * 1e-4
    draws = rng.multivariate_normal(np.zeros(3), cov, size=200_000)
    parts = inf.variance_parts([0.01, 0.02, 0.0], draws, 500)
    assert parts.scene_within == pytest.approx(4e-4, rel=0.02)
    assert parts.scene_shared == pytest.approx(1e-4, rel=0.05)
    assert parts.seed == pytest.approx(1e-4) and parts.scenes == 500
    # The same parts from normal 95 % intervals of each seed and of the mean over seeds.
    sd = np.sqrt(np.diag(cov))
    mean_sd = math.sqrt(cov.sum() / 9)
    recovered = inf.parts_from_intervals(
        [0.01, 0.02, 0.0], [[-1.96 * s, 1.96 * s] for s in sd],
        [-1.96 * mean_sd, 1.96 * mean_sd], 500)
    assert recovered.scene_within == pytest.approx(4e-4, rel=1e-3)
    assert recovered.scene_shared == pytest.approx(1e-4, rel=1e-3)


def test_seed_level_is_never_narrower_than_the_scene_noise():
    """Seeds that agree more closely than the scene noise predicts cannot make the interval
    narrower than the scene-only one (s² is held at or above the interaction part)."""
    parts = inf.VarianceParts(3, 500, 1e-8, 1e-6, 2e-5, "x")
    r = inf.seed_level([0.0100, 0.0101, 0.0099], parts)
    scene_only = 1.96 * math.sqrt(1e-6 + (2e-5 - 1e-6) / 3)
    assert (r["ci95"][1] - r["ci95"][0]) / 2 >= scene_only
    assert r["seeds"] == 3 and len(r["leave_one_out"]) == 3
    one = inf.seed_level([0.01], parts)
    assert one["ci95"] is None and one["p"] is None and one["mde"] is None
    assert inf.verdict(one, True, None) == "not resolved: one seed gives no seed-level test"


def test_verdicts_follow_the_numbers():
    analysis = {"mean": -0.2, "mde": 0.15}
    assert inf.verdict(analysis, higher_is_better=False, p_adjusted=0.01) == "improves"
    assert inf.verdict(analysis, higher_is_better=True, p_adjusted=0.01) == "worsens"
    assert inf.verdict(analysis, True, 0.2, digits=3) == "not resolved (MDE 0.150)"


def test_planner_seeds_fall_with_the_effect_and_stop_at_the_scene_floor():
    parts = inf.VarianceParts(3, 500, 4e-4, 1e-6, 2e-5, "x")
    big, small = inf.seeds_needed(parts, 0.02, 500), inf.seeds_needed(parts, 0.01, 500)
    assert 2 <= big < small
    n = small
    assert inf.minimum_detectable_effect(*inf.plan_parts(parts, n, 500)) <= 0.01
    assert inf.minimum_detectable_effect(*inf.plan_parts(parts, n - 1, 500)) > 0.01
    assert inf.seeds_needed(parts, 0.01, 500, pessimistic=True) > n
    shared = inf.VarianceParts(3, 500, 1e-6, 1e-4, 1e-4, "x")   # scene noise every seed shares
    assert inf.seeds_needed(shared, 0.01, 500) is None
    assert inf.seeds_needed(shared, 0.01, 50_000) is not None    # more scenes lift the floor


def test_failed_run_rule_reads_training_only(tmp_path):
    ok = {"epochs": 6, "first_loss": 3000.0, "last_loss": 2000.0}
    summaries = {("baseline", 0): ok, ("baseline", 1): dict(ok, last_loss=2020.0),
                 ("baseline", 2): dict(ok, last_loss=2150.0),           # 6.4 % above median
                 ("map", 0): ok, ("map", 1): dict(ok, epochs=4),
                 ("map", 2): dict(ok, last_loss=3100.0)}                 # did not fall
    failed = failed_runs(summaries, epochs=6)
    assert set(failed) == {("baseline", 2), ("map", 1), ("map", 2)}
    assert "above its row's median" in failed[("baseline", 2)]
    assert "finished 4 of 6" in failed[("map", 1)]
    assert kept_seeds([0, 1, 2], failed, "map", "baseline") == [0]
    two = {k: v for k, v in summaries.items() if k[1] < 2}       # 2 seeds: no outlier test
    assert set(failed_runs(two, 6)) == {("map", 1)}
    run = tmp_path / "run"
    run.mkdir()
    lines = [{"kind": "epoch", "epoch": e, "step": e * 10, "lr": 1e-3,
              "loss": {"total": 100.0 - e}, "samples_per_s": 1.0} for e in (1, 2)]
    (run / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in lines))
    assert training_summary(run) == {"epochs": 2, "first_loss": 99.0, "last_loss": 98.0}
    assert training_summary(tmp_path / "nowhere")["epochs"] == 0


def _evaluated(rows, seeds, better_row: str | None = None):
    """{(row, seed): (values, group statistics)} for synthetic paired runs on the same 30
    scenes; ``better_row``'s predictions are closer to the truth than the others'."""
    from mgtr_ref.ablation.results import BASELINE, _values
    from mgtr_ref.metrics import check_inputs
    from mgtr_ref.metrics.motion_metrics import aggregate, group_statistics
    from mgtr_ref.metrics.synthetic import random_inputs

    arrays = random_inputs(np.random.default_rng(0), batch=30, agents=3, noise=0.0)
    truth = arrays["prediction_trajectory"]
    out = {}
    for k, run in enumerate([*[(r, s) for r in rows for s in seeds], BASELINE]):
        rng = np.random.default_rng(100 + k)
        noise = 0.5 if run[0] == better_row else 2.5
        changed = dict(arrays, prediction_trajectory=truth + rng.normal(0, noise, truth.shape)
                       .astype(truth.dtype))
        stats = group_statistics(check_inputs(changed))
        out[run] = (_values(aggregate(stats)), stats)
    return out


def test_table_applies_the_rule_and_judges_every_step():
    from mgtr_ref.ablation.results import _table
    from mgtr_ref.metrics.bootstrap import scenario_draws

    rows, seeds = ["baseline", "multi_granular_map", "multi_granular_lidar"], [0, 1, 2, 3]
    evaluated = _evaluated(rows, seeds, better_row="multi_granular_map")
    draws = scenario_draws(30, 100, seed=0)
    table = _table(evaluated, rows, seeds, draws, failed={})
    step = table["differences"]["multi_granular_map"]
    entry = step["minFDE/average"]
    assert "after_rule" not in entry and entry["variance"]["scenes"] == 30
    assert entry["seed_level"]["verdict"] == "improves"              # a clear, real gain
    assert entry["seed_level"]["p_holm"] >= entry["seed_level"]["p"]
    assert table["differences"]["multi_granular_lidar"]["minFDE/average"]["seed_level"][
        "verdict"] == "worsens"
    assert "verdict" not in step["minADE/vehicle"]["seed_level"]     # outside the family
    # A failed run takes its seed out of both steps it belongs to; every run stays reported.
    failed = {("multi_granular_map", 2): "training loss did not fall"}
    ruled = _table(evaluated, rows, seeds, draws, failed=failed)
    for row in rows[1:]:
        after = ruled["differences"][row]["mAP/average"]["after_rule"]
        assert after["seeds"] == [0, 1, 3] and after["seed_level"]["seeds"] == 3
        assert ruled["differences"][row]["mAP/average"]["seed_level"]["seeds"] == 4


def test_restating_old_results_recovers_the_seed_level_numbers(tmp_path):
    """A results.json of the format before seed-level inference (per-seed values with
    scene-only intervals) is restated with its variance parts recovered from the intervals,
    and the files are rewritten; the planner then prints for it."""
    from mgtr_ref.ablation.plan import plan
    from mgtr_ref.ablation.protocol import PAPER_TABLE_III, ROW_TITLES
    from mgtr_ref.ablation.stored import restate_folder

    rows = list(PAPER_TABLE_III)
    sd_seed, sd_scene = {"multi_granular_map": 0.01, "multi_granular_lidar": 0.002,
                         "motion_aware_search": 0.001}, 0.003
    keys = [f"{m}/{t}" for m in ("mAP", "SoftmAP", "minADE", "minFDE", "MissRate")
            for t in ("average", "vehicle", "pedestrian", "cyclist")]
    rng = np.random.default_rng(7)
    differences = {}
    for row in rows[1:]:
        differences[row] = {}
        for key in keys:
            values = rng.normal(0.003, sd_seed[row], 4)
            differences[row][key] = {
                "mean": float(values.mean()),
                "ci95": [float(values.mean() - 1.96 * sd_scene / 2),
                         float(values.mean() + 1.96 * sd_scene / 2)],
                "per_seed": [{"seed": s, "value": float(v),
                              "ci95": [float(v - 1.96 * sd_scene), float(v + 1.96 * sd_scene)]}
                             for s, v in enumerate(values)]}
    stat = {"mean": 0.2, "std": 0.01, "values": [0.2] * 4}
    old = {"protocol": {"name": "synthetic", "train_scenes": 10, "test_scenes": 400,
                        "epochs": 2, "preset": "tiny", "precision": "fp32", "data_seed": 0,
                        "bootstrap_draws": 100, "seeds": [0, 1, 2, 3]},
           "row_order": rows, "paper": PAPER_TABLE_III, "titles": ROW_TITLES,
           "meta": {"command": "synthetic", "git_commit": "x", "date": "2026-01-01",
                    "cpu": "cpu", "cores": 2, "torch": "2", "precision": "fp32",
                    "wall_minutes": 1.0},
           "scenes": 400, "agents": 900,
           "baseline": {m: {"average": 0.1, "vehicle": 0.1, "pedestrian": 0.1,
                            "cyclist": 0.1} for m in ("mAP", "SoftmAP", "minADE", "minFDE",
                                                      "MissRate")},
           "rows": {row: {k: stat for k in keys} for row in rows},
           "differences": differences, "subsets": {}}
    folder = tmp_path / "results"
    folder.mkdir()
    (folder / "results.json").write_text(json.dumps(old))
    (folder / "timings.jsonl").write_text(
        "".join(json.dumps({"step": f"train {r}-seed{s}", "seconds": 600.0}) + "\n"
                for r in rows for s in range(4)) + json.dumps(
            {"step": "simulate test", "seconds": 80.0}) + "\n")
    said = []
    results = restate_folder(folder, say=said.append)
    entry = results["differences"]["multi_granular_map"]["mAP/average"]
    values = [d["value"] for d in entry["per_seed"]]
    parts = entry["variance"]
    assert parts["source"].startswith("stored 95 % intervals")
    assert parts["scene_within"] == pytest.approx(sd_scene ** 2, rel=1e-4)   # 1.96 vs z
    # the stored mean interval (sd / 2 = sd / sqrt(4)) means no noise is shared between seeds
    assert parts["scene_shared"] == pytest.approx(0.0, abs=1e-12)
    assert entry["seed_level"]["mean"] == pytest.approx(np.mean(values))
    assert entry["scene_ci95"] == old["differences"]["multi_granular_map"]["mAP/average"]["ci95"]
    assert results["failed_run_rule"]["applied"] is False
    text = (folder / "results.md").read_text()
    assert "seed-level 95 %" in text and "not applied" in text and " * " not in text
    assert (folder / "ablation.png").stat().st_size > 10_000
    assert json.loads((folder / "results.json").read_text())["meta"]["restated"]
    printed = []
    answer = plan(folder, 0.005, say=printed.append)
    need = answer["steps"]["multi_granular_map"]["seeds_needed"][400][0]
    assert need is not None and need > answer["steps"]["motion_aware_search"][
        "seeds_needed"][400][0]
    assert any(line.startswith("cheapest pooled plan:") for line in printed)
    n, m, hours = answer["cheapest"]
    assert hours == pytest.approx((4 * n * 600 + max(m - 400, 0) * 80 / 400) / 3600)
    with pytest.raises(ValueError, match="--metric nothing/average: not in these results"):
        plan(folder, 0.005, key="nothing/average", say=printed.append)
    with pytest.raises(ValueError, match="no results.json there"):
        plan(tmp_path / "nowhere", 0.005, say=printed.append)
