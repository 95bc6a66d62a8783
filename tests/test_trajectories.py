"""Built-in references, the CSV fitter and the registry: kinematics, traversal, errors."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from wmr_mj.build import build
from wmr_mj.errors import InputError
from wmr_mj.registry import TRAJECTORIES
from wmr_mj.scenario import resolve
from wmr_mj.trajectories import registry
from wmr_mj.trajectories.base import (
    AX,
    AY,
    PAPER_PERIOD,
    PAPER_ROUTE_LENGTH,
    PAPER_ROUTE_SPEED,
    PSI,
    PSI_DOT,
    VX,
    VY,
    Reference,
    Timing,
    X,
    Y,
)
from wmr_mj.trajectories.circle import Circle
from wmr_mj.trajectories.csvfile import load_csv_reference
from wmr_mj.trajectories.leaf import Leaf
from wmr_mj.trajectories.registry import make_reference, register, trajectory_defaults
from wmr_mj.trajectories.spline import TimedSpline, WaypointSpline

N_SAMPLES = 20001

OPEN_POINTS = [[0, 0], [2, 1], [4, 0], [6, 2], [8, 1]]
CLOSED_POINTS = [[0, 0], [4, 0], [4, 3], [0, 3], [0, 0]]
# a loop that crosses its own track, open and closed (a figure eight)
CROSSING_OPEN_POINTS = [[0, 0], [4, 0], [4, 3], [2, 3], [2, -2]]
_th = np.linspace(0.0, 2.0 * np.pi, 13)
EIGHT_POINTS = np.c_[4.0 * np.sin(_th), 2.0 * np.sin(2.0 * _th)].round(12).tolist()


def write_csv(path: Path, header: str, rows) -> Path:
    path.write_text(header + "\n" + "".join(",".join(repr(float(v)) for v in r) + "\n"
                                            for r in rows))
    return path


# --- the shared checks ----------------------------------------------------------------------------

def check_kinematics(ref: Reference, n: int = N_SAMPLES) -> np.ndarray:
    """Velocity, acceleration and heading columns agree with the position column over one period;
    C²; the start before 0; laps or rest after the period."""
    big_t = ref.period
    t = np.linspace(0.0, big_t, n)
    h = t[1] - t[0]
    r = ref.tabulate(t)
    assert r.shape == (n, 8) and np.all(np.isfinite(r))
    pos, vel, acc = r[:, [X, Y]], r[:, [VX, VY]], r[:, [AX, AY]]
    v_scale = np.abs(vel).max()
    a_scale = np.abs(acc).max()

    # C¹ and C²: the derivative columns are the derivatives of the position column
    # no jumps in acceleration: a jump J shows as J/h on steps of h but J/2h on steps of 2h
    # (ratio 2); a continuous acceleration gives the same jerk bound on both (ratio 1)
    jerk_h = np.abs(np.diff(acc, axis=0)).max() / h
    jerk_2h = np.abs(acc[2:] - acc[:-2]).max() / (2 * h)
    assert jerk_h <= 1.2 * jerk_2h + 1e-12
    fd_vel = (pos[2:] - pos[:-2]) / (2 * h)
    assert np.abs(fd_vel - vel[1:-1]).max() <= 1e-5 * v_scale
    # a C² spline's jerk jumps at its knots, where the central difference of velocity is only
    # first-order accurate: allow h · jerk there (a wrong formula is off by O(a_scale))
    acc_tol = 1e-4 * a_scale + h * jerk_h
    fd_acc = (vel[2:] - vel[:-2]) / (2 * h)
    assert np.abs(fd_acc - acc[1:-1]).max() <= acc_tol
    fd2_pos = (pos[2:] - 2 * pos[1:-1] + pos[:-2]) / h**2
    assert np.abs(fd2_pos - acc[1:-1]).max() <= acc_tol

    # heading: psi is atan2(vy, vx) where P moves, psi_dot its rate
    speed = np.hypot(vel[:, 0], vel[:, 1])
    moving = speed > 1e-3 * v_scale
    wrapped = np.angle(np.exp(1j * (r[:, PSI] - np.arctan2(vel[:, 1], vel[:, 0]))))
    assert np.abs(wrapped[moving]).max() < 1e-9
    assert np.abs(np.diff(r[:, PSI])).max() < 0.5  # unwrapped: no 2π jumps
    fd_psi = (r[2:, PSI] - r[:-2, PSI]) / (2 * h)
    inner = moving[1:-1] & moving[2:] & moving[:-2]
    psi_dot_scale = np.abs(r[:, PSI_DOT]).max() + 1e-12
    psi_dot_tol = 1e-4 * psi_dot_scale + np.abs(np.diff(r[:, PSI_DOT])).max()  # as for acc
    assert np.abs(fd_psi - r[1:-1, PSI_DOT])[inner].max() <= psi_dot_tol

    # before 0: the start; after the period: the next lap, or at rest on the goal
    others = [c for c in range(8) if c != PSI]  # psi is unwrapped along each tabulated grid
    before = ref.tabulate(np.array([-5.0, 0.0]))
    np.testing.assert_array_equal(before[0], before[1])
    np.testing.assert_allclose(before[1, others], r[0, others], rtol=0, atol=1e-12)
    later = np.array([1e-3, 0.3, 0.7]) * big_t
    after = ref.tabulate(big_t + later)
    if ref.laps:
        np.testing.assert_allclose(after[:, others], ref.tabulate(later)[:, others], rtol=0,
                                   atol=1e-9 * (np.abs(r[:, others]).max() + 1.0))
    else:
        np.testing.assert_array_equal(after[:, [VX, VY, AX, AY]], 0.0)
        np.testing.assert_allclose(after[:, [X, Y]], r[[-1, -1, -1]][:, [X, Y]], atol=1e-12)
    end = ref.tabulate(np.array([big_t]))
    np.testing.assert_allclose(end[0, [X, Y]], r[-1, [X, Y]], rtol=0, atol=1e-12)
    assert np.abs(np.angle(np.exp(1j * (end[0, PSI] - r[-1, PSI])))) < 1e-9

    # traversed once: polyline length = speed integral = the path's own length
    arc = np.hypot(*np.diff(pos, axis=0).T).sum()
    speed_integral = np.sum(0.5 * (speed[1:] + speed[:-1])) * h
    assert arc == pytest.approx(ref.length, rel=1e-5)
    assert speed_integral == pytest.approx(ref.length, rel=1e-5)
    return r


def check_closed(r: np.ndarray, turns: int | None) -> None:
    """A closed path ends where it starts, heading the same way (after `turns` turns, if given)."""
    scale = np.abs(r[:, [X, Y]]).max() + 1.0
    np.testing.assert_allclose(r[-1, [X, Y]], r[0, [X, Y]], rtol=0, atol=1e-9 * scale)
    if turns is not None:
        assert r[-1, PSI] - r[0, PSI] == pytest.approx(2 * np.pi * turns, abs=1e-6)


def check_constant_speed(ref: Reference, r: np.ndarray, rel: float) -> None:
    speed = np.hypot(r[:, VX], r[:, VY])
    np.testing.assert_allclose(speed, ref.length / ref.period, rtol=rel)


def check_rests_at_ends(r: np.ndarray) -> None:
    np.testing.assert_allclose(r[[0, -1]][:, [VX, VY, AX, AY]], 0.0, atol=1e-12)


def check_through(ref: Reference, r: np.ndarray, points) -> None:
    """Every waypoint lies on the tabulated curve (to the sampling resolution)."""
    pos = r[:, [X, Y]]
    step = np.hypot(*np.diff(pos, axis=0).T).max()
    for p in np.asarray(points, dtype=float):
        assert np.hypot(*(pos - p).T).min() <= step


def test_check_kinematics_detects_an_acceleration_jump() -> None:
    """The C² check is not vacuous: two half circles of different radii fail it."""
    class Jump:
        period, length, laps = 2.0, 0.0, False

        def tabulate(self, t: np.ndarray) -> np.ndarray:
            tc = np.clip(t, 0.0, self.period)
            a = np.where(tc < 1.0, 1.0, 2.0)
            out = np.zeros((len(tc), 8))
            out[:, X] = np.where(tc < 1.0, 0.5 * tc**2, 0.5 + (tc - 1) + (tc - 1) ** 2)
            out[:, VX] = np.where(tc < 1.0, tc, 1.0 + 2.0 * (tc - 1))
            out[:, AX] = a
            return out

    with pytest.raises(AssertionError):
        check_kinematics(Jump(), n=2001)


# --- built-ins ------------------------------------------------------------------------------------

@pytest.mark.parametrize("kwargs", [{}, {"radius": 2.0, "center": (1.0, -3.0), "direction": -1,
                                         "start_angle": 0.3}])
def test_circle(kwargs: dict) -> None:
    ref = Circle(20.0, **kwargs)
    r = check_kinematics(ref)
    check_closed(r, turns=ref.direction)
    check_constant_speed(ref, r, rel=1e-12)
    np.testing.assert_allclose(np.hypot(r[:, X] - ref.center[0], r[:, Y] - ref.center[1]),
                               ref.radius, rtol=1e-12)
    assert ref.length == pytest.approx(2 * np.pi * ref.radius)


def test_circle_default_starts_at_the_bottom_heading_east() -> None:
    row = Circle(360.0).tabulate(np.array([0.0]))[0]
    np.testing.assert_allclose(row[[X, Y, VX, VY, PSI]],
                               [0.0, -5.0, 2 * np.pi * 5 / 360, 0.0, 0.0], atol=1e-12)


@pytest.mark.parametrize("kwargs", [{}, {"size": 3.0, "half_width": 1.0, "tip_radius": 0.2,
                                         "center": (2.0, 1.0), "direction": -1}])
def test_leaf(kwargs: dict) -> None:
    ref = Leaf(30.0, **kwargs)
    r = check_kinematics(ref)
    check_closed(r, turns=ref.direction)
    check_constant_speed(ref, r, rel=1e-9)
    speed = np.hypot(r[:, VX], r[:, VY])
    curvature = np.abs(r[:, PSI_DOT]) / speed
    # the prompt turns: curvature peaks at 1/tip_radius at the two tips, and stays bounded
    assert curvature.max() == pytest.approx(1.0 / ref.tip_radius, rel=1e-4)
    dx, dy = r[:, X] - ref.center[0], r[:, Y] - ref.center[1]
    assert np.abs(dx).max() == pytest.approx(ref.size, rel=1e-6)
    assert np.abs(dy).max() == pytest.approx(ref.half_width, rel=1e-6)
    np.testing.assert_allclose(r[0, [X, Y]], [ref.center[0], ref.center[1] - ref.half_width],
                               atol=1e-12)
    assert np.cos(r[0, PSI]) == pytest.approx(ref.direction)  # along +x for ccw, -x for cw


def test_leaf_defaults_are_comparable_to_the_circle() -> None:
    leaf = Leaf(360.0)
    assert 2 * leaf.size == pytest.approx(2 * Circle(360.0).radius)
    assert 20.0 < leaf.length < 30.0


@pytest.mark.parametrize("kwargs, field", [
    ({"size": 0.0}, "trajectory.size"),
    ({"half_width": 6.0}, "trajectory.half_width"),
    ({"tip_radius": 2.0}, "trajectory.tip_radius"),  # above half_width²/size = 1.25
    ({"tip_radius": -0.1}, "trajectory.tip_radius"),
    ({"center": (0.0,)}, "trajectory.center"),
    ({"direction": 0}, "trajectory.direction"),
])
def test_leaf_rejects_bad_options(kwargs: dict, field: str) -> None:
    with pytest.raises(InputError) as err:
        Leaf(30.0, **kwargs)
    assert err.value.field == field


# --- waypoint and timed splines (through CSV files) -----------------------------------------------

def test_csv_open_waypoints(tmp_path: Path) -> None:
    ref = load_csv_reference(write_csv(tmp_path / "open.csv", "x,y", OPEN_POINTS), 40.0)
    assert isinstance(ref, WaypointSpline) and not ref.closed and ref.period == 40.0
    r = check_kinematics(ref)
    check_rests_at_ends(r)
    np.testing.assert_allclose(r[[0, -1]][:, [X, Y]], [OPEN_POINTS[0], OPEN_POINTS[-1]],
                               atol=1e-9)
    check_through(ref, r, OPEN_POINTS)
    # cruise between the ramps
    speed = np.hypot(r[:, VX], r[:, VY])
    assert speed.max() == pytest.approx(ref.length / (40.0 * (1 - 0.1)), rel=2e-3)


def test_csv_closed_waypoints(tmp_path: Path) -> None:
    ref = load_csv_reference(write_csv(tmp_path / "closed.csv", "x,y", CLOSED_POINTS), 30.0)
    assert isinstance(ref, WaypointSpline) and ref.closed
    r = check_kinematics(ref)
    check_closed(r, turns=1)
    check_constant_speed(ref, r, rel=2e-3)
    check_through(ref, r, CLOSED_POINTS)


def test_csv_self_crossing_waypoints(tmp_path: Path) -> None:
    eight = load_csv_reference(write_csv(tmp_path / "eight.csv", "x,y", EIGHT_POINTS), 30.0)
    assert eight.closed
    r = check_kinematics(eight)
    check_closed(r, turns=0)  # a figure eight turns one way, then back
    check_constant_speed(eight, r, rel=2e-3)
    check_through(eight, r, EIGHT_POINTS)

    loop = load_csv_reference(write_csv(tmp_path / "loop.csv", "x,y", CROSSING_OPEN_POINTS), 30.0)
    assert not loop.closed
    r = check_kinematics(loop)
    check_rests_at_ends(r)
    check_through(loop, r, CROSSING_OPEN_POINTS)


def test_csv_timed_samples(tmp_path: Path) -> None:
    t = np.arange(5.0, 16.0)
    rows = np.c_[t, t - 5.0, 2.0 * np.sin(t / 2.0)]
    path = write_csv(tmp_path / "timed.csv", "t,x,y", rows)
    ref = load_csv_reference(path)
    assert isinstance(ref, TimedSpline)
    assert ref.period == pytest.approx(10.0)  # its own span, times shifted to start at 0
    r = check_kinematics(ref)
    np.testing.assert_allclose(ref.tabulate(t - 5.0)[:, [X, Y]], rows[:, 1:], atol=1e-12)
    assert r[0, X] == pytest.approx(0.0)


def test_csv_header_tolerates_spaces_case_and_trailing_blank_lines(tmp_path: Path) -> None:
    path = tmp_path / "p.csv"
    path.write_text(" X , Y \n0, 0\n2,1\n 4 ,0\n\n\n")
    assert isinstance(load_csv_reference(path), WaypointSpline)


def test_waypoint_spline_options() -> None:
    # forced closed: the first point is appended
    ref = WaypointSpline(CLOSED_POINTS[:-1], 20.0, closed=True)
    check_closed(check_kinematics(ref), turns=1)
    # forced open on a loop: rests at both ends
    ref = WaypointSpline(CLOSED_POINTS, 20.0, closed=False)
    check_rests_at_ends(check_kinematics(ref))
    # constant speed on an open path; ramps on a closed one
    ref = WaypointSpline(OPEN_POINTS, 20.0, speed_profile="constant")
    check_constant_speed(ref, check_kinematics(ref), rel=2e-3)
    ref = WaypointSpline(CLOSED_POINTS, 20.0, speed_profile="ramped")
    check_rests_at_ends(check_kinematics(ref))
    # duplicates dropped; a triangle (3 distinct + closing point) is the smallest closed path
    ref = WaypointSpline([[0, 0], [0, 0], [3, 0], [3, 0], [0, 4], [0, 0]], 20.0)
    assert ref.closed and len(ref.points) == 4
    check_closed(check_kinematics(ref), turns=1)


@pytest.mark.parametrize("points, kwargs", [
    ([[0, 0], [1, 1]], {}),
    ([[0, 0], [1, 1], [1, 1]], {}),
    ([[0, 0], [1, 1], [0, 0]], {}),  # closed: 2 distinct points
    ([[0, 0], [1, 0], [2, 0], [1, 0]], {"closed": False}),  # back and forth: a cusp
    ([[0, 0, 0], [1, 1, 1], [2, 0, 1]], {}),
    ([[0, 0], [1, np.nan], [2, 0]], {}),
    (OPEN_POINTS, {"speed_profile": "fast"}),
    (OPEN_POINTS, {"ramp_fraction": 0.7}),
])
def test_waypoint_spline_rejects(points, kwargs: dict) -> None:
    with pytest.raises(InputError):
        WaypointSpline(points, 20.0, **kwargs)


def test_timed_spline_rejects() -> None:
    with pytest.raises(InputError):
        TimedSpline([0.0, 1.0], [[0, 0], [1, 1]])
    with pytest.raises(InputError):
        TimedSpline([0.0, 2.0, 1.0], [[0, 0], [1, 1], [2, 0]])
    with pytest.raises(InputError):
        TimedSpline([0.0, 1.0, 2.0], [[0, 0], [1, 1]])
    assert TimedSpline([0.0, 1.0, 2.0], [[0, 0], [1, 1], [2, 0]], bc_type="natural").period == 2


BAD_CSV = {
    "header": ("a,b\n0,0\n1,1\n2,0\n", "'t,x,y'"),
    "no header": ("0,0\n1,1\n2,0\n", "'x,y'"),
    "non-numeric": ("x,y\n0,0\n1,abc\n2,0\n", "line 3, column y"),
    "nan": ("x,y\n0,0\nnan,1\n2,0\n", "line 3, column x"),
    "inf": ("x,y\n0,0\n1,1\n2,inf\n", "line 4, column y"),
    "too few": ("x,y\n0,0\n1,1\n", "at least 3"),
    "too few distinct": ("x,y\n0,0\n0,0\n1,1\n1,1\n", "at least 3"),
    "non-increasing t": ("t,x,y\n0,0,0\n1,1,0\n1,2,0\n3,3,1\n", "line 4"),
    "too few timed": ("t,x,y\n0,0,0\n1,1,0\n", "at least 3"),
    "ragged": ("x,y\n0,0\n1\n2,0\n", "line 3"),
    "blank line inside": ("x,y\n0,0\n\n1,1\n2,0\n", "line 3"),
    "empty": ("", "header"),
}


@pytest.mark.parametrize("case", sorted(BAD_CSV))
def test_bad_csv(tmp_path: Path, case: str) -> None:
    text, expected = BAD_CSV[case]
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(InputError) as err:
        load_csv_reference(path)
    assert err.value.field == "trajectory"
    assert str(path) in str(err.value) and expected in str(err.value)
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("kind", ["missing", "directory", "not utf-8"])
def test_unreadable_csv(tmp_path: Path, kind: str) -> None:
    path = {"missing": tmp_path / "nope.csv", "directory": tmp_path,
            "not utf-8": tmp_path / "latin.csv"}[kind]
    if kind == "not utf-8":
        path.write_bytes(b"x,y\n0,0\n1,\xe9\n")
    with pytest.raises(InputError) as err:
        load_csv_reference(path)
    assert err.value.field == "trajectory" and str(path) in str(err.value)


# --- registry -------------------------------------------------------------------------------------

def test_defaults_are_plain_data_and_build() -> None:
    assert {"circle", "leaf", "roundabout"} <= set(TRAJECTORIES.names())
    assert trajectory_defaults("circle") == {"radius": 5.0, "center": [0.0, 0.0],
                                             "direction": 1, "start_angle": -math.pi / 2,
                                             "period": 0.0, "speed": 0.0}
    for name in TRAJECTORIES.names():
        defaults = trajectory_defaults(name)
        json.loads(json.dumps(defaults))
        ref = make_reference({"name": name, **defaults})
        assert isinstance(ref, Reference)
        assert ref.period == pytest.approx(registry.default_timing(name).period_for(ref.length))


def test_the_default_speeds_are_the_papers() -> None:
    """One lap of the circle and the leaf in the paper's 360 s; the roundabout route at the paper
    run's mean speed, its planned 52.2 m in 360 s, so that another route keeps the speed."""
    assert make_reference({"name": "circle"}).period == PAPER_PERIOD == 360.0
    assert make_reference({"name": "leaf"}).period == 360.0
    route = make_reference({"name": "roundabout"})
    assert route.length == pytest.approx(PAPER_ROUTE_LENGTH, abs=1e-4)  # the plan has not moved
    assert route.period == pytest.approx(360.0, abs=1e-3)
    longer = make_reference({"name": "roundabout", "exit": "west"})
    assert longer.length > route.length + 5.0
    assert longer.length / longer.period == pytest.approx(PAPER_ROUTE_SPEED, rel=1e-12)


@pytest.mark.parametrize("name", ["circle", "leaf", "roundabout"])
def test_the_speed_at_a_time_does_not_depend_on_the_run(name: str) -> None:
    """A 5 s run and a 360 s run see the same reference over their first 5 s: the speed is the
    path's, not the run's."""
    t = np.arange(0.0, 5.0, 1e-3)
    short = build(resolve(overrides={"trajectory.name": name, "duration": 5.0,
                                     "plant": "analytic"})).ref
    full = make_reference(resolve(overrides={"trajectory.name": name})["trajectory"]).tabulate(
        np.arange(0.0, 360.0, 1e-3))[: len(t)]
    np.testing.assert_array_equal(short, full)
    speed = np.hypot(short[:, VX], short[:, VY])
    if name != "roundabout":  # the route starts from rest
        assert speed == pytest.approx(make_reference({"name": name}).length / 360.0, rel=1e-9)


def test_closed_paths_lap_again() -> None:
    for name in ("circle", "leaf"):
        ref = make_reference({"name": name})
        t = np.linspace(0.0, 360.0, 7)
        np.testing.assert_allclose(ref.tabulate(t + 360.0)[:, :PSI], ref.tabulate(t)[:, :PSI],
                                   atol=1e-9)
        r = ref.tabulate(np.arange(0.0, 900.0, 0.01))
        turns = (r[-1, PSI] - r[0, PSI]) / (2 * np.pi)
        assert turns == pytest.approx(2.5, abs=1e-3)  # 900 s: two laps and a half


def test_the_route_rests_at_its_goal_after_a_smooth_arrival() -> None:
    ref = make_reference({"name": "roundabout"})
    big_t = ref.period
    t = np.arange(0.0, 400.0, 1e-3)
    r = ref.tabulate(t)
    at_rest = t > big_t
    assert at_rest.sum() > 30_000
    np.testing.assert_array_equal(r[at_rest][:, [VX, VY, AX, AY, PSI_DOT]], 0.0)
    assert (r[at_rest][:, [X, Y]] == r[at_rest][0, [X, Y]]).all()
    assert np.ptp(r[at_rest, PSI]) == 0.0  # the heading holds
    # the arrival: no jump in acceleration (the quintic ramp's acceleration is 0 at its end)
    acc = np.hypot(r[:, AX], r[:, AY])
    last = int(np.argmax(at_rest)) - 1
    assert acc[last] < 1e-6 * acc.max()
    assert np.abs(np.diff(acc)).max() < 1e-3 * acc.max()


def test_period_and_speed_override_the_default() -> None:
    assert make_reference({"name": "circle", "period": 120.0}).period == 120.0
    ref = make_reference({"name": "circle", "speed": 0.5})
    assert ref.period == pytest.approx(2 * np.pi * 5.0 / 0.5)
    assert np.hypot(*ref.tabulate(np.array([3.0]))[0, [VX, VY]]) == pytest.approx(0.5)
    route = make_reference({"name": "roundabout", "speed": 0.5})
    assert route.period == pytest.approx(route.length / 0.5)
    assert make_reference({"name": "roundabout", "period": 100.0}).period == 100.0
    # 0 is the default timing, for either key
    assert make_reference({"name": "leaf", "period": 0, "speed": 0.0}).period == 360.0


@pytest.mark.parametrize("spec, field", [
    ({"name": "circle", "period": -1.0}, "trajectory.period"),
    ({"name": "circle", "period": "360"}, "trajectory.period"),
    ({"name": "circle", "period": True}, "trajectory.period"),
    ({"name": "circle", "speed": float("nan")}, "trajectory.speed"),
    ({"name": "circle", "speed": -0.1}, "trajectory.speed"),
    ({"name": "circle", "speed": 1e-320}, "trajectory.speed"),  # an infinite period
    ({"name": "circle", "period": 100.0, "speed": 0.2}, "trajectory.speed"),
])
def test_bad_timings_are_refused(spec: dict, field: str) -> None:
    with pytest.raises(InputError) as err:
        make_reference(spec)
    assert err.value.field == field and "\n" not in str(err.value)


def test_csv_timing(tmp_path: Path) -> None:
    lap = write_csv(tmp_path / "lap.csv", "x,y", CLOSED_POINTS)
    ref = make_reference({"name": str(lap)})
    assert ref.laps and ref.length / ref.period == pytest.approx(PAPER_ROUTE_SPEED)
    assert make_reference({"name": str(lap), "period": 50.0}).period == 50.0
    assert make_reference({"name": str(lap), "speed": 1.0}).period == pytest.approx(ref.length)
    route = make_reference({"name": str(write_csv(tmp_path / "o.csv", "x,y", OPEN_POINTS))})
    assert not route.laps
    timed = write_csv(tmp_path / "timed.csv", "t,x,y", [[0, 0, 0], [1, 1, 0], [2, 2, 1]])
    assert make_reference({"name": str(timed)}).period == 2.0
    for key in ("period", "speed"):
        with pytest.raises(InputError) as err:
            make_reference({"name": str(timed), key: 3.0})
        assert err.value.field == f"trajectory.{key}" and "own times" in str(err.value)


def test_a_timed_csv_rests_after_its_last_sample(tmp_path: Path) -> None:
    timed = write_csv(tmp_path / "timed.csv", "t,x,y", [[0, 0, 0], [1, 1, 0], [2, 2, 1]])
    r = make_reference({"name": str(timed)}).tabulate(np.array([2.0 + 1e-9, 5.0]))
    np.testing.assert_array_equal(r[:, [VX, VY, AX, AY]], 0.0)
    np.testing.assert_allclose(r[:, [X, Y]], [[2.0, 1.0], [2.0, 1.0]])


def test_closed_csv_laps_join_without_an_acceleration_jump(tmp_path: Path) -> None:
    ref = make_reference({"name": str(write_csv(tmp_path / "l.csv", "x,y", CLOSED_POINTS)),
                          "period": 30.0})
    h = 1e-6
    seam = ref.tabulate(np.array([30.0 - h, 30.0 + h, 15.0 - h, 15.0 + h]))
    jump = np.abs(seam[1, [AX, AY]] - seam[0, [AX, AY]]).max()
    smooth = np.abs(seam[3, [AX, AY]] - seam[2, [AX, AY]]).max()  # mid-lap, over the same 2h
    assert jump < 10 * smooth + 1e-9


def test_make_reference_options() -> None:
    ref = make_reference({"name": "circle", "radius": 3, "center": [1, 2], "direction": -1})
    assert isinstance(ref, Circle) and (ref.radius, ref.center, ref.direction) == (3, (1, 2), -1)
    assert isinstance(make_reference({"name": "leaf", "size": 4.0}), Leaf)


def test_make_reference_csv(tmp_path: Path) -> None:
    path = write_csv(tmp_path / "lap.CSV", "x,y", CLOSED_POINTS)
    ref = make_reference({"name": str(path), "period": 25.0})
    assert isinstance(ref, WaypointSpline) and ref.period == 25.0
    with pytest.raises(InputError) as err:
        make_reference({"name": str(path), "radius": 2.0})
    assert err.value.field == "trajectory.radius"
    with pytest.raises(InputError) as err:
        make_reference({"name": str(tmp_path / "missing.csv")})
    assert "missing.csv" in str(err.value)


@pytest.mark.parametrize("spec, field, text", [
    ({"name": "circel"}, "trajectory.name", "did you mean 'circle'"),
    ({"name": "spiral"}, "trajectory.name", "circle, leaf"),
    ({"radius": 3.0}, "trajectory.name", ".csv"),
    ({"name": "circle", "radus": 3.0}, "trajectory.radus", "did you mean 'radius'"),
    ({"name": "circle", "colour": "red"}, "trajectory.colour", "radius"),
    ({"name": "leaf", "sise": 3.0}, "trajectory.sise", "did you mean 'size'"),
    ({"name": "circle", "radius": 0.0}, "trajectory.radius", ">= 1e-06"),
    ({"name": "circle", "radius": -2.0}, "trajectory.radius", ">= 1e-06"),
    ({"name": "circle", "radius": 2e6}, "trajectory.radius", "<= 1e+06"),
    ({"name": "circle", "radius": "5"}, "trajectory.radius", "number"),
    ({"name": "circle", "radius": True}, "trajectory.radius", "number"),
    ({"name": "circle", "radius": float("nan")}, "trajectory.radius", "number"),
    ({"name": "circle", "center": [1.0]}, "trajectory.center", "pair"),
    ({"name": "circle", "center": "00"}, "trajectory.center", "pair"),
    ({"name": "circle", "center": [0.0, float("inf")]}, "trajectory.center", "pair"),
    ({"name": "circle", "direction": 2}, "trajectory.direction", "-1"),
    ({"name": "circle", "start_angle": None}, "trajectory.start_angle", "number"),
    ({"name": "leaf", "tip_radius": 5.0}, "trajectory.tip_radius", "half_width"),
])
def test_make_reference_errors(spec: dict, field: str, text: str) -> None:
    with pytest.raises(InputError) as err:
        make_reference(spec)
    assert err.value.field == field
    assert text in str(err.value) and "\n" not in str(err.value)


def test_make_reference_rejects_a_spec_that_is_not_a_table() -> None:
    with pytest.raises(InputError):
        make_reference("circle")  # type: ignore[arg-type]


def test_register_a_new_reference() -> None:
    def straight(timing: Timing, length: float = 10.0, heading: float = 0.0) -> Reference:
        return WaypointSpline([[0, 0], [length / 2, 0.1], [length, 0]], timing)

    try:
        register("straightish", straight, Timing(speed=1.0))
        assert trajectory_defaults("straightish") == {"length": 10.0, "heading": 0.0,
                                                      "period": 0.0, "speed": 0.0}
        ref = make_reference({"name": "straightish", "length": 20.0})
        assert ref.period == pytest.approx(ref.length)  # 1 m/s, the default it registered
        assert ref.tabulate(np.array([ref.period]))[0, X] == pytest.approx(20.0)
        assert make_reference({"name": "straightish", "period": 5.0}).period == 5.0
        with pytest.raises(InputError) as err:
            make_reference({"name": "straightish", "lenght": 2.0})
        assert "did you mean 'length'" in str(err.value)
        with pytest.raises(InputError) as err:
            make_reference({"name": "nope"})
        assert "straightish" in str(err.value)
    finally:
        TRAJECTORIES.unregister("straightish")
    with pytest.raises(InputError):
        register("lap.csv", straight)
    with pytest.raises(TypeError, match="speed"):
        register("clash", lambda timing, speed=1.0: Circle(timing))


def test_an_old_scenario_file_with_period_0_loads_at_the_paper_speed(tmp_path: Path) -> None:
    """scenario.toml files written before `speed` existed hold `period = 0`: they load, and 0 is
    now the path's own speed (one lap in 360 s), not the run's duration."""
    from wmr_mj.scenario import to_toml

    old = resolve(overrides={"plant": "analytic", "duration": 20.0})
    del old["trajectory"]["speed"]
    assert old["trajectory"]["period"] == 0.0
    path = tmp_path / "scenario.toml"
    path.write_text(to_toml(old))
    sc = resolve(path)
    assert sc["trajectory"]["speed"] == 0.0
    assert build(sc).reference.period == 360.0
