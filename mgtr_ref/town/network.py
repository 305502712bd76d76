"""Road networks for the sample towns, made by Eclipse SUMO's own ``netgenerate``.

A ``TownSpec`` describes one town: its layout (``grid``, ``spider`` (radial) or ``random``
(irregular)), its size, lanes per direction, speed limit and which junctions get traffic
lights. ``build_network(spec, directory)`` runs ``netgenerate`` with sidewalks, pedestrian
crossings, bike lanes and rounded junction corners, adds footpaths across blocks (straight, or
winding where ``footpath_meander`` > 0: ``footpath_shape``), and returns the path of the
``.net.xml`` file; ``load_network`` reads it with ``sumolib`` (internal junction lanes and
pedestrian connections included). ``random_town(rng, name)`` draws varied specs.

Everything is seeded: the same spec gives the same network, byte for byte.

Taught in notebook 02 (``notebooks/02_sample_town.ipynb``).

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
    footpaths: int = 3            # pedestrian paths across blocks (parks): not in the map
    footpath_meander: float = 0.0  # m: how far a footpath winds off the straight line (0: none)
    curved_fraction: float = 0.3  # share of long two-way roads bent into a curve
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


def _crosses(a: np.ndarray, b: np.ndarray, segments: np.ndarray) -> bool:
    """Does the open segment a-b cross any of (S, 2, 2) segments (touching ends excluded)?"""
    p, r = segments[:, 0], segments[:, 1] - segments[:, 0]
    s = b - a
    denom = r[:, 0] * s[1] - r[:, 1] * s[0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = ((a[0] - p[:, 0]) * s[1] - (a[1] - p[:, 1]) * s[0]) / denom
        u = ((a[0] - p[:, 0]) * r[:, 1] - (a[1] - p[:, 1]) * r[:, 0]) / denom
    return bool(((t > 0.02) & (t < 0.98) & (u > 0.02) & (u < 0.98)).any())


def curved_shapes(net, fraction: float, rng) -> dict[str, list]:
    """New shapes for a share of the two-way roads of 80 m or more: a smooth bend whose bulge
    is 5-12 % of the road's length, the same curve (reversed) for both directions."""
    shapes = {}
    for edge in sorted((e for e in net.getEdges() if e.getFunction() == ""),
                       key=lambda e: e.getID()):
        back = [r for r in edge.getToNode().getOutgoing() if r.getToNode() == edge.getFromNode()]
        if (edge.getID() in shapes or not back or back[0].getID() in shapes
                or rng.random() >= fraction):
            continue
        a = np.array(edge.getFromNode().getCoord()[:2])
        b = np.array(edge.getToNode().getCoord()[:2])
        length = float(np.hypot(*(b - a)))
        if length < 80:
            continue
        normal = np.array([-(b - a)[1], (b - a)[0]]) / length
        t = np.linspace(0, 1, 9)
        bulge = rng.uniform(0.05, 0.12) * length * rng.choice([-1, 1])
        points = a + t[:, None] * (b - a) + (np.sin(np.pi * t) * bulge)[:, None] * normal
        shapes[edge.getID()] = points.tolist()
        shapes[back[0].getID()] = points[::-1].tolist()
    return shapes


def _write_curves(shapes: dict, path: Path) -> None:
    rows = [f'    <edge id="{edge}" shape="{" ".join(f"{x:.2f},{y:.2f}" for x, y in pts)}"/>'
            for edge, pts in shapes.items()]
    path.write_text("<edges>\n" + "\n".join(rows) + "\n</edges>\n")


def footpath_shape(a: np.ndarray, b: np.ndarray, meander: float, rng) -> np.ndarray:
    """(N, 2) points of a footpath from ``a`` to ``b``: straight where ``meander`` is 0, else a
    winding park path, off the straight line by up to ``meander`` m in bends about 25-40 m
    long (a sine with a seeded wavelength and phase, tapered to 0 at both ends)."""
    length = float(np.hypot(*(b - a)))
    if meander <= 0 or length < 1.0:
        return np.stack([a, b])
    t = np.linspace(0, 1, max(int(length / 2.5), 2) + 1)
    wavelength = rng.uniform(25.0, 40.0)
    phase = rng.uniform(0, 2 * np.pi)
    normal = np.array([-(b - a)[1], (b - a)[0]]) / length
    offset = meander * np.sin(2 * np.pi * t * length / wavelength + phase) * np.sin(np.pi * t)
    return a + t[:, None] * (b - a) + offset[:, None] * normal


def footpath_edges(net, count: int, rng, shapes: dict | None = None,
                   meander: float = 0.0) -> list[tuple[str, str, np.ndarray]]:
    """Junctions to join by a footpath through a block, with its shape (``footpath_shape``):
    60-250 m apart, not joined by a road, and crossing no road on the way (a path through a
    park or a plaza). ``shapes``: road shapes that replace the network's (curved roads)."""
    roads = [e for e in net.getEdges() if e.getFunction() == ""]
    shapes = shapes or {}
    segments = np.array([seg for e in roads for seg in
                         zip(shapes.get(e.getID(), e.getShape())[:-1],
                             shapes.get(e.getID(), e.getShape())[1:], strict=True)], np.float64)
    nodes = sorted((n for n in net.getNodes() if n.getType() != "dead_end"),
                   key=lambda n: n.getID())
    joined = {frozenset((e.getFromNode().getID(), e.getToNode().getID())) for e in roads}
    pairs, taken = [], set()
    for i in rng.permutation(len(nodes)):  # random first junction, nearest fitting partner
        a = np.array(nodes[i].getCoord()[:2])
        for j in np.argsort([np.hypot(*(np.array(n.getCoord()[:2]) - a)) for n in nodes]):
            b = np.array(nodes[j].getCoord()[:2])
            pair = frozenset((nodes[i].getID(), nodes[j].getID()))
            if not (60 <= np.hypot(*(b - a)) <= 250 and pair not in joined
                    and pair not in taken):
                continue
            path = footpath_shape(a, b, meander, rng) if meander > 0 else np.stack([a, b])
            if not any(_crosses(p, q, segments) for p, q in zip(path[:-1], path[1:],
                                                                 strict=True)):
                pairs.append((nodes[i].getID(), nodes[j].getID(), path))
                taken.add(pair)
                break
        if len(pairs) >= count:
            break
    return pairs


def _write_footpaths(pairs, path: Path) -> None:
    rows = []
    for k, (a, b, points) in enumerate(pairs):
        shape = (f' shape="{" ".join(f"{x:.2f},{y:.2f}" for x, y in points)}"'
                 if len(points) > 2 else "")
        rows.append(f'    <edge id="footpath{k}" from="{a}" to="{b}" numLanes="1" width="2.5"'
                    f' speed="3" allow="pedestrian" spreadType="center"{shape}/>')
    path.write_text("<edges>\n" + "\n".join(rows) + "\n</edges>\n")


def _run(spec: TownSpec, args: list[str], out: Path) -> None:
    done = subprocess.run(args, capture_output=True, text=True, env={**os.environ})
    if done.returncode != 0 or not out.exists():
        raise RuntimeError(f"{spec.name}: {Path(args[0]).name} failed: "
                           f"{done.stderr.strip()[-500:]}")


def _draft_args(spec: TownSpec, draft: Path) -> list[str]:
    """The ``netgenerate`` command of the first pass."""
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
    return args


def build_network(spec: TownSpec, directory) -> Path:
    """Make ``directory/<name>.net.xml`` (module docstring).

    Two passes: ``netgenerate`` builds the roads with all-way-stop junctions, sidewalks,
    crossings and bike lanes; ``netconvert`` then puts traffic lights on a seeded random share
    (``signal_fraction``) of the junctions where three or more roads meet, bends a share of
    the roads (``curved_shapes``) and adds ``footpaths`` pedestrian-only paths across blocks
    (``footpath_edges``)."""
    directory = Path(directory)
    draft, out = directory / f"{spec.name}.draft.net.xml", directory / f"{spec.name}.net.xml"
    _run(spec, _draft_args(spec, draft), draft)
    net = load_network(draft)
    junctions = sorted(n.getID() for n in net.getNodes()
                       if len({e.getID() for e in n.getIncoming() + n.getOutgoing()
                               if e.getFunction() == ""}) >= 5)   # 3+ two-way roads
    rng = np.random.default_rng(spec.seed)
    signals = [j for j in junctions if rng.random() < spec.signal_fraction]
    args = [sumo_binary("netconvert"), "-s", str(draft), "--crossings.guess", "true",
            "--crossings.guess.speed-threshold", "40", "--junctions.corner-detail", "5",
            "--no-turnarounds", "true", "-o", str(out)]
    curves = curved_shapes(net, spec.curved_fraction, rng)
    pairs = footpath_edges(net, spec.footpaths, rng, curves, spec.footpath_meander)
    extra = []
    if curves:
        extra.append(directory / f"{spec.name}.curves.edg.xml")
        _write_curves(curves, extra[-1])
    if pairs:
        extra.append(directory / f"{spec.name}.footpaths.edg.xml")
        _write_footpaths(pairs, extra[-1])
    if extra:
        args += ["-e", ",".join(str(p) for p in extra)]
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
                    bike_lanes=bool(rng.random() < 0.5), footpaths=int(rng.integers(2, 6)),
                    seed=int(rng.integers(1 << 30)))
