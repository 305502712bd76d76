# ---
# jupyter:
#   jupytext:
#     formats: ipynb,py:percent
#     text_representation:
#       extension: .py
#       format_name: percent
#   kernelspec:
#     display_name: Python 3
#     language: python
#     name: python3
# ---

# %% [markdown]
# # 1. Scenes: what a WOMD scenario holds and how `mgtr_ref` reads it
#
# **Motivation.** MGTR (Sec. IV-A of the paper) is trained and evaluated on WOMD-LiDAR: the
# Waymo Open Motion Dataset with a LiDAR sweep added to each scene. Before any model, a
# student needs to know what one scene *is*: which agents, over which time steps, on which
# map, and in which file format. Everything later in this course (polylines, tokens, the
# encoder, the decoder, the metrics) reads the container built here.
#
# **The paper's setting.** A scene lasts 9.1 s at 10 Hz: $L = 91$ steps, of which the first
# 11 (indices 0..10, "now" is index 10) are the *history* $T_h$ and the last $T = 80$ (8 s) are the
# *future* to predict. The map is a set of vector features (lane centres, road lines, road
# edges, crosswalks, ...), each a polyline of points about 0.5 m apart.
#
# **Shapes** (the letters are used everywhere in the package):
#
# | array | shape | meaning |
# |---|---|---|
# | `tracks.states` | $(A, L, 9)$ | $x, y, z$, length, width, height, heading, $v_x, v_y$ of $A$ agents |
# | `tracks.valid` | $(A, L)$ | whether the agent was observed at that step |
# | `LaneCenter.polyline` | $(N, 3)$ | points of one lane centre |
# | `signals.stop_point` | $(S, 3)$ | traffic-signal lane states, all steps flattened |
# | `lidar.points` | $(N, 4)$ | $x, y, z$, intensity of one sweep (sensor frame) |
#
# **In the book.** The [glossary](../book/glossary.md) gives every symbol used here with its name in
# the code; rows 1, 3, 4, 5 and 9 of the [deviations table](../book/deviations.md) are the choices
# its code makes where the paper is silent or differs.

# %%
import inspect

import matplotlib.pyplot as plt
import numpy as np

from mgtr_ref.course import HANDMADE, TOWN, setup

rng = setup()

# %% [markdown]
# ## Reading a file
# WOMD ships scenes as TFRecord files of `Scenario` protocol buffers. `mgtr_ref.io` reads
# them without TensorFlow. The repository includes three small hand-built scenes of a
# signalised crossroads (made by `python -m mgtr_ref.samples --out ...`).

# %%
from mgtr_ref.cli import scenario_summary
from mgtr_ref.io import read_scenarios

scenes = read_scenarios(HANDMADE)
scene = scenes[0]
print(len(scenes), "scenes; the first one:")
summary = scenario_summary(scene)
for key, value in summary.items():
    print(f"  {key}: {value}")

# %% [markdown]
# ## What the container holds
# One typed object per scene, with the shapes documented in its docstrings.

# %%
from mgtr_ref.scenario import STATE_FIELDS, LaneCenter, ObjectType

tracks = scene.tracks
print("states", tracks.states.shape, "valid", tracks.valid.shape)
print("columns:", STATE_FIELDS)
print("types:", [ObjectType(t).name for t in tracks.object_types])
t0 = scene.current_time_index
print("SDC now: x=%.2f y=%.2f heading=%.3f speed=%.2f m/s" % (
    *tracks.states[scene.sdc_track_index, t0, [0, 1, 6]],
    np.hypot(*tracks.states[scene.sdc_track_index, t0, 7:9])))
lane = scene.features_of(LaneCenter)[0]
print("first lane:", lane.polyline.shape, "points, exits to", lane.exit_lanes.tolist())
print("point spacing (m):", np.round(np.linalg.norm(np.diff(lane.polyline, axis=0), axis=1)[:3], 3))

# %% [markdown]
# ## The file format, byte by byte
# Each TFRecord record is `uint64 length | masked CRC-32C of the length | data | masked
# CRC-32C of the data`. The mask is $m(c) = ((c \gg 15) \,|\, (c \ll 17)) + \texttt{0xA282EAD8}
# \pmod{2^{32}}$. We check the first record's header by hand:

# %%
import struct

from mgtr_ref.io.tfrecord import masked_crc32c

raw = open(HANDMADE, "rb").read(12)
length, length_crc = struct.unpack("<QI", raw)
print("first record:", length, "bytes of data")
print("length checksum matches:", masked_crc32c(raw[:8]) == length_crc)

# %% [markdown]
# Inside a record, a scene holds ~20,000 map points and ~8,000 agent states. Parsing each into
# a Python object would dominate the read time, so the package decodes all of them in one
# vectorised NumPy pass (`mgtr_ref.io.wire`). This is the heart of it:

# %%
from mgtr_ref.io import wire

print(inspect.getsource(wire.decode_flat))

# %% [markdown]
# ## Check: writing then reading gives back the same scene, bit for bit

# %%
import tempfile
from pathlib import Path

from mgtr_ref.io import write_scenarios
from mgtr_ref.scenario import scenarios_equal

with tempfile.TemporaryDirectory() as tmp:
    write_scenarios(Path(tmp) / "copy.tfrecord", scenes)
    again = read_scenarios(Path(tmp) / "copy.tfrecord")
print("identical:", all(scenarios_equal(a, b) for a, b in zip(scenes, again)))
print("a changed scene is not:", scenarios_equal(scenes[0], scenes[1]))

# %% [markdown]
# ## LiDAR in the file: WOMD-LiDAR range images (field 12)
# WOMD-LiDAR adds to a scene, for each of its first 11 steps, a *frame*: the car's pose and,
# per laser, a **range image**: one row per beam, one column per firing azimuth, the range of
# each ray's return in its pixel (0: no return), then intensity, elongation and a no-label-zone
# flag. The images are quantised, delta encoded and zlib compressed (the book's *WOMD-LiDAR*
# page has every field and convention). The sample town writes its roof LiDAR exactly so,
# which is why Waymo's own utilities read our files. We decode the current frame of a town scene
# straight from the record:

# %%
from mgtr_ref.io import womd_lidar
from mgtr_ref.io.tfrecord import iter_records
from mgtr_ref.io.womd_schema import ScenarioProto

stored = ScenarioProto.FromString(next(iter_records(TOWN)).data)
frames = list(stored.compressed_frame_laser_data)
print(len(frames), "frames; lasers in each:", [names for names, _ in womd_lidar.frame_summary(frames)])
frame = womd_lidar.parse_frame(frames[10], "frame 10")
image, geometry, pixel_pose = womd_lidar.laser_range_image(frame, 0, 1, "frame 10")
print("range image (H, W, C):", image.shape, "channels", womd_lidar.RANGE_CHANNELS)
print("pixel poses (H, W, 6):", pixel_pose.shape, "channels", womd_lidar.POSE_CHANNELS)
print(f"beams from {np.degrees(geometry.beam_inclinations[0]):.1f} to "
      f"{np.degrees(geometry.beam_inclinations[-1]):.1f} degrees; {geometry.width} azimuths")

# %% [markdown]
# Row 0 is the highest beam, column 0 looks just left of straight back, and the columns turn
# clockwise, so straight ahead is the middle column. Every pixel with a range is one point:

# %%
points = womd_lidar.frame_points(frames[10])
fig, axes = plt.subplots(1, 2, figsize=(13, 4.2), gridspec_kw={"width_ratios": [2.2, 1]})
shown = axes[0].imshow(np.where(image[..., 0] > 0, image[..., 0], np.nan), aspect="auto",
                       cmap="viridis", interpolation="nearest")
axes[0].set_xticks([0, 256, 512, 768, 1023], ["back", "left", "ahead", "right", "back"])
axes[0].set_xlabel("column (firing azimuth)")
axes[0].set_ylabel("row (beam, highest first)")
axes[0].set_title("TOP laser, first return: range (white: no return)")
fig.colorbar(shown, ax=axes[0], label="range (m)")
axes[1].scatter(points.xyz[:, 0], points.xyz[:, 1], s=0.2, c=points.xyz[:, 2], cmap="viridis")
axes[1].set_aspect("equal")
axes[1].set_xlabel("x (m, vehicle frame, forward)")
axes[1].set_ylabel("y (m, left)")
axes[1].set_title(f"its {len(points.xyz)} points, coloured by height")
fig.tight_layout()
plt.show()

# %% [markdown]
# **Check:** the points decoded from the file are the scene's sweep (`scene.lidar`, which the
# reader builds from the same range image and holds in the sensor frame), to a fraction of a
# millimetre, in the same order:

# %%
town_scene = read_scenarios(TOWN)[0]
gap = np.abs(points.xyz_world() - town_scene.lidar.points_world()).max()
print("points:", len(points.xyz), "=", len(town_scene.lidar.points), "; largest gap (m):",
      f"{gap:.1e}")
assert len(points.xyz) == len(town_scene.lidar.points) and gap < 1e-4

# %% [markdown]
# ## A picture
# `draw_scenario` shows the map (lane centres dotted, white and yellow road lines, kerbs in
# black, hatched crosswalks, a speed bump in orange, a driveway with its stop sign), agents as
# oriented boxes (vehicles blue, pedestrians red, cyclists green, the self-driving car
# purple), their history, the future of the tracks to predict (dashed), the traffic signals
# at their stop lines, and the LiDAR sweep coloured by class. On the left: now (t = 1 s),
# east-west has green. On the right: t = 6 s, the signals have changed and the queued
# north-south vehicles have started.

# %%
from mgtr_ref.viz import draw_scenario, scenario_legend

fig, axes = plt.subplots(1, 3, figsize=(15, 6.5), width_ratios=(1, 1, 0.28))
draw_scenario(scene, axes[0], legend=False)
draw_scenario(scene, axes[1], time_index=60, lidar=False, legend=False,
              extent=(-60, 60, -60, 60))
axes[2].axis("off")                  # a column for the legends: marks, and the left's LiDAR
scenario_legend(axes[2], scene, beside=False)
fig.tight_layout()
plt.show()

# %% [markdown]
# ## Your own WOMD shards
# Real WOMD scenes cannot be shipped with this project (non-commercial licence). With the
# dataset downloaded, point the same reader at a shard; it streams one record at a time, so a
# 1 GB shard never sits in memory, and the older `tf.Example` files are detected and read into
# the same container:
#
# ```python
# from mgtr_ref.io import iter_scenarios
# for scene in iter_scenarios("womd/uncompressed/scenario/training/training.tfrecord-00000-of-01000"):
#     ...
# ```
#
# From the shell: `mgtr-ref info FILE` summarises a file, `mgtr-ref show FILE --out scene.png`
# draws a scene.
#
# ## Summary
# * A scene is 91 steps at 10 Hz: 11 of history (index 10 is now) and 80 to predict.
# * `Scenario` holds tracks $(A, L, 9)$ with validity, typed map features, traffic-signal
#   states and an optional LiDAR sweep.
# * `mgtr_ref.io` reads and writes WOMD TFRecords without TensorFlow, checks every CRC, and
#   round-trips exactly.
# * LiDAR lives in field 12 as WOMD-LiDAR range images: one row per beam, one column per
#   azimuth, a range per pixel; `mgtr_ref.io.womd_lidar` decodes them as Waymo's tools do.
#
# ## Exercises
# 1. Which agents of `scene` are invalid at some step, and at which steps? Why would WOMD have
#    such agents?
# 2. Compute each agent's speed at the current step from $v_x, v_y$, and compare it with the
#    distance it travels between steps 9 and 10 divided by 0.1 s.
# 3. Flip one byte in a copy of the sample file and read it. Which error do you get, and what
#    does it tell you?
# 4. Draw the scene at every second from 0 to 9 s. When does each signal change?
