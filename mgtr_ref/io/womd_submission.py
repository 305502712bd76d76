"""Write (and read back) a Waymo motion-challenge submission from the project's predictions.

The challenge server takes ``MotionChallengeSubmission`` protos (``motion_submission.proto``):
per scenario, per agent to predict, at most 6 ``ScoredTrajectory`` of 16 points at 2 Hz
(0.5 ... 8.0 s after the current step), plus account and method fields. We write one serialized
message per file (the server accepts a ``.tar.gz`` of such files; ``tar czf submission.tar.gz
*.binproto``). The schema is this project's own, built from the public field numbers
(``mgtr_ref.io.womd_schema``).

Choices: 10 Hz trajectories are subsampled to 2 Hz (indices 4, 9, ..., 79); with more than 6
modes the 6 highest-scored are written, highest first; confidences are written as given.

Deviations from the paper: none (not part of the paper).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from google.protobuf.message import DecodeError

from mgtr_ref.io.womd_schema import SubmissionProto
from mgtr_ref.predictions import Predictions
from mgtr_ref.utils import atomic_file

MOTION_PREDICTION = 1   # MotionChallengeSubmission.SubmissionType
MAX_TRAJECTORIES = 6    # per agent, as the challenge allows


@dataclass(frozen=True)
class SubmissionInfo:
    """The account and method fields of a submission (all shown on the leaderboard)."""

    account_name: str
    unique_method_name: str
    authors: tuple[str, ...] = ()
    affiliation: str = ""
    description: str = ""
    method_link: str = ""
    uses_lidar_data: bool = True             # MGTR uses LiDAR (paper Sec. III-A)
    uses_camera_data: bool = False
    uses_public_model_pretraining: bool = False
    public_model_names: tuple[str, ...] = field(default_factory=tuple)
    num_model_parameters: str = ""


def build_submission(predictions: Predictions, info: SubmissionInfo) -> SubmissionProto:
    """The ``MotionChallengeSubmission`` message for ``predictions`` (module docstring)."""
    if not info.account_name or not info.unique_method_name:
        raise ValueError("submission: account_name and unique_method_name must not be empty")
    msg = SubmissionProto(submission_type=MOTION_PREDICTION, account_name=info.account_name,
                          unique_method_name=info.unique_method_name, authors=list(info.authors),
                          affiliation=info.affiliation, description=info.description,
                          method_link=info.method_link, uses_lidar_data=info.uses_lidar_data,
                          uses_camera_data=info.uses_camera_data,
                          uses_public_model_pretraining=info.uses_public_model_pretraining,
                          public_model_names=list(info.public_model_names),
                          num_model_parameters=info.num_model_parameters)
    trajectories = predictions.at_2hz()                                 # (P, K, 16, 2)
    by_scenario: dict[str, list[int]] = {}
    for i, sid in enumerate(predictions.scenario_id.tolist()):
        by_scenario.setdefault(sid, []).append(i)
    for sid, rows in by_scenario.items():  # one ChallengeScenarioPredictions per scenario
        scenario = msg.scenario_predictions.add(scenario_id=sid)
        for i in rows:
            agent = scenario.single_predictions.predictions.add(
                object_id=int(predictions.track_id[i]))
            order = np.argsort(-predictions.score[i], kind="stable")[:MAX_TRAJECTORIES]
            for k in order:
                scored = agent.trajectories.add(confidence=float(predictions.score[i, k]))
                scored.trajectory.center_x.extend(trajectories[i, k, :, 0].tolist())
                scored.trajectory.center_y.extend(trajectories[i, k, :, 1].tolist())
    return msg


def write_submission(path, predictions: Predictions, info: SubmissionInfo) -> Path:
    """Serialize the submission to ``path`` atomically; returns the path."""
    path = Path(path)
    data = build_submission(predictions, info).SerializeToString()
    with atomic_file(path) as fh:
        fh.write(data)
    return path


def read_submission(path) -> tuple[SubmissionInfo, Predictions]:
    """Parse a submission file back into its info and 2 Hz ``Predictions``.

    Raises ``ValueError`` naming the file (and the scenario and object) when it is not a
    well-formed single-agent submission with the same number of trajectories per agent."""
    path = Path(path)
    try:
        msg = SubmissionProto.FromString(path.read_bytes())
    except (OSError, DecodeError) as exc:
        raise ValueError(f"{path}: not a MotionChallengeSubmission: {exc}") from exc
    info = SubmissionInfo(**{f: (tuple(getattr(msg, f)) if f in ("authors", "public_model_names")
                                 else getattr(msg, f))
                             for f in SubmissionInfo.__dataclass_fields__})
    sid, tid, traj, score = [], [], [], []
    for scenario in msg.scenario_predictions:
        for agent in scenario.single_predictions.predictions:
            where = f"{path}: scenario {scenario.scenario_id} object {agent.object_id}"
            xy = [np.stack([t.trajectory.center_x, t.trajectory.center_y], -1)
                  for t in agent.trajectories]
            if not xy or any(p.shape != (16, 2) for p in xy):
                raise ValueError(f"{where}: needs 1-6 trajectories of 16 points")
            sid.append(scenario.scenario_id)
            tid.append(agent.object_id)
            traj.append(np.stack(xy))
            score.append([t.confidence for t in agent.trajectories])
    if len({len(s) for s in score}) > 1:
        raise ValueError(f"{path}: agents have different numbers of trajectories")
    if not traj:
        return info, Predictions(np.array([], str), np.zeros(0, np.int64),
                                 np.zeros((0, 1, 16, 2), np.float32), np.zeros((0, 1), np.float32))
    return info, Predictions(np.array(sid), np.array(tid), np.stack(traj), np.array(score))
