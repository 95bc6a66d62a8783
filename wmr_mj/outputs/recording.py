"""Rerun recordings (rerun-sdk 0.41) of one or many runs, for side-by-side replay.

One .rrd holds every run passed in (one for `wmr-mj run`, both plants for `wmr-mj run --plant
both`, all 36 for `wmr-mj paper`), plus a default blueprint: per trajectory and disturbance a tab
with a top view of the world and the track errors beside it, every run of the tab overlaid.

Entity layout (all time-varying data on the duration timeline `sim_time`, simulated seconds):

    world                                          static ViewCoordinates (right-handed, z up)
    world/environment/cylinders, .../boxes         static obstacles (once), shared by all
    world/environment/<trajectory>/cylinders, ...  or per trajectory (obstacles given as a dict)
    world/reference/<trajectory>                   static LineStrips3D of the reference of P, z = 0
    world/<trajectory>/<plant>/<controller>/<disturbance>/
        path_p, path_a      LineStrips3D, one segment per row (previous sample -> this one): with
                            the world view's visible time range (-inf, cursor] the path grows as
                            the replay plays, and a user can narrow it to a trailing window
        robot               Transform3D of A (translation, yaw) per row + a static Boxes3D
                            footprint reaching from A to P: transforms resolve at the time cursor
                            even in range views, so one box moves along the path
        events              TextLog "diverged at t" (only for a diverged run)
    plots/<trajectory>/<disturbance>/<plant>/<controller>/
        err_x, err_y, err_pos                          reference − actual P, m
        torque/{right,left}, disturbance/{right,left}  N·m
        estimate/{right,left}                          N·m (absent when the AFC estimate is all NaN)
        inertia/{right,left}                           kg·m²
        wheel_speed/{right,left}                       rad/s

Decimation is a strided slice of the log passed in: rows 0, s, 2s, ... below the end of the
valid data, with s = max(1, round(1 / (hz · dt))), dt the spacing of the log's rows (its 0-d `dt`
entry if it has one, as timeseries.npz does, else that of its times), and hz the rate of the
entity's kind (`Rates`). A run of N valid samples therefore gives ceil(N / s) rows on each
temporal entity of that kind (360,001 samples at 1 ms and 50 Hz: s = 20, 18,001 rows). The valid
data end at the first non-finite t, p or pose row, at `diverged_at`, or at the shortest array,
whichever comes first. The log may be the control-rate one or already decimated (`wmr-mj run`
passes the 50 Hz rows of its full-rate log, of which the 5 Hz ones are every 10th: the same
rows as from the full log). Metrics are computed elsewhere at the full rate.

Rates of `wmr-mj run`'s run.rrd (RUN_RATES), chosen for what each kind is looked at for:
- the robot's pose, 50 Hz: the viewer shows the latest pose at the time cursor, without
  interpolation, so this is the motion's frame rate when played at 1x (at the default 10x, 500
  poses a second of playback); at the paper's speeds (at most 0.15 m/s) a pose is at most 3 mm
  from the last, a few pixels even with the view zoomed to the robot.
- the drawn paths and the reference's points, 5 Hz: segments of at most 3 cm at those speeds; on
  the 5 m circle a chord is within 25 um of its arc, and a path's tip trails the robot by at most
  0.2 s.
- the scalar series, 5 Hz: 1,800 points in 360 s, 31 per period of the paper's 1 rad/s
  disturbance. Content faster than 2.5 Hz aliases (the sampled AFC loop's step-to-step chatter):
  the recording is for looking; the metrics see every step, and timeseries.npz holds every step
  with `output.timeseries_hz = 0` (`--full-rate`).
`paper` writes paper.rrd with its own rates and only what its views compare
(outputs/report.py).

Cost of a 360 s MuJoCo run at these rates: 1.5 MB (it was 7 MB with every entity at 50 Hz).
Each temporal entity carries its own row ids and time column, so the 13 scalar series cost
most of the recording's time; the component columns are built straight from Arrow, as rerun's
archetype column builders cost as much again in conversions.
"""

from __future__ import annotations

import functools
import math
import os
import uuid
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from wmr_mj.errors import OutputError
from wmr_mj.outputs.files import atomic_write_bytes
from wmr_mj.registry import CONTROLLERS

TIMELINE = "sim_time"
RECORDING_HZ = 50.0  # the default rate of a recording's robot pose
PATH_HZ = 5.0  # ... of its drawn paths (and the reference's points)
SERIES_HZ = 5.0  # ... of its scalar series
APPLICATION_ID = "wmr-mj"
# Whether this process has made a recording: rerun then prints an error line in each forked
# child that records (wmr_mj/pool.py forks no more).
RECORDED = False

# Colours of controllers registered without one (wmr_mj/registry.py gives the built-ins theirs).
_FALLBACK_COLORS = [(148, 103, 189), (140, 86, 75), (227, 119, 194), (127, 127, 127)]
REFERENCE_COLOR = (90, 90, 90)
OBSTACLE_COLOR = (160, 160, 170)

# z of the drawn paths: the reference lies on the ground grid (z = 0); the actual paths sit just
# above it so that they are not hidden by it (z-fighting).
_Z_P = 0.004
_Z_A = 0.002
_STRIP_CHUNK_ROWS = 512
# Upper bound of rerun's encoding of a recording held in memory: far beyond what encoding takes,
# there only so that a fault in rerun cannot hang a command.
FLUSH_TIMEOUT_S = 60.0

Run = tuple[Mapping[str, Any], Mapping[str, np.ndarray]]
Obstacles = Sequence[Mapping[str, Any]]


@dataclass(frozen=True)
class Rates:
    """The rates (Hz) a recording decimates its temporal entities to (None or 0: every
    sample): `pose` the robot's Transform3D, `path` the path strips (and the static reference's
    points), `series` the scalar series. The module docstring says why each is what it is."""

    pose: float | None = RECORDING_HZ
    path: float | None = PATH_HZ
    series: float | None = SERIES_HZ

    @classmethod
    def of(cls, rates: Rates | float | None) -> Rates:
        """`rates` itself, or one rate for every entity."""
        return rates if isinstance(rates, Rates) else cls(rates, rates, rates)


RUN_RATES = Rates()  # what `wmr-mj run` records in run.rrd


def controller_color(controller: str) -> tuple[int, int, int]:
    """The RGB colour of a controller, stable across figures and recordings."""
    color = CONTROLLERS.meta(controller).get("color")
    if color is not None:
        return tuple(int(c) for c in color)  # type: ignore[return-value]
    return _FALLBACK_COLORS[sum(map(ord, controller)) % len(_FALLBACK_COLORS)]


def _shade(rgb: tuple[int, int, int], plant: str) -> tuple[int, int, int]:
    # The analytic plant is drawn lighter than the mujoco plant, so both fit in one view.
    if plant == "analytic":
        return tuple(int(c + 0.45 * (255 - c)) for c in rgb)  # type: ignore[return-value]
    return rgb


def _darker(rgb: tuple[int, int, int], f: float = 0.6) -> tuple[int, int, int]:
    return tuple(int(c * f) for c in rgb)  # type: ignore[return-value]


def valid_length(meta: Mapping[str, Any], log: Mapping[str, np.ndarray]) -> int:
    """Number of leading samples of a run that hold data (see the module docstring)."""
    t = np.asarray(log["t"], dtype=float)
    p = np.asarray(log["p"], dtype=float)
    pose = np.asarray(log["pose"], dtype=float)
    n = min(len(t), len(p), len(pose), len(log["ref"]))
    t, p, pose = t[:n], p[:n], pose[:n]
    # Whole-array reductions first: a row-wise test over 360k rows costs ~20 ms, most runs are
    # finite throughout, and only a diverged one needs the search for its first bad row.
    if np.isfinite(t).all() and np.isfinite(p).all() and np.isfinite(pose).all():
        end = n
    else:
        finite = np.isfinite(t) & np.isfinite(p).all(axis=1) & np.isfinite(pose).all(axis=1)
        end = int(np.argmin(finite)) if not finite.all() else n
    diverged_at = meta.get("diverged_at")
    if diverged_at is not None and math.isfinite(float(diverged_at)):
        end = min(end, int(np.searchsorted(t[:end], float(diverged_at), side="right")))
    return end


def stride_for(dt: float, decimate_to_hz: float | None) -> int:
    """Stride of the slice that brings samples `dt` apart down to about decimate_to_hz (None, 0
    or a rate above 1/dt: 1, every sample)."""
    if decimate_to_hz is None or decimate_to_hz <= 0 or not (math.isfinite(dt) and dt > 0):
        return 1
    return max(1, int(round(1.0 / (decimate_to_hz * dt))))


def decimation_stride(t: np.ndarray, decimate_to_hz: float | None) -> int:
    """Stride of the slice that brings a log sampled at times t down to about decimate_to_hz."""
    t = np.asarray(t, dtype=float)
    if len(t) < 2:
        return 1
    return stride_for(float((t[-1] - t[0]) / (len(t) - 1)), decimate_to_hz)


def _log_stride(log: Mapping[str, np.ndarray], end: int, decimate_to_hz: float | None) -> int:
    """The stride for this log: from its 0-d `dt` (the spacing of its rows, which
    timeseries.npz carries) if it has one, else from the spacing of its first `end` times."""
    dt = log.get("dt")
    if dt is not None and np.ndim(dt) == 0:
        return stride_for(float(dt), decimate_to_hz)
    return decimation_stride(np.asarray(log["t"][:end], dtype=float), decimate_to_hz)


def recorded_slice(meta: Mapping[str, Any], log: Mapping[str, np.ndarray],
                   decimate_to_hz: float | None = RECORDING_HZ) -> slice:
    """The slice of the log that `record_runs` writes for this run's entities of a kind recorded
    at `decimate_to_hz` (a rate of `Rates`): 0:end:stride."""
    end = valid_length(meta, log)
    return slice(0, end, _log_stride(log, end, decimate_to_hz))


def recorded_indices(meta: Mapping[str, Any], log: Mapping[str, np.ndarray],
                     decimate_to_hz: float | None = RECORDING_HZ) -> np.ndarray:
    """Indices into the log of the rows that `record_runs` writes for this run's entities of a
    kind recorded at `decimate_to_hz`."""
    return np.arange(len(log["t"]))[recorded_slice(meta, log, decimate_to_hz)]


def _finite_prefix(a: np.ndarray) -> int:
    """Number of leading rows of `a` without a NaN or infinity."""
    if np.isfinite(a).all():  # one whole-array reduction: the common case, finite throughout
        return len(a)
    ok = np.isfinite(a) if a.ndim == 1 else np.isfinite(a).all(axis=1)
    return int(np.argmin(ok))


class _Times:
    """A time column on `sim_time` (rerun's TimeColumnLike) that slices without re-encoding."""

    def __init__(self, t: np.ndarray | None = None, *, arrow: Any = None) -> None:
        import pyarrow as pa

        if arrow is None:
            # Whole nanoseconds by rounding: rerun's own float path truncates, which turns 0.3 s
            # into 299,999,999 ns and breaks exact look-ups by time.
            ns = np.rint(np.asarray(t, dtype=float) * 1e9).astype(np.int64)
            arrow = pa.array(ns.view("timedelta64[ns]"), pa.duration("ns"))
        self._arrow = arrow

    def __len__(self) -> int:
        return len(self._arrow)

    def slice(self, start: int, length: int) -> _Times:
        return _Times(arrow=self._arrow.slice(start, length))

    def timeline_name(self) -> str:
        return TIMELINE

    def as_arrow_array(self) -> Any:
        return self._arrow


class _Arrow:
    """An Arrow array as a rerun component batch (what ComponentColumn wraps)."""

    def __init__(self, array: Any) -> None:
        self._array = array

    def as_arrow_array(self) -> Any:
        return self._array


def _column(descriptor: Any, array: Any, offsets: np.ndarray) -> Any:
    """One component column, one `array` element per row, built straight from Arrow.

    What `Archetype.columns` makes too, without its per-call conversions and validation (a few
    ms for each of a run's 17 temporal entities): the data are ours and already typed."""
    import rerun as rr

    return rr.ComponentColumn(descriptor, _Arrow(array), offsets=offsets[:len(array) + 1])


def _run_key(meta: Mapping[str, Any]) -> tuple[str, str, str, str]:
    return (str(meta["trajectory"]), str(meta["plant"]), str(meta["controller"]),
            str(meta["disturbance"]))


def world_path(meta: Mapping[str, Any]) -> str:
    """Entity prefix of a run in the world: world/<trajectory>/<plant>/<controller>/<dist>."""
    traj, plant, ctrl, dist = _run_key(meta)
    return f"world/{traj}/{plant}/{ctrl}/{dist}"


def plots_path(meta: Mapping[str, Any]) -> str:
    """Entity prefix of a run's series: plots/<trajectory>/<disturbance>/<plant>/<controller>."""
    traj, plant, ctrl, dist = _run_key(meta)
    return f"plots/{traj}/{dist}/{plant}/{ctrl}"


def _obstacle_groups(obstacles: Obstacles | Mapping[str, Obstacles] | None
                     ) -> dict[str | None, list[Mapping[str, Any]]]:
    """{None: shared obstacles} or {trajectory: its obstacles}."""
    if obstacles is None:
        return {}
    if isinstance(obstacles, Mapping):
        return {str(k): list(v) for k, v in obstacles.items()}
    return {None: list(obstacles)}


def _environment_path(trajectory: str | None) -> str:
    return "world/environment" if trajectory is None else f"world/environment/{trajectory}"


def _log_obstacles(rec: Any, obstacles: Obstacles, prefix: str) -> None:
    import rerun as rr

    cyl: dict[str, list[Any]] = {"centers": [], "radii": [], "lengths": []}
    box: dict[str, list[Any]] = {"centers": [], "half_sizes": [], "angles": []}
    for i, ob in enumerate(obstacles):
        kind = ob.get("type")
        h = float(ob.get("height", 0.3))
        cx, cy = (float(v) for v in ob["center"])
        if kind == "cylinder":
            cyl["centers"].append((cx, cy, h / 2))
            cyl["radii"].append(float(ob["radius"]))
            cyl["lengths"].append(h)
        elif kind == "box":
            hx, hy = (float(v) for v in ob["half_size"])
            box["centers"].append((cx, cy, h / 2))
            box["half_sizes"].append((hx, hy, h / 2))
            box["angles"].append(float(ob.get("yaw", 0.0)))
        else:
            raise ValueError(f"obstacle {i}: type {kind!r} is not one of 'cylinder', 'box'")
    if cyl["centers"]:
        rec.log(f"{prefix}/cylinders",
                rr.Cylinders3D(centers=cyl["centers"], radii=cyl["radii"], lengths=cyl["lengths"],
                               colors=OBSTACLE_COLOR, fill_mode="solid"),
                static=True, strict=True)
    if box["centers"]:
        rec.log(f"{prefix}/boxes",
                rr.Boxes3D(centers=box["centers"], half_sizes=box["half_sizes"],
                           rotation_axis_angles=[rr.RotationAxisAngle(axis=(0, 0, 1), radians=a)
                                                 for a in box["angles"]],
                           colors=OBSTACLE_COLOR, fill_mode="solid"),
                static=True, strict=True)


def _log_reference(rec: Any, trajectory: str, log: Mapping[str, np.ndarray],
                   decimate_to_hz: float | None) -> None:
    import rerun as rr

    ref = np.asarray(log["ref"], dtype=float)
    t = np.asarray(log["t"], dtype=float)
    n = min(len(ref), len(t))
    end = _finite_prefix(ref[:n, :2])
    # The spacing from the times that hold data: past a divergence t is NaN while the reference
    # goes on, and a NaN spacing would draw the whole reference at the full rate.
    stride = _log_stride(log, _finite_prefix(t[:end]), decimate_to_hz)
    xy = ref[:end:stride, :2]
    if end > 0 and (end - 1) % stride:
        xy = np.vstack([xy, ref[end - 1, :2]])  # close the drawn curve exactly at its last point
    pts = np.column_stack([xy, np.zeros(len(xy))]).astype(np.float32)
    rec.log(f"world/reference/{trajectory}",
            rr.LineStrips3D([pts], colors=REFERENCE_COLOR, radii=0.01,
                            labels=f"reference {trajectory}", show_labels=False),
            static=True, strict=True)


def _segments(xy: np.ndarray, z: float) -> Any:
    """One 2-point strip per row (previous point -> this point), as rerun's Arrow type.

    Built directly: rerun's numpy path computes the list offsets in a Python loop (~13 ms for
    18k strips).
    """
    import pyarrow as pa
    from rerun.components import LineStrip3DBatch

    n = len(xy)
    seg = np.empty((n, 2, 3), dtype=np.float32)
    seg[:, 1, :2] = xy
    seg[1:, 0, :2] = xy[:-1]
    seg[:1, 0, :2] = xy[:1]
    seg[:, :, 2] = z
    strip_type = LineStrip3DBatch._ARROW_DATATYPE
    points = pa.FixedSizeListArray.from_arrays(pa.array(seg.reshape(-1)),
                                               type=strip_type.value_type)
    offsets = pa.array(np.arange(0, 2 * n + 1, 2, dtype=np.int32))
    return pa.ListArray.from_arrays(offsets, points, type=strip_type)


@functools.lru_cache(maxsize=256)
def _series_style(name: str, color: tuple[int, int, int]) -> Any:
    """A series' static style, built once per process: every run logs the same dozen (building
    the archetype costs more than logging it)."""
    import rerun as rr

    return rr.SeriesLines(names=name, colors=color, widths=1.5)


def _log_scalars(rec: Any, entity: str, times: _Times, values: np.ndarray, name: str,
                 color: tuple[int, int, int], offsets: np.ndarray) -> None:
    import pyarrow as pa
    import rerun as rr

    rec.log(entity, _series_style(name, color), static=True, strict=True)
    values = pa.array(np.ascontiguousarray(values, dtype=np.float64))
    rec.send_columns(entity, indexes=[times],
                     columns=[_column(rr.Scalars.descriptor_scalars(), values, offsets)],
                     strict=True)


def _log_run(rec: Any, meta: Mapping[str, Any], log: Mapping[str, np.ndarray],
             rates: Rates, robot_width: float) -> None:
    import rerun as rr

    end = valid_length(meta, log)
    if end == 0:
        return
    # Strided slices, not fancy indexing: views, no gather over the 360k-row arrays.
    sl_pose, sl_path, sl_series = (slice(0, end, _log_stride(log, end, hz))
                                   for hz in (rates.pose, rates.path, rates.series))
    _, plant, ctrl, _ = _run_key(meta)
    color = _shade(controller_color(ctrl), plant)
    label = f"{plant} {ctrl}"
    w = world_path(meta)
    t = np.asarray(log["t"], dtype=float)
    p_all = np.asarray(log["p"], dtype=float)
    pose_all = np.asarray(log["pose"], dtype=float)

    times = _Times(t[sl_path])
    rows = len(times)
    offsets = np.arange(rows + 1, dtype=np.int32)  # one element per row: serves every column
    for name, xy, z, radius in (("path_p", p_all[sl_path], _Z_P, 0.012),
                                ("path_a", pose_all[sl_path, :2], _Z_A, 0.006)):
        rec.log(f"{w}/{name}", rr.LineStrips3D.from_fields(
            colors=color if name == "path_p" else _darker(color, 0.75), radii=radius,
            labels=f"{label} {name[-1].upper()}", show_labels=False), static=True, strict=True)
        strips = _segments(xy, z)
        # In chunks: `rerun rrd verify` (0.41) takes time quadratic in the rows of a LineStrips3D
        # chunk (25 s for one 18k-row chunk, 0.4 s in 512-row chunks). Scalars are not affected.
        for a in range(0, rows, _STRIP_CHUNK_ROWS):
            rec.send_columns(f"{w}/{name}", indexes=[times.slice(a, _STRIP_CHUNK_ROWS)],
                             columns=[_column(rr.LineStrips3D.descriptor_strips(),
                                              strips.slice(a, _STRIP_CHUNK_ROWS), offsets)],
                             strict=True)

    # Footprint from just behind A to just past P: the robot's real outline is not part of the
    # log, and the A -> P bar is what the controller acts on.
    d = float(np.hypot(*(p_all[0] - pose_all[0, :2])))
    length = max(d, 0.1) + 0.2
    rec.log(f"{w}/robot", rr.Boxes3D(centers=[(d / 2, 0.0, 0.05)],
                                     half_sizes=[(length / 2, robot_width / 2, 0.05)],
                                     colors=color, labels=label, show_labels=False),
            static=True, strict=True)
    pose = pose_all[sl_pose]
    half = pose[:, 2] / 2
    zeros = np.zeros(len(pose))
    rec.send_columns(
        f"{w}/robot", indexes=[_Times(t[sl_pose])],
        columns=rr.Transform3D.columns(
            translation=np.column_stack([pose[:, :2], zeros]),
            quaternion=np.column_stack([zeros, zeros, np.sin(half), np.cos(half)])),
        strict=True)

    diverged_at = meta.get("diverged_at")
    if meta.get("status") == "diverged" and diverged_at is not None:
        rec.send_columns(f"{w}/events", indexes=[_Times(np.array([float(diverged_at)]))],
                         columns=rr.TextLog.columns(text=[f"{label}: diverged at {diverged_at} s"],
                                                    level=["WARN"]),
                         strict=True)

    sl = sl_series
    times = _Times(t[sl])
    offsets = np.arange(len(times) + 1, dtype=np.int32)
    s = plots_path(meta)
    err = np.asarray(log["ref"], dtype=float)[sl, :2] - p_all[sl]
    _log_scalars(rec, f"{s}/err_x", times, err[:, 0], f"{label} x", color, offsets)
    _log_scalars(rec, f"{s}/err_y", times, err[:, 1], f"{label} y", color, offsets)
    _log_scalars(rec, f"{s}/err_pos", times, np.hypot(err[:, 0], err[:, 1]), f"{label} |e|",
                 color, offsets)
    for key in ("torque", "disturbance", "estimate", "inertia", "wheel_speed"):
        if key not in log:
            continue
        arr = np.asarray(log[key], dtype=float)
        if len(arr) < sl.stop:
            continue
        vals = arr[sl]
        if key == "estimate" and np.isnan(vals).all():
            continue  # no AFC in this controller
        for col, side, shade in ((0, "right", color), (1, "left", _darker(color))):
            _log_scalars(rec, f"{s}/{key}/{side}", times, vals[:, col],
                         f"{label} {key} {side}", shade, offsets)


def extent(logs: Sequence[Mapping[str, np.ndarray]], obstacles: Sequence[Mapping[str, Any]]
           ) -> tuple[float, float, float, float] | None:
    """x0, x1, y0, y1 of the reference paths and obstacles (None if there is nothing): what a
    top view or a figure should frame."""
    xs: list[float] = []
    ys: list[float] = []
    for log in logs:
        # Every 10th sample is plenty for a framing.
        ref = np.asarray(log["ref"], dtype=float)[::10, :2]
        ref = ref[np.isfinite(ref).all(axis=1)]
        if len(ref):
            xs += [float(ref[:, 0].min()), float(ref[:, 0].max())]
            ys += [float(ref[:, 1].min()), float(ref[:, 1].max())]
    for ob in obstacles:
        cx, cy = (float(v) for v in ob["center"])
        r = float(ob.get("radius", max(ob.get("half_size", (0.0, 0.0)))))
        xs += [cx - r, cx + r]
        ys += [cy - r, cy + r]
    return (min(xs), max(xs), min(ys), max(ys)) if xs else None


def _bounds(logs: Sequence[Mapping[str, np.ndarray]],
            obstacles: Sequence[Mapping[str, Any]]) -> tuple[float, float, float]:
    """Centre x, y and extent of what a top view should show (reference paths and obstacles)."""
    box = extent(logs, obstacles)
    if box is None:
        return 0.0, 0.0, 2.0
    x0, x1, y0, y1 = box
    # Never narrower than about two robot lengths: a short run's path would frame the robot out.
    return (x0 + x1) / 2, (y0 + y1) / 2, max(x1 - x0, y1 - y0, 4.0)


def build_blueprint(metas: Sequence[Mapping[str, Any]], logs: Sequence[Mapping[str, np.ndarray]],
                    obstacles: Obstacles | Mapping[str, Obstacles] | None = None,
                    detail: bool = False) -> Any:
    """The default blueprint: a tab per (trajectory, disturbance), world top view | error plots.
    Every run of a tab is overlaid in its views, whatever its plant (the plants' colours differ:
    the analytic one is lighter). `detail` adds views of the wheel torques and of the injected
    disturbance with the AFC estimate (one scenario on both plants)."""
    import rerun.blueprint as rrb

    groups_ob = _obstacle_groups(obstacles)

    groups: dict[tuple[str, str], list[int]] = {}
    for i, meta in enumerate(metas):
        groups.setdefault((str(meta["trajectory"]), str(meta["disturbance"])), []).append(i)

    tabs = []
    for (traj, dist), members in groups.items():
        mine = groups_ob.get(None, []) + groups_ob.get(traj, [])
        cx, cy, extent = _bounds([logs[i] for i in members], mine)
        height = 1.1 * extent
        world_contents = [f"+ {_environment_path(k)}/**" for k in (None, traj) if k in groups_ob]
        world_contents.append(f"+ world/reference/{traj}")
        world_contents += [f"+ {world_path(metas[i])}/**" for i in members]
        overrides: dict[str, Any] = {}
        for i in members:
            if metas[i].get("laser"):
                from wmr_mj.outputs.laser_recording import latest_only

                overrides.update(latest_only(world_path(metas[i]), TIMELINE))
        world = rrb.Spatial3DView(
            overrides=overrides or None,
            origin="world", contents=world_contents, name=f"{traj} / {dist}: paths (top view)",
            # The paths grow with the replay: everything from the start up to the time cursor.
            time_ranges=rrb.VisibleTimeRange(TIMELINE, start=rrb.TimeRangeBoundary.infinite(),
                                             end=rrb.TimeRangeBoundary.cursor_relative()),
            # Straight down, with a hair of tilt: an orbit eye looking exactly along its up axis
            # is degenerate.
            eye_controls=rrb.EyeControls3D(position=(cx, cy - 0.05 * height, height),
                                           look_target=(cx, cy, 0.0), eye_up=(0.0, 0.0, 1.0)),
        )
        plots = [
            rrb.TimeSeriesView(
                name=f"{traj} / {dist}: {title}",
                origin="plots",
                contents=[f"+ {plots_path(metas[i])}/{series}" for i in members],
                # Top left: errors start at zero there, and grow or settle to the right.
                plot_legend=rrb.PlotLegend(rrb.Corner2D.LeftTop, visible=True),
            )
            for series, title in (("err_x", "x error (m)"), ("err_y", "y error (m)"),
                                  ("err_pos", "position error (m)"))
        ]
        if detail:
            plots += [
                rrb.TimeSeriesView(
                    name=f"{traj} / {dist}: {title}", origin="plots",
                    contents=[f"+ {plots_path(metas[i])}/{series}/**" for i in members
                              for series in keys],
                    plot_legend=rrb.PlotLegend(rrb.Corner2D.RightTop, visible=True))
                for keys, title in ((("torque",), "wheel torques (N·m)"),
                                    (("disturbance", "estimate"),
                                     "injected disturbance and AFC estimate (N·m)"))
            ]
        tabs.append(rrb.Horizontal(world, rrb.Vertical(*plots), column_shares=[3, 2],
                                   name=f"{traj} / {dist}"))
    root = tabs[0] if len(tabs) == 1 else rrb.Tabs(*tabs)
    # 10× speed: a 360 s run replays in 36 s.
    return rrb.Blueprint(root, rrb.TimePanel(timeline=TIMELINE, playback_speed=10.0),
                         collapse_panels=False)


def record_runs(path: str | os.PathLike[str], runs: Sequence[Run],
                obstacles: Obstacles | Mapping[str, Obstacles] | None = None,
                decimate_to_hz: Rates | float | None = RUN_RATES, *, robot_width: float = 0.3,
                recording_name: str | None = None, detail: bool = False) -> dict[str, Any]:
    """Write one .rrd holding every run in `runs` ((meta, log) pairs), with a default blueprint.

    `obstacles` are drawn once under world/environment (dicts of type "cylinder" or "box", see the
    module docstring); a dict {trajectory: obstacles} draws each set under
    world/environment/<trajectory>, shown only in that trajectory's tabs.
    `decimate_to_hz` is the `Rates` of its temporal entities (RUN_RATES by default), or one rate
    for all (None or 0 keeps every sample): each entity holds the rows `recorded_indices` selects
    for its kind's rate, a strided slice, ceil(N / stride) rows for N valid samples.
    `robot_width` is the drawn width of the footprint (m), which reaches from A to P. `detail`:
    the blueprint's torque and disturbance views (build_blueprint).
    The file appears atomically, complete with its footer, or not at all; an OSError while
    writing it is an OutputError. Returns the file's size and sha256 (`files.digest`).
    """
    import rerun as rr

    rates = Rates.of(decimate_to_hz)
    groups_ob = _obstacle_groups(obstacles)
    metas = [meta for meta, _ in runs]
    logs = [log for _, log in runs]
    seen = set()
    for meta in metas:
        key = _run_key(meta)
        if key in seen:
            raise ValueError(f"run {'/'.join(key)} appears twice: entity paths would collide")
        seen.add(key)

    global RECORDED
    RECORDED = True
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=uuid.uuid4())
    # Encoded in memory and written here, not through rerun's file sink: that sink reports a
    # write error (a full disk) only in its log, publishes a truncated file, and can hang in its
    # flush ignoring signals. Holding one recording in memory is cheap next to the run's log.
    stream = rr.binary_stream(rec)
    try:
        if runs:
            rr.send_blueprint(build_blueprint(metas, logs, obstacles, detail=detail),
                              make_active=True,
                              make_default=True, recording=rec)
        rec.send_recording_name(recording_name or Path(path).stem)
        rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True, strict=True)
        for traj, obs in groups_ob.items():
            _log_obstacles(rec, obs, _environment_path(traj))
        drawn: set[str] = set()
        for meta, log in runs:
            traj = str(meta["trajectory"])
            if traj not in drawn:
                _log_reference(rec, traj, log, rates.path)
                drawn.add(traj)
            _log_run(rec, meta, log, rates, robot_width)
            if meta.get("laser"):
                from wmr_mj.outputs.laser_recording import log_laser

                log_laser(rec, world_path(meta), meta["laser"], TIMELINE)
        try:
            # Encoding only, no I/O: bounded all the same, so that a fault in it cannot hang.
            data = stream.read(flush=True, flush_timeout_sec=FLUSH_TIMEOUT_S)
        except Exception as e:  # rerun raises its own types
            raise OutputError(path, f"rerun did not finish encoding the recording ({e})"
                              ) from None
    finally:
        rec.disconnect()
    if not data:
        raise RuntimeError("rerun wrote no data: is logging disabled (RERUN=off)?")
    return atomic_write_bytes(path, data)


def _scalar_chunks(path: str | os.PathLike[str], entity: str) -> list[Any]:
    from rerun.chunk import RrdReader

    entity = "/" + entity.strip("/")
    stream = RrdReader(str(path)).stream().filter(content=entity, has_timeline=TIMELINE,
                                                  components="Scalars:scalars")
    return [c.to_record_batch() for c in stream]


def read_series(path: str | os.PathLike[str], entity: str) -> tuple[np.ndarray, np.ndarray]:
    """Read a scalar series back from an .rrd: (times in s on `sim_time`, values), time-sorted.

    `values` has shape (n,) for one scalar per row (what `record_runs` writes), else (n, k).
    Raises KeyError when the file holds no scalars at `entity`.
    """
    times: list[np.ndarray] = []
    values: list[np.ndarray] = []
    for batch in _scalar_chunks(path, entity):
        t = batch.column(TIMELINE).cast("int64").to_numpy(zero_copy_only=False)
        col = batch.column("Scalars:scalars")
        flat = col.flatten().to_numpy(zero_copy_only=False).astype(float)
        width = len(flat) // max(len(col), 1)
        times.append(t.astype(np.int64))
        values.append(flat.reshape(len(col), width) if width != 1 else flat)
    if not times:
        raise KeyError(f"no scalar series at {entity!r} in {path}")
    t_all = np.concatenate(times)
    v_all = np.concatenate(values)
    order = np.argsort(t_all, kind="stable")
    return t_all[order] / 1e9, v_all[order]


def entity_paths(path: str | os.PathLike[str]) -> set[str]:
    """Every entity path in the recording of an .rrd (without the leading slash)."""
    from rerun.chunk import RrdReader

    reader = RrdReader(str(path))
    out = set()
    for line in reader.store().summary().splitlines():
        ent = line.split(maxsplit=1)[0] if line.strip() else ""
        if ent and not ent.startswith("/__"):
            out.add(ent.lstrip("/"))
    return out
