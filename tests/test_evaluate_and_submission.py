"""The project's predictions: their file, scoring them on scenarios, submissions, the CLI."""
import json

import numpy as np
import pytest
from conftest import ROOT, SAMPLE_FILE

from mgtr_ref.cli import main
from mgtr_ref.io import read_scenarios
from mgtr_ref.io.womd_submission import SubmissionInfo, read_submission, write_submission
from mgtr_ref.metrics.evaluate import evaluate_predictions, scenario_inputs
from mgtr_ref.metrics.synthetic import noisy_predictions
from mgtr_ref.predictions import Predictions, PredictionsError

FIXTURES = ROOT / "tests" / "fixtures" / "metrics"


@pytest.fixture(scope="module")
def scenes():
    return read_scenarios(SAMPLE_FILE)


def sample_predictions(scenes, num_modes=6, seed=0) -> Predictions:
    """Noisy 10 Hz predictions for every track to predict of ``scenes``."""
    rng = np.random.default_rng(seed)
    sid, tid, traj = [], [], []
    for scene in scenes:
        for req in scene.tracks_to_predict:
            future = scene.tracks.states[req.track_index, 11:, :2][None]   # (1, 80, 2)
            traj.append(noisy_predictions(rng, future, num_modes, 1.0)[0][0])
            sid.append(scene.scenario_id)
            tid.append(int(scene.tracks.ids[req.track_index]))
    score = rng.random((len(sid), num_modes)).astype(np.float32)
    return Predictions(np.array(sid), np.array(tid), np.stack(traj), score)


def test_predictions_file_round_trip_and_errors(scenes, tmp_path):
    p = sample_predictions(scenes)
    q = Predictions.load(p.save(tmp_path / "p.npz"))
    for name in ("scenario_id", "track_id", "trajectory", "score"):
        np.testing.assert_array_equal(getattr(p, name), getattr(q, name))
    bad = dict(np.load(tmp_path / "p.npz"))
    bad["trajectory"][2, 1, 5, 0] = np.nan
    np.savez(tmp_path / "bad.npz", **bad)
    with pytest.raises(PredictionsError, match=r"bad.npz: trajectory at index \(2, 1, 5, 0\)"):
        Predictions.load(tmp_path / "bad.npz")
    np.savez(tmp_path / "short.npz", **{k: v[..., :40, :] if k == "trajectory" else v
                                        for k, v in bad.items()})
    with pytest.raises(PredictionsError, match="short.npz: trajectory shape"):
        Predictions.load(tmp_path / "short.npz")


def test_10hz_and_2hz_predictions_score_the_same(scenes):
    p = sample_predictions(scenes)
    p2 = Predictions(p.scenario_id, p.track_id, p.at_2hz(), p.score)
    a, b = evaluate_predictions(scenes, p), evaluate_predictions(scenes, p2)
    for name in a.values:
        np.testing.assert_array_equal(a.values[name], b.values[name])


def test_more_than_six_modes_keep_the_six_best_scored(scenes):
    p = sample_predictions(scenes, num_modes=8)
    inputs = scenario_inputs(scenes, p)
    assert inputs.prediction_score.shape[-1] == 6
    best = np.sort(p.score[0])[::-1][:6]
    np.testing.assert_array_equal(inputs.prediction_score[0, 0], best)


def test_missing_prediction_is_an_error(scenes):
    p = sample_predictions(scenes)
    keep = np.arange(len(p)) != 1
    fewer = Predictions(p.scenario_id[keep], p.track_id[keep], p.trajectory[keep], p.score[keep])
    with pytest.raises(PredictionsError, match=f"track {p.track_id[1]} is to be predicted"):
        evaluate_predictions(scenes, fewer)


def test_submission_round_trip(scenes, tmp_path):
    p = sample_predictions(scenes, num_modes=8)
    info = SubmissionInfo("student@example.org", "mgtr_ref", authors=("A. Student",))
    read_info, q = read_submission(write_submission(tmp_path / "s.binproto", p, info))
    assert read_info == info and len(q) == len(p)
    order = np.argsort(-p.score, 1, kind="stable")[:, :6]                 # best 6, best first
    np.testing.assert_array_equal(q.score, np.take_along_axis(p.score, order, 1))
    np.testing.assert_array_equal(q.trajectory,
                                  np.take_along_axis(p.at_2hz(), order[..., None, None], 1))
    (tmp_path / "junk.binproto").write_bytes(b"\xff\xff\xff")
    with pytest.raises(ValueError, match="junk.binproto: not a MotionChallengeSubmission"):
        read_submission(tmp_path / "junk.binproto")


def test_cli_metrics_prints_the_oracle_json(tmp_path, capsys):
    expected = json.loads((FIXTURES / "expected.json").read_text())["random_00"]
    with np.load(FIXTURES / "cases.npz") as f:
        np.savez(tmp_path / "in.npz", **{k.split("/")[1]: f[k] for k in f.files
                                          if k.startswith("random_00/")})
    assert main(["metrics", str(tmp_path / "in.npz"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out.keys() == expected.keys()
    for metric in out:
        assert out[metric].keys() == expected[metric].keys()
        assert all(abs(out[metric][k] - expected[metric][k]) <= 1e-6 for k in out[metric])
    assert main(["metrics", str(tmp_path / "missing.npz")]) == 2
    assert "missing.npz" in capsys.readouterr().err


def test_cli_evaluate_and_submit(scenes, tmp_path, capsys):
    p = sample_predictions(scenes)
    p.save(tmp_path / "p.npz")
    assert main(["evaluate", "--predictions", str(tmp_path / "p.npz"), "--data",
                 str(SAMPLE_FILE), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    ours = evaluate_predictions(scenes, p)
    assert out["average"]["mAP"] == pytest.approx(ours.average("mAP"))
    assert out["minADE"]["TYPE_VEHICLE_15"] == pytest.approx(float(ours.values["minADE"][0, 2]))
    assert main(["evaluate", "--predictions", str(tmp_path / "p.npz"), "--data",
                 str(SAMPLE_FILE)]) == 0
    assert "Average" in capsys.readouterr().out
    assert main(["submit", "--predictions", str(tmp_path / "p.npz"), "--account", "a@b.c",
                 "--method", "mgtr_ref", "--out", str(tmp_path / "s.binproto")]) == 0
    assert read_submission(tmp_path / "s.binproto")[0].account_name == "a@b.c"


def test_a_failed_save_keeps_the_old_file(scenes, tmp_path, monkeypatch):
    p = sample_predictions(scenes)
    path = p.save(tmp_path / "p.npz")
    before = path.read_bytes()

    def broken(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez", broken)
    with pytest.raises(OSError, match="disk full"):
        p.save(path)
    assert path.read_bytes() == before
    assert [f.name for f in tmp_path.iterdir()] == ["p.npz"]               # no temporary left
