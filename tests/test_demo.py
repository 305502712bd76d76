"""The shipped pretrained model and the first command a newcomer runs (``mgtr-ref demo``)."""
import hashlib

import numpy as np

from mgtr_ref.cli import main
from mgtr_ref.model.pretrained import SHIPPED, checkpoint_path, provenance
from mgtr_ref.training import load_checkpoint

TOWN = "data_samples/town/samples.tfrecord-00000-of-00001"


def test_shipped_weights_are_small_finished_and_what_their_provenance_says():
    for name, row in (("pretrained", "motion_aware_search"), ("pretrained-baseline",
                                                              "baseline")):
        path = checkpoint_path(name)
        assert path == SHIPPED[name] and path.stat().st_size < 10e6
        about = provenance(name)
        assert about["sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
        assert about["row"] == row and about["protocol"]["preset"] == "small"
        model = load_checkpoint(name)
        assert model.checkpoint_info["finished"]
        assert model.config.inputs.context_search == ("motion_aware" if row ==
                                                      "motion_aware_search" else "fixed_offset")
        assert "optimizer" not in __import__("torch").load(path, weights_only=True)
        # Held-out test towns: it beats constant velocity on mAP and minFDE, and on minFDE
        # and miss rate for every type at 3, 5 and 8 s.
        test, cv = about["test_metrics"], about["constant_velocity_test_metrics"]
        assert test["mAP"] > cv["mAP"] and test["minFDE"] < cv["minFDE"]
        cells, cv_cells = (about[f"{who}test_metrics_by_type_and_horizon"]
                           for who in ("", "constant_velocity_"))
        for metric in ("minFDE", "MissRate"):
            for kind in ("VEHICLE", "PEDESTRIAN", "CYCLIST"):
                for step in (5, 9, 15):
                    key = f"TYPE_{kind}_{step}"
                    assert cells[metric][key] < cv_cells[metric][key], (name, metric, key)


def test_demo_scores_the_sample_town_against_constant_velocity(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--data", TOWN, "--out", str(out), "--pictures", "1"]) == 0
    text = capsys.readouterr().out
    lines = {line.split("  ")[0]: line.split() for line in text.splitlines()
             if line.startswith(("MGTR", "constant"))}
    model = [float(v) for v in lines["MGTR (pretrained)"][2:7]]
    base = [float(v) for v in lines["constant velocity"][2:7]]
    assert model[0] > base[0] and model[3] < base[3]       # mAP up, minFDE down
    assert len(list(out.glob("*.png"))) == 1 and (out / "predictions.npz").exists()
    assert main(["predict", "--checkpoint", "pretrained", "--data", TOWN, "--out",
                 str(tmp_path / "p.npz")]) == 0
    saved = np.load(tmp_path / "p.npz")
    assert saved["trajectory"].shape[1:] == (6, 80, 2)
    assert main(["predict", "--checkpoint", "nowhere.pt", "--data", TOWN, "--out",
                 str(tmp_path / "q.npz")]) == 2


def test_target_extent_frames_the_tracks_it_is_given(sample_scene):
    from mgtr_ref.viz import target_extent
    tracks = sample_scene.tracks
    one = sample_scene.tracks_to_predict[0].track_index
    x0, x1, y0, y1 = target_extent(sample_scene, margin=2.0, tracks=[one])
    path = tracks.states[one][tracks.valid[one], :2]
    assert (path[:, 0] >= x0).all() and (path[:, 0] <= x1).all()
    assert (path[:, 1] >= y0).all() and (path[:, 1] <= y1).all()
    assert x1 - x0 == y1 - y0 >= 40.0                                  # square, at least 40 m
    every = target_extent(sample_scene, margin=2.0)
    assert every[1] - every[0] >= x1 - x0                              # all targets: no smaller
