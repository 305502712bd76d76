"""Agreement with the official Waymo motion-metrics op on the golden fixtures.

The fixtures (``tests/fixtures/metrics``) hold the op's inputs for 53 varied cases and what the
official op (``waymo-open-dataset-tf-2-12-0==1.6.7``) returned for them, soft mAP included
(``make_fixtures.py`` explains how soft mAP is obtained from the op). Regenerate them with that
script; these tests need neither TensorFlow nor the oracle environment.
"""
import json
from pathlib import Path

import numpy as np
import pytest

from mgtr_ref.metrics import METRICS, check_inputs, compute_motion_metrics

FIXTURES = Path(__file__).parent / "fixtures" / "metrics"
EXPECTED = json.loads((FIXTURES / "expected.json").read_text())


def _case(name: str) -> dict:
    with np.load(FIXTURES / "cases.npz") as f:
        return {key.split("/", 1)[1]: f[key] for key in f.files if key.startswith(name + "/")}


def test_fixtures_cover_at_least_fifty_cases_and_every_metric():
    assert len(EXPECTED) >= 50
    for result in EXPECTED.values():
        assert set(result) == set(METRICS)
    # The cases exercise what they claim: absent types (-1), overlaps, soft != hard mAP.
    values = [(m, v) for r in EXPECTED.values() for m in r for v in r[m].values()]
    assert any(v == -1 for _, v in values)
    assert any(m == "OverlapRate" and v > 0 for m, v in values)
    assert any(r["mAP"] != r["SoftmAP"] for r in EXPECTED.values())


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_agrees_with_official_op(name):
    ours = compute_motion_metrics(check_inputs(_case(name), name)).official_dict()
    for metric, per_breakdown in EXPECTED[name].items():
        for breakdown, official in per_breakdown.items():
            assert abs(ours[metric][breakdown] - official) <= 1e-6, (metric, breakdown)
