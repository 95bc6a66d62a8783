"""The rerun recording: entity layout, decimation, values read back, file integrity, speed."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from wmr_mj.outputs.recording import (
    entity_paths,
    read_series,
    record_runs,
    recorded_indices,
    valid_length,
)

DT = 1e-3


def synthetic_run(trajectory: str = "circle", controller: str = "pd-afc",
                  disturbance: str = "paper", plant: str = "mujoco", duration: float = 20.0,
                  dt: float = DT, seed: int = 0, diverge_at: float | None = None,
                  truncate: bool = False) -> tuple[dict, dict[str, np.ndarray]]:
    """(meta, log) with the control loop's keys: P follows a 1 m circle with a random-walk error.

    With `diverge_at` the run blows up and stops there: its later rows are NaN, or dropped when
    `truncate` is set (the loop may do either).
    """
    rng = np.random.default_rng(seed)
    n = int(round(duration / dt)) + 1
    t = np.arange(n) * dt
    w = 2 * np.pi / max(duration, 1.0)
    c, s = np.cos(w * t), np.sin(w * t)
    phi = w * t + np.pi / 2
    ref = np.column_stack([c, s, -w * s, w * c, -w * w * c, -w * w * s, phi, np.full(n, w)])
    p = ref[:, :2] - 0.02 * rng.standard_normal((n, 2)).cumsum(axis=0) / np.sqrt(n)
    pose = np.column_stack([p[:, 0] - 0.5 * np.cos(phi), p[:, 1] - 0.5 * np.sin(phi), phi])
    dist = (np.column_stack([1e4 * np.sin(t), 1e4 * np.cos(t)]) if disturbance == "paper"
            else np.zeros((n, 2)))
    estimate = (dist + rng.standard_normal((n, 2)) if controller != "pd"
                else np.full((n, 2), np.nan))
    log = {"t": t, "ref": ref, "p": p, "pose": pose,
           "wheel_speed": 2.0 + 0.01 * rng.standard_normal((n, 2)),
           "torque": -0.9 * dist + rng.standard_normal((n, 2)), "disturbance": dist,
           "estimate": estimate,
           "inertia": np.column_stack([0.24 + 0.1 * np.sin(phi), 0.24 - 0.1 * np.sin(phi)])}
    meta = {"trajectory": trajectory, "controller": controller, "disturbance": disturbance,
            "plant": plant, "status": "ok", "diverged_at": None}
    if diverge_at is not None:
        k = int(np.searchsorted(t, diverge_at, side="right"))
        meta.update(status="diverged", diverged_at=float(t[k - 1]))
        grow = np.geomspace(1.0, 1e5, min(k, 500))
        log["p"][k - len(grow):k, 0] += grow
        for key in list(log):
            if truncate:
                if key not in ("t", "ref"):
                    log[key] = log[key][:k]
            elif key not in ("t", "ref"):
                log[key] = log[key].astype(float)
                log[key][k:] = np.nan
    return meta, log


def _rows(n: int, stride: int) -> int:
    return len(range(0, n, stride))


@pytest.fixture(scope="module")
def runs() -> list[tuple[dict, dict]]:
    return [
        synthetic_run(controller="pd-afc", plant="mujoco", seed=1),
        synthetic_run(controller="pd", plant="mujoco", seed=2, diverge_at=7.5),
        synthetic_run(controller="afc", plant="analytic", seed=3, diverge_at=12.0, truncate=True),
        synthetic_run(trajectory="leaf", controller="pd-afc", disturbance="none",
                      plant="analytic", seed=4),
    ]


OBSTACLES = [
    {"type": "cylinder", "center": [0.0, 0.0], "radius": 0.3, "height": 0.2},
    {"type": "box", "center": [2.0, 0.5], "half_size": [0.2, 0.4], "yaw": 0.3, "height": 0.2},
]


@pytest.fixture(scope="module")
def rrd(tmp_path_factory: pytest.TempPathFactory, runs: list) -> Path:
    path = tmp_path_factory.mktemp("rec") / "paper.rrd"
    record_runs(path, runs, obstacles=OBSTACLES, decimate_to_hz=50.0)
    return path


def test_file_is_written_atomically(rrd: Path) -> None:
    assert rrd.stat().st_size > 0
    assert [p.name for p in rrd.parent.iterdir()] == [rrd.name]  # no temporary left behind


def test_entity_layout(rrd: Path) -> None:
    ents = entity_paths(rrd)
    assert {"world/environment/cylinders", "world/environment/boxes",
            "world/reference/circle", "world/reference/leaf"} <= ents
    for run in ("circle/mujoco/pd-afc/paper", "circle/mujoco/pd/paper",
                "circle/analytic/afc/paper", "leaf/analytic/pd-afc/none"):
        for leaf in ("path_p", "path_a", "robot"):
            assert f"world/{run}/{leaf}" in ents
    base = "plots/circle/paper/mujoco/pd-afc"
    for leaf in ("err_x", "err_y", "err_pos", "torque/right", "torque/left",
                 "disturbance/right", "disturbance/left", "estimate/right", "estimate/left",
                 "inertia/right", "inertia/left", "wheel_speed/right", "wheel_speed/left"):
        assert f"{base}/{leaf}" in ents
    # PD has no AFC: its all-NaN estimate is left out.
    assert "plots/circle/paper/mujoco/pd/estimate/right" not in ents
    assert "plots/circle/paper/mujoco/pd/torque/right" in ents
    assert "world/circle/mujoco/pd/paper/events" in ents  # the divergence is logged
    assert "world/circle/mujoco/pd-afc/paper/events" not in ents


def test_decimation_count_and_values(rrd: Path, runs: list) -> None:
    meta, log = runs[0]
    n = len(log["t"])
    stride = 20  # 1 ms -> 50 Hz
    idx = np.arange(0, n, stride)
    assert np.array_equal(recorded_indices(meta, log, 50.0), idx)
    t, ex = read_series(rrd, "plots/circle/paper/mujoco/pd-afc/err_x")
    assert len(t) == _rows(n, stride) == 1001
    np.testing.assert_allclose(t, log["t"][idx], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(ex, log["ref"][idx, 0] - log["p"][idx, 0])
    _, ey = read_series(rrd, "/plots/circle/paper/mujoco/pd-afc/err_y")
    np.testing.assert_array_equal(ey, log["ref"][idx, 1] - log["p"][idx, 1])
    _, ep = read_series(rrd, "plots/circle/paper/mujoco/pd-afc/err_pos")
    np.testing.assert_allclose(ep, np.hypot(ex, ey), rtol=1e-15)
    _, tl = read_series(rrd, "plots/circle/paper/mujoco/pd-afc/torque/left")
    np.testing.assert_array_equal(tl, log["torque"][idx, 1])


@pytest.mark.parametrize("i", [1, 2])
def test_diverged_runs_stop_at_divergence(rrd: Path, runs: list, i: int) -> None:
    meta, log = runs[i]
    end = valid_length(meta, log)
    assert log["t"][end - 1] == pytest.approx(meta["diverged_at"])
    entity = f"plots/circle/paper/{meta['plant']}/{meta['controller']}/err_x"
    t, v = read_series(rrd, entity)
    assert len(t) == _rows(end, 20)
    assert np.isfinite(v).all()
    assert t[-1] <= meta["diverged_at"]


def _count_rows(path: Path, entity: str, component: str) -> int:
    from rerun.chunk import RrdReader

    stream = RrdReader(str(path)).stream().filter(content=entity, components=component,
                                                  is_static=False)
    return sum(c.num_rows for c in stream)


def test_world_entities_have_one_row_per_sample(rrd: Path, runs: list) -> None:
    meta, log = runs[0]
    rows = _rows(len(log["t"]), 20)
    w = "/world/circle/mujoco/pd-afc/paper"
    assert _count_rows(rrd, f"{w}/path_p", "LineStrips3D:strips") == rows
    assert _count_rows(rrd, f"{w}/path_a", "LineStrips3D:strips") == rows
    assert _count_rows(rrd, f"{w}/robot", "Transform3D:translation") == rows


def test_blueprint_is_stored(rrd: Path) -> None:
    from rerun.chunk import RrdReader

    reader = RrdReader(str(rrd))
    assert len(reader.recordings()) == 1
    assert len(reader.blueprints()) == 1


def test_no_decimation_keeps_every_sample(tmp_path: Path) -> None:
    meta, log = synthetic_run(duration=1.0)
    path = tmp_path / "full.rrd"
    record_runs(path, [(meta, log)], decimate_to_hz=None)
    t, _ = read_series(path, "plots/circle/paper/mujoco/pd-afc/err_x")
    assert len(t) == len(log["t"]) == 1001


def test_rejects_bad_input_and_writes_nothing(tmp_path: Path) -> None:
    run = synthetic_run(duration=1.0)
    path = tmp_path / "bad.rrd"
    with pytest.raises(ValueError, match="polygon"):
        record_runs(path, [run], obstacles=[{"type": "polygon", "center": [0, 0]}])
    with pytest.raises(ValueError, match="twice"):
        record_runs(path, [run, run])
    assert list(tmp_path.iterdir()) == []


def test_obstacles_per_trajectory(tmp_path: Path) -> None:
    path = tmp_path / "per.rrd"
    record_runs(path, [synthetic_run(duration=1.0)], obstacles={"circle": OBSTACLES[:1]})
    ents = entity_paths(path)
    assert "world/environment/circle/cylinders" in ents
    assert "world/environment/circle/boxes" not in ents


def test_read_series_unknown_entity(rrd: Path) -> None:
    with pytest.raises(KeyError):
        read_series(rrd, "plots/nowhere/err_x")


def _rerun_cli() -> Path | None:
    exe = Path(sys.executable).with_name("rerun")
    return exe if exe.exists() else None


@pytest.mark.skipif(_rerun_cli() is None, reason="no rerun CLI beside the interpreter")
def test_rrd_verify(rrd: Path) -> None:
    cli = str(_rerun_cli())
    helptext = subprocess.run([cli, "rrd", "--help"], capture_output=True, text=True,
                              timeout=60).stdout
    if "verify" not in helptext:
        pytest.skip("this rerun has no `rrd verify`")
    res = subprocess.run([cli, "rrd", "verify", str(rrd)], capture_output=True, text=True,
                         timeout=120)
    assert res.returncode == 0, res.stdout + res.stderr


def test_full_length_run_records_fast(tmp_path: Path) -> None:
    """360 s at 1 ms (360,001 samples) must cost a small fraction of the ~5 s run itself."""
    run = synthetic_run(duration=360.0)
    path = tmp_path / "run.rrd"
    record_runs(path, [run])  # warm-up: first use of the bindings and their threads
    best = min(_timed(record_runs, path, [run]) for _ in range(3))
    # run.rrd's rates: the robot's pose at 50 Hz, the series at 5 Hz
    t, _ = read_series(path, "plots/circle/paper/mujoco/pd-afc/err_pos")
    assert len(t) == 1801
    assert _count_rows(path, "/world/circle/mujoco/pd-afc/paper/robot",
                       "Transform3D:translation") == 18001
    # The target is 0.25 s; the bound is loose so that a loaded CI machine does not flake, and
    # still catches row-by-row logging (tens of seconds).
    assert best < 1.5, f"record_runs took {best:.3f} s"


def _timed(fn, *args) -> float:  # noqa: ANN001 - test helper
    t0 = time.perf_counter()
    fn(*args)
    return time.perf_counter() - t0


def _reference_points(path: Path, trajectory: str) -> int:
    from rerun.chunk import RrdReader

    stream = RrdReader(str(path)).stream().filter(content=f"/world/reference/{trajectory}")
    return sum(len(c.to_record_batch().column("LineStrips3D:strips").flatten().flatten())
               for c in stream)


@pytest.mark.parametrize("diverge_at,with_dt", [(5.0, False), (0.0005, True)])
def test_reference_is_decimated_when_times_end_in_nan(tmp_path: Path, diverge_at: float,
                                                      with_dt: bool) -> None:
    # As the control loop leaves a diverged run: t NaN past the divergence, the reference whole.
    # Diverged after one row, only the log's own dt (as timeseries.npz has it) gives the spacing.
    meta, log = synthetic_run(duration=20.0, diverge_at=diverge_at)
    k = int(round(diverge_at / DT)) + 1
    log["t"] = log["t"].copy()
    log["t"][k:] = np.nan
    if with_dt:
        log["dt"] = np.float64(DT)
    path = tmp_path / "d.rrd"
    record_runs(path, [(meta, log)], decimate_to_hz=50.0)
    assert _reference_points(path, "circle") == 1001  # 20 s at 50 Hz, not 20,001 points


@pytest.mark.parametrize("dt,hz,stride", [(1e-3, 50.0, 20), (1e-3, 100.0, 10), (1e-3, 0.0, 1),
                                          (1e-3, None, 1), (1e-3, 5000.0, 1), (3e-3, 100.0, 3),
                                          (float("nan"), 50.0, 1)])
def test_stride_for(dt: float, hz: float | None, stride: int) -> None:
    from wmr_mj.outputs.recording import stride_for

    assert stride_for(dt, hz) == stride
