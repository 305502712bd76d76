"""The model fits what it sees: the ``tiny`` preset, trained with its defaults, scored on the
scenes it trained on: the three hand-made scenes (12 targets; the check notebook 09 relies on)
and the 16 scenes of the sample town (35 targets). About 1 and 3 minutes on 2 cores.

Before the means were anchored on the query positions (``model/decoder.py``), 6 of the 12
hand-made targets (the turning vehicle and the cyclist of each scene, 37-44 m paths) ended
27-34 m from their true endpoint while the loss had fallen 200x: a falling loss alone cannot
catch this. On the town, with the line anchor and batches of 4 for 150 epochs, 15 of the 35
ended within 1 m; the vehicles that share a goal all ended near it, whatever their speed.
"""
import numpy as np

from mgtr_ref.model.mgtr import tiny
from mgtr_ref.scenario import ObjectType
from mgtr_ref.training import predict_scenarios, read_all, train

SAMPLES = "data_samples/handmade_intersection.tfrecord"
TOWN = "data_samples/town/samples.tfrecord-00000-of-00001"


def fit(files, run_dir):
    """Train ``tiny()`` on ``files`` and score the same scenes: per target, the best of the 6
    endpoints' distance from the true 8 s position (m), the path length (m) and the type."""
    scenes = read_all(files)
    model = train(tiny(), files, run_dir, progress=False)
    pred = predict_scenarios(model, scenes)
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
    return np.array(fde), np.array(length), np.array(kinds)


def test_tiny_preset_fits_its_training_scenes(tmp_path):
    """minFDE at 8 s ≤ 1 m for ≥ 90 % of the targets, and for every long path (> 30 m:
    the turning vehicles and the cyclists)."""
    fde, length, kinds = fit([SAMPLES], tmp_path)
    assert len(fde) == 12 and (kinds == ObjectType.CYCLIST).sum() == 3
    assert (fde <= 1.0).mean() >= 0.9, np.round(fde, 2)
    assert (fde[length > 30.0] <= 1.0).all(), np.round(fde, 2)
    assert (length > 30.0).sum() == 6                                     # 3 turns, 3 cyclists


def test_tiny_preset_fits_the_sample_town(tmp_path):
    """``mgtr-ref train --preset tiny`` on the sample town, as a user runs it: ≥ 90 % of its
    35 targets (26 vehicles, 8 pedestrians, 1 cyclist) end within 1 m of their true 8 s
    position, vehicles sharing one intention goal included (8 goals for 26 vehicles)."""
    fde, length, kinds = fit([TOWN], tmp_path)
    assert len(fde) == 35 and (kinds == ObjectType.VEHICLE).sum() == 26
    assert (fde <= 1.0).mean() >= 0.9, np.round(np.sort(fde), 2)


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
