"""The robot's drawn parts (frame, wheel marks, castor) are visual only: the same robot without
them has the same masses, inertias, collision geoms and, step for step, the same motion and
contacts."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from wmr_mj.model import apply_params, load_spec
from wmr_mj.params import robot_params

VISUAL = ("rail_right_visual", "rail_left_visual", "rear_bar_visual", "front_bar_visual",
          "deck_visual", "nose_visual", "axle_visual", "wheel_right_visual", "wheel_left_visual",
          "wheel_right_mark", "wheel_left_mark", "castor_fork_visual", "castor_wheel_visual",
          "castor_wheel_mark")


def _model(params: dict | None, strip: bool) -> mujoco.MjModel:
    spec = load_spec()
    apply_params(spec, robot_params(params))
    if strip:
        for g in list(spec.geoms):
            if g.contype == 0 and g.conaffinity == 0:
                spec.delete(g)
    return spec.compile()


def _collision_geoms(m: mujoco.MjModel) -> dict[str, tuple]:
    out = {}
    for i in range(m.ngeom):
        if m.geom_contype[i] or m.geom_conaffinity[i]:
            out[m.geom(i).name] = tuple(np.concatenate([
                m.geom_size[i], m.geom_pos[i], m.geom_quat[i], m.geom_friction[i],
                m.geom_solref[i], [m.geom_type[i], m.geom_contype[i], m.geom_conaffinity[i],
                                   m.geom_bodyid[i], m.geom_condim[i]]]))
    return out


def test_every_drawn_part_is_visual_only_and_the_collision_box_is_not_drawn():
    m = _model(None, strip=False)
    for name in VISUAL:
        g = m.geom(name)
        assert (g.contype[0], g.conaffinity[0], g.group[0]) == (0, 0, 1), name
    for name in ("chassis", "wheel_right", "wheel_left", "castor_wheel"):
        assert m.geom(name).rgba[3] == 0.0, name  # collision shapes are transparent


@pytest.mark.parametrize("params", [None, {"b": 0.2, "r": 0.15, "chassis_rear": 0.0}])
def test_drawn_parts_change_no_mass_inertia_collision_or_motion(params):
    full, bare = _model(params, strip=False), _model(params, strip=True)
    assert full.ngeom == bare.ngeom + len(VISUAL)
    for attr in ("body_mass", "body_inertia", "body_ipos", "body_iquat", "body_pos"):
        assert np.array_equal(getattr(full, attr), getattr(bare, attr)), attr
    assert _collision_geoms(full) == _collision_geoms(bare)
    # A turn under unequal torques: same bits, same contacts, every step.
    df, db = mujoco.MjData(full), mujoco.MjData(bare)
    for step in range(400):
        df.ctrl[:] = db.ctrl[:] = (3.0, -1.0) if step < 200 else (-2.0, 2.5)
        mujoco.mj_step(full, df)
        mujoco.mj_step(bare, db)
        assert df.ncon == db.ncon
        assert np.array_equal(df.qpos, db.qpos) and np.array_equal(df.qvel, db.qvel)
        assert np.array_equal(df.sensordata, db.sensordata)
