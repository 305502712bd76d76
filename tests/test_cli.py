"""The mgtr-ref command line: info (text and the documented JSON), show, errors."""
import json

import numpy as np
import pytest
from conftest import SAMPLE_FILE, real_file

from mgtr_ref.cli import main
from mgtr_ref.io.tfrecord import frame_record

INFO_KEYS = {"scenario_id", "num_steps", "current_time_index", "tracks_per_type",
             "sdc_track_index", "tracks_to_predict", "map_features_per_type",
             "num_dynamic_map_states", "has_lidar", "lidar_frames", "lidar_lasers_per_frame",
             "lidar_points"}


def test_info_json_has_the_documented_keys(capsys):
    assert main(["info", str(SAMPLE_FILE), "--json"]) == 0
    summaries = json.loads(capsys.readouterr().out)
    assert len(summaries) == 3 and all(set(s) == INFO_KEYS for s in summaries)
    first = summaries[0]
    assert first["tracks_per_type"]["TYPE_PEDESTRIAN"] == 3 and first["has_lidar"] is True
    assert first["tracks_to_predict"][2] == {"track_index": 7, "object_type": "TYPE_PEDESTRIAN",
                                             "difficulty": "LEVEL_1"}
    assert first["map_features_per_type"]["crosswalk"] == 4


def test_info_on_the_real_scenario(capsys):
    path = real_file("motion_data_one_scenario.tfrecord")
    assert main(["info", str(path), "--json"]) == 0
    (summary,) = json.loads(capsys.readouterr().out)
    assert summary["tracks_per_type"] == {"TYPE_VEHICLE": 70, "TYPE_PEDESTRIAN": 10,
                                          "TYPE_CYCLIST": 3, "TYPE_OTHER": 0, "TYPE_UNSET": 0}
    assert summary["map_features_per_type"] == {"lane": 199, "road_line": 59, "road_edge": 28,
                                                "stop_sign": 8, "crosswalk": 4,
                                                "speed_bump": 3, "driveway": 0}
    assert (summary["sdc_track_index"], summary["num_dynamic_map_states"]) == (82, 91)


def test_info_text(capsys):
    assert main(["info", str(SAMPLE_FILE)]) == 0
    out = capsys.readouterr().out
    assert "scenario handmade_0001: 91 steps, current index 10, LiDAR 8970 points\n" in out
    assert out.strip().endswith("3 scenario(s) in " + str(SAMPLE_FILE))


def test_show_writes_a_png(tmp_path, capsys):
    out = tmp_path / "scene.png"
    assert main(["show", str(SAMPLE_FILE), "--scenario", "handmade_0002", "--out", str(out)]) == 0
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000
    assert "handmade_0002" in capsys.readouterr().out


def test_show_unknown_scenario_fails_clearly(tmp_path, capsys):
    code = main(["show", str(SAMPLE_FILE), "--scenario", "nope", "--out", str(tmp_path / "x.png")])
    assert code == 2 and "no scenario with id 'nope'" in capsys.readouterr().err
    assert not (tmp_path / "x.png").exists()


def test_corrupt_file_error_names_record_and_offset(tmp_path, capsys):
    good = SAMPLE_FILE.read_bytes()
    path = tmp_path / "bad.tfrecord"
    path.write_bytes(good + frame_record(b"\x01\x02\x03")[:-2])
    assert main(["info", str(path), "--json"]) == 2
    err = capsys.readouterr().err
    assert "bad.tfrecord: record 3 (byte offset" in err and "truncated" in err


@pytest.mark.parametrize("lidar", [True, False])
def test_draw_scenario_with_predictions(sample_scene, lidar):
    import matplotlib.pyplot as plt

    from mgtr_ref.viz import draw_scenario

    t = sample_scene.current_time_index
    truth = sample_scene.tracks.states[1, t + 1:, :2]  # (80, 2)
    modes = np.stack([truth + offset for offset in ([0, 0], [2, 0], [0, 2])])  # (3, 80, 2)
    ax = draw_scenario(sample_scene, lidar=lidar, predictions={1: (modes, [0.6, 0.3, 0.1])})
    texts = [t.get_text() for t in ax.texts]
    assert {"0.60", "0.30", "0.10"} <= set(texts)
    assert len(ax.collections) >= (2 if lidar else 1)  # signals (+ LiDAR scatter)
    plt.close(ax.figure)


def test_info_can_skip_corrupt_records(tmp_path, capsys):
    path = tmp_path / "mixed.tfrecord"
    path.write_bytes(frame_record(b"\xff not a scenario") + SAMPLE_FILE.read_bytes())
    assert main(["info", str(path), "--json", "--skip-corrupt"]) == 0
    captured = capsys.readouterr()
    assert len(json.loads(captured.out)) == 3
    assert "skipped 1 corrupt record(s)" in captured.err
    assert "record 0 (byte offset 0)" in captured.err


def test_the_scene_legends_stand_beside_the_scene_and_rank_the_lidar_classes(sample_scene):
    """Two legends right of the axes (none covers the scene); the LiDAR one names the
    sweep's commonest classes first, with their point counts, and sums the rest."""
    import matplotlib.pyplot as plt
    from matplotlib.legend import Legend

    from mgtr_ref.viz import draw_scenario

    ax = draw_scenario(sample_scene)
    fig = ax.figure
    fig.canvas.draw()
    legends = [a for a in ax.get_children() if isinstance(a, Legend)]
    assert len(legends) == 2
    box = ax.get_window_extent()
    assert all(leg.get_window_extent().x0 >= box.x1 for leg in legends)
    lidar = next(leg for leg in legends if "LiDAR" in leg.get_title().get_text())
    texts = [t.get_text() for t in lidar.get_texts()]
    labels, counts = np.unique(sample_scene.lidar.labels, return_counts=True)
    ranked = sorted(counts, reverse=True)
    shown = [int(t.rsplit("(", 1)[1].rstrip(")")) for t in texts if "other classes" not in t]
    assert shown == ranked[:len(shown)] and len(shown) == min(8, len(labels))
    plt.close(fig)
