"""Check that the official Waymo protos read our submission files exactly.

    python benchmarks/check_submission_official.py \
        [--oracle-python /tmp/womd-oracle-venv/bin/python]

Writes a submission for noisy predictions on the committed sample scenes, then, in the oracle
environment (``shared/tools/womd_oracle/setup.sh``), parses it with the official
``motion_submission_pb2.MotionChallengeSubmission``, checks that it knows every field we wrote
(discarding unknown fields changes nothing), and
compares every scenario id, object id, confidence and coordinate with what we wrote. Prints the
counts and the largest coordinate difference.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from mgtr_ref.io import read_scenarios
from mgtr_ref.io.womd_submission import SubmissionInfo, write_submission
from mgtr_ref.metrics.synthetic import noisy_predictions
from mgtr_ref.predictions import Predictions

ROOT = Path(__file__).resolve().parents[1]
_OFFICIAL = """
import json, sys
import numpy as np
from waymo_open_dataset.protos import motion_submission_pb2 as pb
msg = pb.MotionChallengeSubmission.FromString(open(sys.argv[1], "rb").read())
data = open(sys.argv[1], "rb").read()
stripped = pb.MotionChallengeSubmission.FromString(data)
stripped.DiscardUnknownFields()  # any field the official schema does not know would go here
unknown = len(stripped.SerializeToString()) != len(msg.SerializeToString())
out = {"type": pb.MotionChallengeSubmission.SubmissionType.Name(msg.submission_type),
       "account": msg.account_name, "method": msg.unique_method_name,
       "lidar": msg.uses_lidar_data, "unknown": unknown, "agents": []}
for s in msg.scenario_predictions:
    for p in s.single_predictions.predictions:
        out["agents"].append([s.scenario_id, p.object_id, [t.confidence for t in p.trajectories],
                              [[list(t.trajectory.center_x), list(t.trajectory.center_y)]
                               for t in p.trajectories]])
print(json.dumps(out))
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--oracle-python", default="/tmp/womd-oracle-venv/bin/python")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    sid, tid, traj = [], [], []
    for scene in read_scenarios(ROOT / "data_samples" / "handmade_intersection.tfrecord"):
        for req in scene.tracks_to_predict:
            sid.append(scene.scenario_id)
            tid.append(int(scene.tracks.ids[req.track_index]))
            traj.append(noisy_predictions(rng, scene.tracks.states[req.track_index, 11:, :2][None],
                                          6, 1.0)[0][0])
    score = rng.dirichlet(np.ones(6), len(sid)).astype(np.float32)
    preds = Predictions(np.array(sid), np.array(tid), np.stack(traj), score)
    with tempfile.TemporaryDirectory() as tmp:
        path = write_submission(Path(tmp) / "mgtr.binproto", preds,
                                SubmissionInfo("student@example.org", "mgtr_ref"))
        raw = subprocess.run([args.oracle_python, "-c", _OFFICIAL, str(path)], check=True,
                             capture_output=True, text=True).stdout
    official = json.loads(raw)
    worst = 0.0
    for i, (s, obj, conf, xy) in enumerate(official["agents"]):
        order = np.argsort(-score[i], kind="stable")
        assert (s, obj) == (sid[i], tid[i]), (s, obj)
        assert np.array_equal(np.float32(conf), score[i][order])
        ours = preds.at_2hz()[i][order].transpose(0, 2, 1)             # (K, 2, 16)
        worst = max(worst, float(np.abs(np.array(xy, np.float32) - ours).max()))
    print(f"official protos: type {official['type']}, account {official['account']!r}, method "
          f"{official['method']!r}, uses_lidar {official['lidar']}, unknown fields "
          f"{'present' if official['unknown'] else 'none'}")
    print(f"{len(official['agents'])} agents in {len(set(sid))} scenarios read back; largest "
          f"coordinate difference {worst}")


if __name__ == "__main__":
    main()
