"""Maps as data and the laser-simulator planner on them, on a small map these tests define."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import tomli_w

from wmr_mj.cli import main
from wmr_mj.environment.maps import builtin_map, load_map, map_from_table
from wmr_mj.errors import InputError, PlanningError
from wmr_mj.planning.planner import plan

# An 8 m x 6 m room; a wall from the south wall up to y = 1 leaves a 2 m gap to the north wall.
ROOM = {
    "name": "map",
    "bounds": [-4.0, -3.0, 4.0, 3.0],
    "resolution": 0.1,
    "start": [-2.5, 0.0],
    "goal": [2.5, 0.0],
    "boxes": [{"center": [0.0, -1.0], "size": [0.6, 4.0], "yaw": 0.0, "height": 0.5}],
    "cylinders": [{"center": [-2.5, 2.0], "radius": 0.3, "height": 0.5}],
    "unmapped": {"boxes": [], "cylinders": [{"center": [2.5, -2.0], "radius": 0.3}]},
}
MARGIN = 0.3  # 0.5 m of clearance kept: the 2 m gap lets it through


def room(**changes: object) -> dict:
    return {**json.loads(json.dumps(ROOM)), **changes}


def dense(path: np.ndarray, spacing: float = 0.02) -> np.ndarray:
    out = [path[:1]]
    for a, b in zip(path[:-1], path[1:], strict=True):
        n = max(1, math.ceil(np.linalg.norm(b - a) / spacing))
        out.append(a + np.linspace(0, 1, n + 1)[1:, None] * (b - a))
    return np.vstack(out)


@pytest.fixture(scope="module")
def room_map():
    return map_from_table({k: v for k, v in ROOM.items() if k != "name"})


@pytest.fixture(scope="module")
def room_plan(room_map):
    return plan(room_map, margin=MARGIN)


def test_one_description_gives_grid_geoms_and_exact_clearance(room_map) -> None:
    import mujoco

    g = room_map.grid
    assert g.shape == (60, 80) and g.origin == (-4.0, -3.0)
    # The mapped wall is on the grid, the unmapped cylinder is not (but is in the scene).
    assert g.is_occupied([0.0, -1.0])[0] and not g.is_occupied([2.5, -2.0])[0]
    assert room_map.distance([[2.5, -2.0]])[0] == 0.0
    assert room_map.mapped_distance([[2.5, -2.0]])[0] > 0.5
    # Exact: (0, 2) is 1 m from the wall's north face and the north wall; (0, 2.5) 0.5 m.
    np.testing.assert_allclose(room_map.distance([[0.0, 2.0], [0.0, 2.5]]), [1.0, 0.5])
    spec = mujoco.MjSpec()
    names = room_map.add_to_spec(spec)
    model = spec.compile()
    assert {"env/box_00", "env/cylinder_00", "env/unmapped_cylinder_00",
            "env/wall_north"} <= set(names)
    gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "env/box_00")
    np.testing.assert_allclose(model.geom_size[gid], [0.3, 2.0, 0.25])


def test_plan_keeps_positive_clearance(room_map, room_plan) -> None:
    assert room_plan.reached and room_plan.min_clearance >= room_plan.required_clearance > 0
    pts = dense(room_plan.path_xy)
    # the exact distance to every shape the planner knows, all along the path
    assert room_map.mapped_distance(pts).min() >= room_plan.required_clearance - 1e-9
    np.testing.assert_allclose(room_plan.path_xy[0], ROOM["start"])
    np.testing.assert_allclose(room_plan.path_xy[-1], ROOM["goal"])
    assert room_plan.path_xy[:, 1].max() > 1.0  # over the wall's end, through the gap


def test_plan_is_deterministic(room_map, room_plan) -> None:
    again = plan(map_from_table({k: v for k, v in ROOM.items() if k != "name"}), margin=MARGIN)
    assert np.array_equal(again.nodes, room_plan.nodes)
    assert np.array_equal(again.path_xy, room_plan.path_xy)
    assert again.rays[-1][1].tobytes() == room_plan.rays[-1][1].tobytes()


def test_search_is_bounded_in_iterations(room_map) -> None:
    from wmr_mj.planning.laser_simulator import PlannerConfig

    with pytest.raises(PlanningError) as err:
        plan(room_map, margin=MARGIN, cfg=PlannerConfig(max_iterations=3))
    assert "max_iterations=3" in str(err.value)
    assert err.value.plan is not None and len(err.value.plan.nodes) == 4


def test_unreachable_goal_exits_1_and_shows_the_search(tmp_path, capsys) -> None:
    f = tmp_path / "room.toml"
    f.write_text(tomli_w.dumps({"environment": ROOM}))
    out = tmp_path / "plan"
    assert main(["plan", str(f), "--margin", "0.9", "--out", str(out)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot be reached with margin 0.9 m" in err[0]
    doc = json.loads((out / "plan.json").read_text())
    assert doc["reached"] is False and doc["nodes"] > 1
    assert (out / "plan.png").stat().st_size > 10_000 and not (out / "path.csv").exists()


def test_plan_command_on_a_map_file(tmp_path, capsys) -> None:
    f = tmp_path / "room.toml"
    f.write_text(tomli_w.dumps({"environment": ROOM}))
    out = tmp_path / "plan"
    assert main(["plan", str(f), "--margin", str(MARGIN), "--goal", "3,-2", "--out",
                 str(out)]) == 0
    doc = json.loads((out / "plan.json").read_text())
    assert {"start", "goal", "rule", "length", "min_clearance", "reached"} <= set(doc)
    assert doc["goal"] == [3.0, -2.0] and doc["rule"] == {} and doc["map"] == "room"
    xy = np.loadtxt(out / "path.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(xy[-1], [3.0, -2.0])


@pytest.mark.parametrize("change, field", [
    ({"boxes": [{"center": [0, 0], "size": [0.0, 1.0]}]}, "environment.boxes[0].size"),
    ({"cylinders": [{"center": [0, 0], "radius": -1.0}]}, "environment.cylinders[0].radius"),
    ({"boxes": [{"center": [0, 0], "size": [1, 1], "height": 0}]}, "environment.boxes[0].height"),
    ({"bounds": [1.0, 0.0, 1.0, 2.0]}, "environment.bounds"),
    ({"resolution": 0.0}, "environment.resolution"),
    ({"bounds": [-1e4, -1e4, 1e4, 1e4]}, "environment.resolution"),  # a grid too large
    ({"start": [-5.0, 0.0]}, "environment.start"),                   # outside the bounds
    ({"goal": [0.0, -1.0]}, "environment.goal"),                     # inside the wall
    ({"goal": [2.5, -2.0]}, "environment.goal"),                     # inside the unmapped one
    ({"boxes": [{"center": [0, 0], "size": [1, 1], "colour": "red"}]},
     "environment.boxes[0].colour"),
    ({"walls": "yes"}, "environment.walls"),
])
def test_bad_maps_are_refused(change, field) -> None:
    table = {k: v for k, v in room(**change).items() if k != "name"}
    with pytest.raises(InputError) as err:
        map_from_table(table)
    assert err.value.field == field, str(err.value)
    assert not isinstance(err.value, PlanningError)


def test_overlaps_that_close_the_goal_off_are_refused() -> None:
    # Four boxes overlapping at their corners make a pen round the goal, with nothing inside.
    pen = [{"center": [2.5, 1.0], "size": [2.3, 0.3]}, {"center": [2.5, -1.0], "size": [2.3, 0.3]},
           {"center": [1.5, 0.0], "size": [0.3, 2.3]}, {"center": [3.5, 0.0], "size": [0.3, 2.3]}]
    table = {k: v for k, v in room(boxes=pen).items() if k != "name"}
    with pytest.raises(InputError) as err:
        map_from_table(table)
    assert err.value.field == "environment.goal" and "close it off" in str(err.value)


def test_a_bad_map_file_is_one_line_and_exit_2(tmp_path, capsys) -> None:
    f = tmp_path / "bad.toml"
    f.write_text(tomli_w.dumps({"environment": room(cylinders=[{"center": [0, 2],
                                                               "radius": 0.0}])}))
    assert main(["plan", str(f), "--out", str(tmp_path / "p")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "environment.cylinders[0].radius" in err[0]


def test_built_in_maps() -> None:
    factory = builtin_map("factory")
    assert factory.walls and factory.road is None and len(factory.obstacles) > 10
    r = load_map("roundabout")
    assert r.road is not None and not r.walls and r.road.rule["circulation"] == "counter-clockwise"
    p = plan(factory)
    assert p.reached and p.min_clearance >= p.required_clearance
    assert factory.mapped_distance(dense(p.path_xy)).min() >= p.required_clearance - 1e-9


def test_mujoco_follows_the_planned_path_without_collision(tmp_path) -> None:
    from wmr_mj.runner import run_scenario
    from wmr_mj.scenario import resolve
    from wmr_mj.trajectories.registry import make_reference

    traj = {"name": "planned", "margin": MARGIN}
    ref = make_reference({**traj, "start": [], "goal": []}, ROOM)
    assert ref.length / ref.period == pytest.approx(0.1451, abs=1e-4)  # the paper run's speed
    sc = resolve({"plant": "mujoco", "duration": float(math.ceil(ref.period) + 2),
                  "disturbance": {"name": "none"}, "trajectory": traj, "environment": ROOM})
    r = run_scenario(sc, tmp_path / "run", rerun=False, progress=False)
    m = r["metrics"]
    assert r["status"] == "ok", r
    assert m["collisions"] == 0 and m["min_clearance"] > 0.2


def test_a_run_on_a_bad_map_is_one_line_and_exit_2(tmp_path, capsys) -> None:
    f = tmp_path / "bad.toml"
    f.write_text(tomli_w.dumps({"trajectory": {"name": "planned"},
                                "environment": room(goal=[0.0, -1.0])}))
    assert main(["run", "--config", str(f), "--plant", "analytic", "--duration", "1",
                 "--no-rerun", "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "environment.goal" in err[0] and "inside env/box_00" in err[0]


def test_a_run_whose_goal_cannot_be_reached_exits_1(tmp_path, capsys) -> None:
    f = tmp_path / "tight.toml"
    f.write_text(tomli_w.dumps({"trajectory": {"name": "planned", "margin": 0.9},
                                "environment": ROOM}))
    assert main(["run", "--config", str(f), "--plant", "analytic", "--duration", "1",
                 "--no-rerun", "--out", str(tmp_path / "run")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot be reached with margin 0.9 m" in err[0]


def test_shapes_added_to_the_planners_map_mark_the_same_grid_as_a_rebuild(room_map) -> None:
    from wmr_mj.environment.shapes import Box, Cylinder

    found = [Cylinder("seen/0", (2.0, 1.5), 0.25, 1.0), Box("seen/1", (-1.0, 2.0), (0.3, 0.1),
                                                            0.4, 1.0)]
    assert room_map.grid.occupied.any()  # built: the new map's grid is derived from it
    added = room_map.with_mapped(found)
    rebuilt = map_from_table({k: v for k, v in ROOM.items() if k != "name"}).with_mapped(found)
    assert np.array_equal(added.grid.occupied, rebuilt.grid.occupied)
    assert added.grid.is_occupied([2.0, 1.5])[0] and not room_map.grid.is_occupied([2.0, 1.5])[0]
    assert added.mapped_distance([[2.0, 1.5]])[0] == 0.0
    assert len(added.physical()) == len(room_map.physical())  # the scene is unchanged
