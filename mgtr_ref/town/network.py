"""Road networks for the sample towns, made by Eclipse SUMO's own ``netgenerate``.

A ``TownSpec`` describes one town: its layout (``grid``, ``spider`` (radial) or ``random``
(irregular)), its size, lanes per direction, speed limit and which junctions get traffic
lights. ``build_network(spec, directory)`` runs ``netgenerate`` with sidewalks, pedestrian
crossings, bike lanes and rounded junction corners, and returns the path of the ``.net.xml``
file; ``load_network`` reads it with ``sumolib`` (internal junction lanes and pedestrian
connections included). ``random_town(rng, name)`` draws varied specs.

Everything is seeded: the same spec gives the same network, byte for byte.

Deviations from the paper: none (the paper uses real WOMD scenes; see ``book/deviations.md``).
"""
from __future__ import annotations

import os
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np

LAYOUTS = ("grid", "spider", "random")


def sumo_binary(name: str) -> str:
    """Path of a SUMO program (``netgenerate``, ``sumo``) from the ``eclipse-sumo`` package."""
    import sumo  # the eclipse-sumo wheel

    path = Path(sumo.SUMO_HOME) / "bin" / name
    if not path.exists():
        raise FileNotFoundError(f"{path}: SUMO program not found (pip install eclipse-sumo)")
    return str(path)


@dataclass(frozen=True)
class TownSpec:
    """One town's road network (all lengths in metres, speeds in m/s)."""

    name: str
    layout: str = "grid"          # grid | spider | random
    size: int = 4                 # grid: junctions per side; spider: arms; random: iterations/10
    spacing: float = 120.0        # grid street length, spider ring distance, random min distance
    lanes: int = 2                # lanes per direction (1-4)
    random_lanes: bool = False    # draw each edge's lane count from 1..lanes
    speed: float = 13.9           # speed limit (m/s), 8.3 (30 km/h) to 25 (90 km/h)
    signal_fraction: float = 0.5  # share of junctions (3+ roads) with traffic lights; the others
                                  # are all-way stops
    bike_lanes: bool = False      # add bike lanes
    seed: int = 0

    def __post_init__(self) -> None:
        if self.layout not in LAYOUTS:
            raise ValueError(f"{self.name}: layout must be one of {LAYOUTS}, got {self.layout!r}")
        if not 1 <= self.lanes <= 4:
            raise ValueError(f"{self.name}: lanes must be 1-4, got {self.lanes}")


def _layout_args(spec: TownSpec) -> list[str]:
    if spec.layout == "grid":
        return ["--grid", "--grid.number", str(spec.size), "--grid.length", str(spec.spacing),
                "--grid.attach-length", str(spec.spacing / 2)]
    if spec.layout == "spider":
        return ["--spider", "--spider.arm-number", str(spec.size), "--spider.circle-number", "3",
                "--spider.space-radius", str(spec.spacing), "--spider.omit-center"]
    return ["--rand", "--rand.iterations", str(spec.size * 10), "--rand.min-distance",
            str(spec.spacing * 0.6), "--rand.max-distance", str(spec.spacing * 1.6),
            "--rand.min-angle", "45", "--rand.connectivity", "0.9",
            "--rand.neighbor-dist1", "0", "--rand.neighbor-dist2", "1"]


def _run(spec: TownSpec, args: list[str], out: Path) -> None:
    done = subprocess.run(args, capture_output=True, text=True, env={**os.environ})
    if done.returncode != 0 or not out.exists():
        raise RuntimeError(f"{spec.name}: {Path(args[0]).name} failed: "
                           f"{done.stderr.strip()[-500:]}")


def build_network(spec: TownSpec, directory) -> Path:
    """Make ``directory/<name>.net.xml`` (module docstring).

    Two passes: ``netgenerate`` builds the roads with all-way-stop junctions, sidewalks,
    crossings and bike lanes; ``netconvert`` then puts traffic lights on a seeded random share
    (``signal_fraction``) of the junctions where three or more roads meet."""
    directory = Path(directory)
    draft, out = directory / f"{spec.name}.draft.net.xml", directory / f"{spec.name}.net.xml"
    args = [sumo_binary("netgenerate"), *_layout_args(spec),
            "--default.lanenumber", str(spec.lanes), "--default.speed", str(spec.speed),
            "--default.junctions.type", "allway_stop",
            "--sidewalks.guess", "true", "--sidewalks.guess.max-speed", "40",
            "--sidewalks.guess.min-speed", "0", "--crossings.guess", "true",
            "--crossings.guess.speed-threshold", "40",
            "--default.junctions.radius", "6", "--junctions.corner-detail", "5",
            "--no-turnarounds", "true", "--seed", str(spec.seed), "-o", str(draft)]
    if spec.random_lanes:
        args.append("--random-lanenumber")
    if spec.bike_lanes:
        args += ["--bikelanes.guess", "true", "--bikelanes.guess.max-speed", "40",
                 "--bikelanes.guess.min-speed", "0"]
    _run(spec, args, draft)
    net = load_network(draft)
    junctions = sorted(n.getID() for n in net.getNodes()
                       if len({e.getID() for e in n.getIncoming() + n.getOutgoing()
                               if e.getFunction() == ""}) >= 5)   # 3+ two-way roads
    rng = np.random.default_rng(spec.seed)
    signals = [j for j in junctions if rng.random() < spec.signal_fraction]
    args = [sumo_binary("netconvert"), "-s", str(draft), "--crossings.guess", "true",
            "--crossings.guess.speed-threshold", "40", "--junctions.corner-detail", "5",
            "--no-turnarounds", "true", "-o", str(out)]
    if signals:
        args += ["--tls.set", ",".join(signals)]
    _run(spec, args, out)
    draft.unlink()
    return out


def load_network(path):
    """The network as a ``sumolib`` object, with internal lanes and pedestrian connections."""
    import sumolib

    return sumolib.net.readNet(str(path), withInternal=True, withPedestrianConnections=True)


def random_town(rng: np.random.Generator, name: str) -> TownSpec:
    """A varied town: layout, 1-4 lanes, 30-90 km/h, signals at some junctions, bike lanes."""
    layout = LAYOUTS[int(rng.integers(len(LAYOUTS)))]
    lanes = int(rng.choice([1, 2, 2, 3, 4]))
    speed = float(rng.choice([8.33, 11.1, 13.9, 16.7, 19.4, 25.0]))
    size = {"grid": int(rng.integers(3, 6)), "spider": int(rng.integers(5, 8)),
            "random": int(rng.integers(3, 6))}[layout]
    return TownSpec(name=name, layout=layout, size=size, spacing=float(rng.uniform(90, 180)),
                    lanes=lanes, random_lanes=bool(rng.random() < 0.4), speed=speed,
                    signal_fraction=float(rng.uniform(0.3, 0.8)),
                    bike_lanes=bool(rng.random() < 0.5), seed=int(rng.integers(1 << 30)))
