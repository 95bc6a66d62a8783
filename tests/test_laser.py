"""The laser range finder in a run and re-planning around what the map did not have.

On a map of the tests' own: a 10 m x 6 m hall, the planned path straight from (1, 0) to (7, 0),
and a pillar the map does not have standing on that path at (4.2, 0). A laser of 2.5 m range sees
it only once the robot is under way, so the re-planned reference must take over at speed.
"""

from __future__ import annotations

import json
import math

import mujoco
import numpy as np
import pytest

from wmr_mj.build import _decorate, build
from wmr_mj.cli import main
from wmr_mj.laser import AnalyticLaser, MujocoLaser, ShapeCaster, laser_spec, mount
from wmr_mj.loop import run_loop
from wmr_mj.runner import execute
from wmr_mj.scenario import resolve
from wmr_mj.trajectories.base import VX, VY, X, Y

HALL = {"name": "map", "bounds": [-1.0, -3.0, 9.0, 3.0], "resolution": 0.1,
        "start": [1.0, 0.0], "goal": [7.0, 0.0],
        "unmapped": {"cylinders": [{"center": [4.2, 0.0], "radius": 0.35, "height": 1.0}]}}
LASER = {"rays": 31, "fov": 3.14, "range": 2.5, "rate": 10}


def _scenario(plant: str, laser: bool, duration: float = 23.0, speed: float = 0.3) -> dict:
    cfg = {"plant": plant, "duration": duration, "disturbance": {"name": "none"},
           "trajectory": {"name": "planned", "speed": speed}, "environment": HALL}
    if laser:
        cfg["sensors"] = {"laser": LASER}
    return resolve(cfg)


@pytest.fixture(scope="module")
def analytic_runs():
    return {las: execute(_scenario("analytic", las), None, keep=True) for las in (True, False)}


def test_laser_replans_around_the_unmapped_pillar_on_the_analytic_plant(analytic_runs):
    o = analytic_runs[True]
    r = o.result
    assert r["status"] == "ok"
    assert r["replans"] >= 1
    # The footprint never touched anything, and P ends on the goal.
    assert r["metrics"]["min_clearance"] > 0.0
    assert r["goal_distance"] < 1.0
    assert r["path_length"]["driven"] > r["path_length"]["planned"]  # the way round is longer
    first = o.laser["paths"][0]
    assert first.t > 1.0  # seen under way, not from the start
    # The reference as driven has no jump where the new path took over: in position one step's
    # travel, in velocity what one step's acceleration gives.
    ref, k, dt = o.timeseries["ref"], first.k, 0.001
    speed = np.hypot(ref[k - 1, VX], ref[k - 1, VY])
    assert speed > 0.25  # taken over at speed
    step = np.hypot(*(ref[k, [X, Y]] - ref[k - 1, [X, Y]]))
    assert step == pytest.approx(speed * dt, rel=1e-2)
    assert np.hypot(*(ref[k, [VX, VY]] - ref[k - 1, [VX, VY]])) < 1e-3
    # The last re-planned reference comes to rest on the goal and stays there to the run's end.
    rest = np.flatnonzero(np.hypot(ref[:, VX], ref[:, VY]) == 0.0)
    rest = rest[rest > o.laser["paths"][-1].k]
    assert len(rest)
    assert np.array_equal(rest, np.arange(rest[0], len(ref)))
    assert (ref[rest] == ref[-1]).all() and not ref[-1, 4:6].any()
    assert np.hypot(*(ref[-1, [X, Y]] - np.array(HALL["goal"]))) < 1e-6


def test_without_the_laser_the_same_run_drives_into_the_pillar(analytic_runs):
    r = analytic_runs[False].result
    assert r["replans"] == 0 and "laser" not in r
    assert r["metrics"]["min_clearance"] == 0.0  # the chassis' outline crossed the pillar


def test_mujoco_replans_with_no_collision_and_collides_without_the_laser():
    # Slower than on the analytic plant: the paper's robot turns on wheels 4 cm apart, and a
    # swerve at 0.3 m/s asks more differential torque than the wheels' friction passes.
    with_laser = execute(_scenario("mujoco", True, duration=33.0, speed=0.2), None).result
    assert with_laser["status"] == "ok"
    assert with_laser["replans"] >= 1
    assert with_laser["metrics"]["collisions"] == 0
    assert with_laser["goal_distance"] < 1.0
    without = execute(_scenario("mujoco", False, duration=20.0, speed=0.2), None).result
    # It hit the pillar: MuJoCo's contacts say so, whether or not the run survived them.
    metrics = without["metrics"] or without["before_divergence"]["metrics"]
    assert metrics["collisions"] >= 1


def test_mujoco_rangefinders_read_the_exact_distance_to_the_shapes():
    parts = build(_scenario("mujoco", True, duration=1.0))
    plant, laser = parts.plant, parts.laser
    reader = MujocoLaser(plant, laser, _decorate(parts.environment, laser, parts.params))
    # Facing the pillar from 1.5 m, and askew.
    for x, y, phi in ((2.2, 0.0, 0.0), (2.0, 0.6, -0.3), (3.0, -1.0, 0.7)):
        plant.reset(x, y, phi)
        scan = reader.read(0)
        assert scan.hit.any()
        # The same rays cast exactly on the map's shapes, from the sites' own poses.
        shapes = ShapeCaster(parts.environment.physical(), -1.0)
        exact = shapes.cast(scan.origin, scan.angles, laser.range)
        hit = np.isfinite(exact)
        np.testing.assert_array_equal(hit, scan.hit)
        # The chassis rests a hair off level: its rays meet a shape a hair from the level cast.
        np.testing.assert_allclose(scan.dist[hit], exact[hit], atol=2e-4)
        # And the analytic plant's fan from the same pose of A sees the same.
        analytic = AnalyticLaser(laser, parts.params, parts.environment, plant.dt).read(
            0, plant.obs.x, plant.obs.y, plant.obs.phi)
        np.testing.assert_allclose(analytic.dist, scan.dist, atol=5e-3)
    # The fan stands clear of the robot: nothing is hit in an empty hall.
    assert mount(parts.params)[1] > parts.params.r


@pytest.mark.parametrize("plant", ["mujoco", "analytic"])
def test_the_compiled_scan_reads_the_same_bits_and_flags_exactly_the_scans_with_new_hits(
        plant, monkeypatch):
    """A scan is read by a compiled kernel, and only a scan it flags goes to the re-planner:
    the flag must be what the re-planner's own test finds. Where the compiled loop is
    unavailable the readings are the same bits (MuJoCo's kernel run as Python, the analytic
    plant's ShapeCaster) and the flag never misses a scan with new hits."""
    from wmr_mj.laser_run import LaserRun

    parts = build(_scenario(plant, True, duration=1.0))
    # Facing the unmapped pillar (new hits), facing the hall's end wall (known hits only),
    # askew towards the pillar's edge, and nothing within range.
    poses = ((2.2, 0.0, 0.0), (8.0, 0.0, 0.0), (3.0, -0.9, 0.4), (2.5, 0.0, math.pi))
    found = {}
    for compiled in (True, False):
        if not compiled:
            monkeypatch.setenv("WMR_MJ_NO_COMPILE", "1")
        laser = LaserRun(parts)
        assert laser.reader.compiled is compiled
        looks = []
        for x, y, phi in poses:
            parts.plant.reset(x, y, phi)
            laser.on_scan(0)
            looks.append(laser.reader.cast(0))
        rows = np.array([np.concatenate([s.origin, s.raw, s.dirs.ravel()]) for s in laser.scans])
        found[compiled] = laser, looks, rows
    laser, looks, rows = found[True]
    np.testing.assert_array_equal(rows, found[False][2])
    np.testing.assert_array_equal(rows[1::2], rows[::2])  # on_scan's and cast's, each pose
    scans = laser.scans[1::2]
    rp = laser.replanner
    new = [len(rp.new_hits(s)) > 0 for s in scans]
    assert new == looks and new[:2] == [True, False]
    assert all(a or not b for a, b in zip(found[False][1], new, strict=True))
    assert not scans[3].hit.any()


def test_the_laser_leaves_the_physics_as_it_was():
    """The fan lives in a twin of the plant's model: a run's log is the same bits with it."""
    logs = []
    for las in (False, True):
        o = execute(resolve({"plant": "mujoco", "duration": 0.6, "trajectory": {"name": "circle"},
                             "disturbance": {"name": "none"},
                             **({"sensors": {"laser": LASER}} if las else {})}), None,
                    keep=True)
        logs.append(o.res.log)
        if las:
            assert o.result["laser"]["scans"] == 6 and o.result["replans"] == 0
    np.testing.assert_array_equal(logs[0], logs[1])


def test_replanning_gives_the_same_bits_in_the_python_and_the_compiled_loop(monkeypatch):
    sc = _scenario("analytic", True, duration=14.0)
    runs = []
    for compiled in (True, False):
        parts = build(sc)
        from wmr_mj.laser_run import LaserRun

        laser = LaserRun(parts)
        res = run_loop(parts.plant, parts.controller, parts.ref, parts.dist, parts.sensors,
                       parts.n, compiled=compiled, on_scan=laser.on_scan,
                       scan_every=parts.laser.period)
        assert res.compiled is compiled or not compiled
        assert laser.replans >= 1
        runs.append((res.log, parts.ref.copy()))
    np.testing.assert_array_equal(runs[0][0], runs[1][0])
    np.testing.assert_array_equal(runs[0][1], runs[1][1])


def test_run_writes_the_rays_and_the_replanned_paths(tmp_path, capsys):
    cfg = tmp_path / "hall.toml"
    import tomli_w

    cfg.write_text(tomli_w.dumps({"environment": HALL, "sensors": {"laser": LASER},
                                  "trajectory": {"name": "planned", "speed": 0.3}}))
    out = tmp_path / "run"
    assert main(["run", "--config", str(cfg), "--plant", "analytic", "--duration", "14",
                 "--disturbance", "none", "--out", str(out)]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["replans"] >= 1 and m["laser"]["scans"] == 140
    assert m["path_length"]["planned"] == pytest.approx(6.0, abs=0.05)
    from wmr_mj.outputs.recording import entity_paths

    paths = entity_paths(out / "run.rrd")
    assert any(p.endswith("/laser") for p in paths)
    assert any(p.endswith("/replanned") for p in paths)
    # The resolved scenario records the whole laser table.
    import tomllib

    recorded = tomllib.loads((out / "scenario.toml").read_text())["sensors"]["laser"]
    assert recorded == {"rays": 31, "fov": 3.14, "range": 2.5, "rate": 10.0}


@pytest.mark.parametrize("table, field", [
    ({"rays": 0}, "sensors.laser.rays"),
    ({"rays": 2.5}, "sensors.laser.rays"),
    ({"fov": 7.0}, "sensors.laser.fov"),
    ({"range": -1.0}, "sensors.laser.range"),
    ({"rate": 3.0}, "sensors.laser.rate"),  # 333.3 control steps a scan
    ({"rate": 2000.0}, "sensors.laser.rate"),
    ({"beams": 3}, "sensors.laser.beams"),
])
def test_bad_laser_tables_are_refused_in_one_line(table, field, capsys):
    inline = "{" + ", ".join(f"{k} = {v}" for k, v in table.items()) + "}"
    assert main(["run", "--plant", "analytic", "--duration", "0.01", "--set",
                 f"sensors.laser={inline}"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and field in err[0]


def test_laser_spec_defaults_and_off():
    assert laser_spec({"laser": {}}, 0.001) is None
    spec = laser_spec({"laser": {"rays": 31}}, 0.001)
    assert (spec.rays, spec.range, spec.rate, spec.period) == (31, 8.0, 10.0, 100)
    assert spec.offsets[0] == pytest.approx(-1.57) and spec.offsets[-1] == pytest.approx(1.57)
    assert math.isclose(float(np.diff(spec.offsets).std()), 0.0, abs_tol=1e-12)
    # The sites point their z-axes along the rays.
    parts = build(_scenario("mujoco", True, duration=0.01))
    reader = MujocoLaser(parts.plant, parts.laser,
                         _decorate(parts.environment, parts.laser, parts.params))
    m = reader.m
    rf = [i for i in range(m.nsensor) if m.sensor_type[i] == mujoco.mjtSensor.mjSENS_RANGEFINDER]
    assert len(rf) == 31


def test_video_draws_the_latest_scan_and_every_path_replanned_so_far():
    from wmr_mj.laser import Scan
    from wmr_mj.outputs.laser_recording import video_lines
    from wmr_mj.replan import Replanned

    def scan(k: int) -> Scan:
        dirs = np.array([[1.0, 0.0], [0.0, 1.0]])
        return Scan(k, k * 0.001, np.array([k * 0.001, 0.0]), dirs, np.array([1.0, -1.0]),
                    np.array([True, False]), 2.0)

    path = Replanned(150, 0.15, np.array([[0.0, 0.0], [1.0, 1.0]]), 1.4, 0.1)
    lines = video_lines({"scans": [scan(0), scan(100), scan(200)], "paths": [path]})
    assert lines(-1.0) == []
    first = lines(0.12)  # the scan at 0.1 s, no path yet
    assert len(first) == 2
    np.testing.assert_allclose(first[0][0], [[0.1, 0.0], [1.1, 0.0]])  # a hit at 1 m
    np.testing.assert_allclose(first[1][0], [[0.1, 0.0], [0.1, 2.0]])  # nothing: the range
    later = lines(0.2)
    assert len(later) == 3 and np.array_equal(later[0][0], path.xy)
