"""The MJCF robot, loaded through MjSpec with a parameter set applied.

models/wmr/wmr.xml holds the `paper` preset. Any other RobotParams is written into the spec here
(masses, inertias, wheel and castor positions, geom sizes), so there is one model file and the
numbers in it are checked against this code by tests/test_model.py.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path

import mujoco
import numpy as np

from wmr_mj.params import RobotParams, friction_torque_limit

# Package data of wmr_mj.models (the repository's models/ folder), wherever wmr_mj is installed.
_models = os.environ.get("WMR_MJ_MODELS")
MODEL_DIR: Traversable = Path(_models) if _models else resources.files("wmr_mj.models")
MODEL_XML: Traversable = MODEL_DIR / "wmr" / "wmr.xml"


def chassis_inertia_diag(p: RobotParams) -> tuple[float, float, float]:
    """Principal inertias of the chassis body about its CoM.

    izz is fixed by the paper's I (see RobotParams.chassis_body). Roll and pitch do not enter the
    planar dynamics; they are those of a flat plate of the chassis' width and thickness, with
    iyy = izz - ixx + (thickness term) so that the triangle inequality holds.
    """
    mass, _, izz = p.chassis_body()
    w, h = 2 * p.chassis_half_width, p.chassis_thickness
    ixx = mass * (w**2 + h**2) / 12.0
    iyy = izz - ixx + 2.0 * mass * h**2 / 12.0
    return ixx, iyy, izz


def apply_params(spec: mujoco.MjSpec, p: RobotParams) -> None:
    """Write a parameter set into a spec loaded from wmr.xml."""
    mass, com_x, _ = p.chassis_body()
    z_axle = p.r
    chassis = spec.body("chassis")
    chassis.pos = [0.0, 0.0, z_axle]
    chassis.mass = mass
    chassis.ipos = [com_x, 0.0, p.com_height - z_axle]
    chassis.inertia = list(chassis_inertia_diag(p))
    spec.site("P").pos = [p.d, 0.0, 0.0]
    length = p.chassis_front + p.chassis_rear
    box = spec.geom("chassis")
    box.size = [length / 2, p.chassis_half_width, p.chassis_thickness / 2]
    box.pos = [p.chassis_front - length / 2, 0.0, 0.0]
    _size_visuals(spec, p)

    for side, y in (("right", -p.b), ("left", p.b)):
        body = spec.body(f"wheel_{side}")
        body.pos = [0.0, y, 0.0]
        body.mass = p.mw
        body.inertia = [p.Im, p.Iw, p.Im]
        spec.geom(f"wheel_{side}").size = [p.r, 0.0, 0.0]
        spec.geom(f"wheel_{side}").friction = [p.friction, 0.005, 0.0001]
        spec.geom(f"wheel_{side}_visual").size = [p.r, p.wheel_width / 2, 0.0]

    fork = spec.body("castor_fork")
    fork.pos = [p.castor_x, 0.0, 0.0]
    fork.mass = p.castor_fork_mass
    fork.inertia = [p.castor_fork_inertia] * 3
    drop = z_axle - p.castor_radius
    spec.geom("castor_fork_visual").fromto = [0, 0, 0, -p.castor_trail, 0, -drop]
    cw = spec.body("castor_wheel")
    cw.pos = [-p.castor_trail, 0.0, -drop]
    cw.mass = p.castor_wheel_mass
    ia = p.castor_wheel_axle_inertia
    cw.inertia = [ia / 2, ia, ia / 2]
    spec.geom("castor_wheel").size = [p.castor_radius, 0.0, 0.0]
    spec.geom("castor_wheel_visual").size = [p.castor_radius, 0.01, 0.0]
    spec.joint("castor_swivel").damping = [p.castor_damping, 0.0, 0.0]


def _size_visuals(spec: mujoco.MjSpec, p: RobotParams) -> None:
    """The drawn frame, axle and wheel marks (class "visual": no contact, no mass) inside the
    collision box, leaving the drive wheels and the castor's swept circle open to view."""
    length, hw, half_t = p.chassis_front + p.chassis_rear, p.chassis_half_width, \
        p.chassis_thickness / 2
    rail = hw / 8
    for side, sign in (("right", -1.0), ("left", 1.0)):
        g = spec.geom(f"rail_{side}_visual")
        g.size = [length / 2, rail, half_t]
        g.pos = [p.chassis_front - length / 2, sign * (hw - rail), 0.0]
    for name, x in (("rear_bar_visual", -p.chassis_rear + rail),
                    ("front_bar_visual", p.chassis_front - rail)):
        spec.geom(name).size = [rail, hw, half_t]
        spec.geom(name).pos = [x, 0.0, 0.0]
    gap = p.r / 2
    x0 = p.r + gap
    x1 = max(p.castor_x - p.castor_trail - p.castor_radius - gap, x0 + 2e-3)
    deck = spec.geom("deck_visual")
    deck.size = [(x1 - x0) / 2, hw, half_t / 2]
    deck.pos = [(x0 + x1) / 2, 0.0, 0.0]
    nose = spec.geom("nose_visual")
    nose.size = [rail, hw / 2, half_t / 8]
    nose.pos = [p.chassis_front - rail, 0.0, half_t]
    axle = spec.geom("axle_visual")
    axle.fromto = [0.0, -p.b, 0.0, 0.0, p.b, 0.0]
    axle.size = [p.r / 10, 0.0, 0.0]
    for side in ("right", "left"):
        spec.geom(f"wheel_{side}_mark").size = [0.8 * p.r, 0.6 * p.wheel_width, 0.12 * p.r]
    spec.geom("castor_wheel_mark").size = [0.8 * p.castor_radius, 0.012, 0.12 * p.castor_radius]


def load_spec() -> mujoco.MjSpec:
    # as_file: a real path even if the package is imported from an archive (MuJoCo reads files).
    with resources.as_file(MODEL_XML) as path:
        return mujoco.MjSpec.from_file(str(path))


def build_model(p: RobotParams, timestep: float = 0.001,
                decorate: Callable[[mujoco.MjSpec], object] | None = None) -> mujoco.MjModel:
    """Compile the robot with parameters `p`; `decorate` may add scene geoms (roads, markers)."""
    spec = load_spec()
    apply_params(spec, p)
    spec.option.timestep = timestep
    if decorate is not None:
        decorate(spec)
    return spec.compile()


def body_totals(model: mujoco.MjModel) -> dict[str, float]:
    """Total mass m, the chassis' (all but the drive wheels) CoM x from A and the total yaw
    inertia I about A of the compiled robot (castor straight back), from the compiled model
    itself: the check that MuJoCo's robot is the paper's."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    root = model.body("chassis").id
    bodies = [i for i in range(model.nbody) if i != 0 and _is_under(model, i, root)]
    a = data.xpos[root].copy()
    mass = sum(model.body_mass[i] for i in bodies)
    wheels = {model.body("wheel_right").id, model.body("wheel_left").id}
    chassis = [i for i in bodies if i not in wheels]
    mc = sum(model.body_mass[i] for i in chassis)
    com = sum(model.body_mass[i] * data.xipos[i] for i in chassis) / mc
    izz = 0.0
    for i in bodies:
        rot = data.ximat[i].reshape(3, 3)
        inertia_world = rot @ np.diag(model.body_inertia[i]) @ rot.T
        dx, dy = data.xipos[i][:2] - a[:2]
        izz += inertia_world[2, 2] + model.body_mass[i] * (dx * dx + dy * dy)
    return {"m": float(mass), "com_x": float(com[0] - a[0]), "I": float(izz)}


def _is_under(model: mujoco.MjModel, body: int, root: int) -> bool:
    while body != 0:
        if body == root:
            return True
        body = int(model.body_parentid[body])
    return False


def wheel_floor_friction(model: mujoco.MjModel) -> float:
    """The sliding friction coefficient of the drive wheels' contact with the floor, as MuJoCo
    mixes the two geoms' coefficients: the higher-priority geom's, else the larger of the two.
    So it is not always robot.friction (the floor has its own)."""
    w, f = model.geom("wheel_right").id, model.geom("floor").id
    pw, pf = int(model.geom_priority[w]), int(model.geom_priority[f])
    if pw != pf:
        return float(model.geom_friction[w if pw > pf else f, 0])
    return float(max(model.geom_friction[w, 0], model.geom_friction[f, 0]))


@functools.lru_cache(maxsize=16)  # every run of a batch asks; a model compile each time
def friction_bound(p: RobotParams) -> float:
    """mu N r of one drive wheel on MuJoCo's floor, N m: params.friction_torque_limit with the
    friction coefficient and gravity of the compiled model (tests/test_model.py compares the
    static load with MuJoCo's settled contact force)."""
    model = build_model(p)
    g = float(-model.opt.gravity[2])
    return friction_torque_limit(p, g=g, mu=wheel_floor_friction(model))
