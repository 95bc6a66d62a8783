"""The laser's scans and the re-planned paths of a run, in its recording (rerun).

Under the run's world entity:

    laser       LineStrips3D, one strip per ray (origin -> hit, or -> range) at each scan's time;
                the blueprint shows the latest scan only (`latest_only`)
    laser/hits  Points3D of the rays that hit something, at each scan's time (latest only)
    replanned   LineStrips3D of every re-planned path, at the time it was taken up; the world
                view's range (-inf, cursor] keeps every one drawn once it exists
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

LASER_COLOR = (230, 60, 40)
REPLANNED_COLOR = (250, 170, 20)
_Z = 0.25  # drawn at about the fan's height
_ROWS = 256  # scans per chunk (rerun's check of a strips chunk is quadratic in its rows)


def log_laser(rec: Any, world: str, record: Mapping[str, Any], timeline: str) -> None:
    """Log `record` (laser_run.LaserRun.record: scans and re-planned paths) under `world`."""
    import pyarrow as pa
    import rerun as rr
    from rerun.components import LineStrip3DBatch

    scans = record.get("scans") or []
    if scans:
        rays = len(scans[0].raw)
        rec.log(f"{world}/laser", rr.LineStrips3D.from_fields(colors=LASER_COLOR, radii=0.004),
                static=True, strict=True)
        strip_type = LineStrip3DBatch._ARROW_DATATYPE
        for a in range(0, len(scans), _ROWS):
            part = scans[a:a + _ROWS]
            seg = np.empty((len(part), rays, 2, 3), dtype=np.float32)
            for i, s in enumerate(part):
                seg[i, :, 0, :2] = s.origin
                seg[i, :, 1, :2] = s.points()
            seg[..., 2] = _Z
            points = pa.FixedSizeListArray.from_arrays(pa.array(seg.reshape(-1)),
                                                       type=strip_type.value_type)
            strips = pa.ListArray.from_arrays(
                pa.array(np.arange(0, 2 * rays * len(part) + 1, 2, dtype=np.int32)), points,
                type=strip_type)
            times = rr.TimeColumn(timeline, duration=[s.t for s in part])
            rec.send_columns(f"{world}/laser", indexes=[times], columns=rr.LineStrips3D.columns(
                strips=strips).partition(np.full(len(part), rays)), strict=True)
        hits = [s.hits() for s in scans]
        rec.send_columns(f"{world}/laser/hits",
                         indexes=[rr.TimeColumn(timeline, duration=[s.t for s in scans])],
                         columns=rr.Points3D.columns(
                             positions=np.concatenate(
                                 [np.column_stack([h, np.full(len(h), _Z)]) for h in hits]
                             ).reshape(-1, 3)).partition([len(h) for h in hits]),
                         strict=True)
    for p in record.get("paths") or []:
        rec.set_time(timeline, duration=p.t)
        xy = np.asarray(p.xy, dtype=float)
        rec.log(f"{world}/replanned", rr.LineStrips3D(
            [np.column_stack([xy, np.full(len(xy), 0.006)])], colors=REPLANNED_COLOR,
            radii=0.015, labels=f"re-planned at {p.t:.2f} s", show_labels=False), strict=True)
    if record.get("paths"):
        rec.reset_time()


def latest_only(world: str, timeline: str) -> dict[str, Any]:
    """Blueprint overrides of a world view: the laser's entities show their latest scan only."""
    import rerun.blueprint as rrb

    now = rrb.VisibleTimeRanges(rrb.VisibleTimeRange(
        timeline, start=rrb.TimeRangeBoundary.cursor_relative(),
        end=rrb.TimeRangeBoundary.cursor_relative()))
    return {f"{world}/laser": [now], f"{world}/laser/hits": [now]}


_RAY_RGBA = np.array([0.9, 0.25, 0.15, 0.8], dtype=np.float32)
_PLAN_RGBA = np.array([1.0, 0.65, 0.1, 1.0], dtype=np.float32)


def video_lines(record: Mapping[str, Any]) -> Any:
    """`lines(t)` for outputs/video.render_video: the rays of the latest scan at t and every
    path re-planned by t."""
    scans = list(record.get("scans") or [])
    paths = list(record.get("paths") or [])
    times = np.array([s.t for s in scans])
    starts = np.array([p.t for p in paths])

    def lines(t: float) -> list[tuple[np.ndarray, float, np.ndarray]]:
        out = []
        for p in paths[:int(np.searchsorted(starts, t, side="right"))]:
            out.append((np.asarray(p.xy, dtype=float), 0.012, _PLAN_RGBA))
        i = int(np.searchsorted(times, t, side="right")) - 1
        if i >= 0:
            s = scans[i]
            for end in s.points():
                out.append((np.vstack([s.origin, end]), _Z, _RAY_RGBA))
        return out

    return lines
