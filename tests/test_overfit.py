"""The model fits what it sees: the ``tiny`` preset trained on the three hand-made scenes and
scored on those same scenes (the check notebook 09 relies on; about a minute on 2 cores).

Before the means were anchored on the query positions (``model/decoder.py``), 6 of these 12
targets (the turning vehicle and the cyclist of each scene, 37-44 m paths) ended 27-34 m from
their true endpoint while the loss had fallen 200x: a falling loss alone cannot catch this.
"""
import numpy as np
import pytest

from mgtr_ref.model.mgtr import tiny
from mgtr_ref.scenario import ObjectType
from mgtr_ref.training import predict_scenarios, read_all, train

SAMPLES = "data_samples/handmade_intersection.tfrecord"


@pytest.fixture(scope="module")
def fitted(tmp_path_factory):
    scenes = read_all([SAMPLES])
    model = train(tiny(), [SAMPLES], tmp_path_factory.mktemp("run"), progress=False)
    return scenes, predict_scenarios(model, scenes)


def test_tiny_preset_fits_its_training_scenes(fitted):
    """minFDE at 8 s ≤ 1 m for ≥ 90 % of the targets, and for every long path (> 30 m:
    the turning vehicles and the cyclists)."""
    scenes, pred = fitted
    by_id = {s.scenario_id: s for s in scenes}
    fde, length, kinds = [], [], []
    for r in range(len(pred)):
        scene = by_id[str(pred.scenario_id[r])]
        t, now = int(pred.track_index[r]), scene.current_time_index
        assert scene.tracks.valid[t, now + 80]
        truth = scene.tracks.states[t, now + 80, :2]
        fde.append(np.linalg.norm(pred.trajectory[r][:, -1] - truth, axis=-1).min())
        length.append(np.linalg.norm(truth - scene.tracks.states[t, now, :2]))
        kinds.append(int(scene.tracks.object_types[t]))
    fde, length, kinds = np.array(fde), np.array(length), np.array(kinds)
    assert len(fde) == 12 and (kinds == ObjectType.CYCLIST).sum() == 3
    assert (fde <= 1.0).mean() >= 0.9, np.round(fde, 2)
    assert (fde[length > 30.0] <= 1.0).all(), np.round(fde, 2)
    assert (length > 30.0).sum() == 6                                     # 3 turns, 3 cyclists


def test_the_same_seed_gives_the_same_weights_with_a_cold_or_warm_cache(tmp_path):
    """Preprocessing (which loads the LiDAR extractor on a cold cache) draws nothing from the
    generators the model is built and shuffled with: the same weights either way."""
    import subprocess
    import sys

    import torch

    script = ("import sys; from mgtr_ref.model.mgtr import tiny; from mgtr_ref.training import "
              "train; train(tiny(), [sys.argv[1]], sys.argv[2], epochs=2, progress=False)")
    runs = {}
    for name, out in (("cold", tmp_path / "a"), ("warm", tmp_path / "a"),
                      ("other", tmp_path / "b")):
        # each run in a fresh process: the extractor is loaded (or not) as in real use
        subprocess.run([sys.executable, "-c", script, SAMPLES, str(out)], check=True)
        runs[name] = torch.load(out / "last.pt", weights_only=True)["state_dict"]
    # Bit-equal in 263 of 264 fresh processes we ran once distances were exact (before: 1
    # in 11 differed). The tolerance covers the rare rounding difference left (once in those
    # runs, once in a full test run), in a kernel we could not pin down, and still fails the
    # bug this guards against: a cold cache drawing from the generator the model is built
    # with moved the weights by up to 0.83.
    for name in ("warm", "other"):
        assert runs[name].keys() == runs["cold"].keys()
        for key, value in runs["cold"].items():
            torch.testing.assert_close(runs[name][key], value, atol=1e-2, rtol=0,
                                       msg=f"{name} {key}")
