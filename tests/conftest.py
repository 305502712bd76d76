"""Shared fixtures: the included sample file and the real WOMD samples (skipped when absent)."""
import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SAMPLE_FILE = ROOT / "data_samples" / "handmade_intersection.tfrecord"
REAL_WOMD = ROOT.parent / "shared" / "data" / "real" / "womd"


def teacher_solutions():
    """The teachers' worked solutions, ``book/teacher/solutions.py`` (not a package module)."""
    spec = importlib.util.spec_from_file_location("solutions",
                                                  ROOT / "book" / "teacher" / "solutions.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def real_file(name: str) -> Path:
    """A file of ../shared/data/real/womd, or a skip saying why it is not there."""
    path = REAL_WOMD / name
    if not path.is_file():
        pytest.skip(f"real WOMD sample {path} is absent (licensed data, not shipped)")
    return path


@pytest.fixture(scope="session")
def sample_scene():
    from mgtr_ref.samples import make_intersection_scene

    return make_intersection_scene(0)


@pytest.fixture(scope="session")
def town_scene():
    """One freshly simulated sample-town scene (its sweep never written to a file)."""
    from mgtr_ref.town.simulate import SimulationConfig, town_scenes

    return town_scenes(0, 11, SimulationConfig(scenes_per_town=1))[1][0]
