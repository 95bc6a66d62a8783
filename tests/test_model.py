import mujoco
import numpy as np
import pytest

from wmr_mj.model import MODEL_XML, apply_params, body_totals, build_model, load_spec
from wmr_mj.params import robot_params


def test_xml_holds_the_paper_preset():
    """The numbers written in wmr.xml are exactly what apply_params derives for `paper`."""
    raw = mujoco.MjModel.from_xml_path(str(MODEL_XML))
    built = build_model(robot_params())
    for attr in ("body_mass", "body_inertia", "body_ipos", "body_pos", "geom_size", "geom_pos",
                 "site_pos", "dof_damping"):
        np.testing.assert_allclose(getattr(raw, attr), getattr(built, attr), atol=1e-9,
                                   err_msg=attr)


def test_compiled_robot_has_the_papers_totals():
    t = body_totals(build_model(robot_params()))
    assert t["m"] == pytest.approx(36.0)
    assert t["com_x"] == pytest.approx(0.5)   # the chassis' (all but the drive wheels)
    assert t["I"] == pytest.approx(18.0)      # about A


def test_other_parameter_set_changes_the_compiled_model():
    p = robot_params({"m": 50.0, "I": 25.0, "b": 0.2, "r": 0.15})
    model = build_model(p)
    t = body_totals(model)
    assert t["m"] == pytest.approx(50.0) and t["I"] == pytest.approx(25.0)
    assert model.body("wheel_left").pos[1] == pytest.approx(0.2)
    assert model.body("wheel_right").pos[1] == pytest.approx(-0.2)
    assert model.geom("wheel_left").size[0] == pytest.approx(0.15)
    assert model.body("chassis").pos[2] == pytest.approx(0.15)


def test_sensors_and_actuators_are_there():
    spec = load_spec()
    apply_params(spec, robot_params())
    m = spec.compile()
    for s in ("torque_right", "torque_left", "speed_right", "speed_left", "chassis_pos",
              "chassis_quat"):
        assert m.sensor(s).id >= 0
    assert m.nu == 2
    assert m.joint("castor_swivel").type == mujoco.mjtJoint.mjJNT_HINGE


def _settled_wheel_contacts(p):
    """MuJoCo's normal force and friction coefficient of each drive wheel's floor contact,
    the robot settled at rest (as every run starts)."""
    from wmr_mj.plants.mujoco_plant import MujocoPlant

    plant = MujocoPlant(p)
    m, d = plant.model, plant.data
    for _ in range(500):
        mujoco.mj_step(m, d)
    mujoco.mj_forward(m, d)
    wheels = {m.geom("wheel_right").id, m.geom("wheel_left").id}
    f = np.zeros(6)
    out = []
    for i in range(d.ncon):
        c = d.contact[i]
        if {c.geom1, c.geom2} & wheels:
            mujoco.mj_contactForce(m, d, i, f)
            out.append((f[0], c.friction[0]))
    assert len(out) == 2
    return out


@pytest.mark.parametrize("over", [{}, {"m": 50.0, "d": 0.3, "castor_x": 1.2,
                                       "castor_trail": 0.03, "friction": 1.5}])
def test_static_wheel_load_and_friction_are_those_of_mujocos_settled_contacts(over):
    from wmr_mj.model import friction_bound, wheel_floor_friction
    from wmr_mj.params import static_wheel_load

    p = robot_params(over)
    model = build_model(p)
    load = static_wheel_load(p, g=float(-model.opt.gravity[2]))
    for normal, mu in _settled_wheel_contacts(p):
        assert normal == pytest.approx(load, rel=1e-4)
        assert mu == wheel_floor_friction(model)
    assert friction_bound(p) == pytest.approx(wheel_floor_friction(model) * load * p.r)
    if not over:
        # The whole robot's centre of mass (m_c d / m = 0.478 m) over the castor's contact point
        # (1.49 m): 119.96 N, 12.0 N m, not the 118 N of d over the swivel axis.
        assert load == pytest.approx(119.96, abs=0.01)
        assert friction_bound(p) == pytest.approx(12.0, abs=0.01)


def test_wheel_floor_friction_follows_mujocos_mixing_rule():
    from wmr_mj.model import wheel_floor_friction

    # Equal priorities: the larger coefficient, so a wheel coefficient below the floor's 1.0
    # does not lower the contact's.
    assert wheel_floor_friction(build_model(robot_params({"friction": 0.4}))) == 1.0
    assert wheel_floor_friction(build_model(robot_params({"friction": 1.7}))) == 1.7
    spec = load_spec()
    apply_params(spec, robot_params({"friction": 0.4}))
    spec.geom("wheel_right").priority = 1
    model = spec.compile()
    assert wheel_floor_friction(model) == pytest.approx(0.4)
    # MuJoCo agrees: the contact it makes for that wheel has the wheel's coefficient.
    data = mujoco.MjData(model)
    for _ in range(100):
        mujoco.mj_step(model, data)
    wheel = model.geom("wheel_right").id
    mus = [c.friction[0] for c in data.contact[:data.ncon] if wheel in (c.geom1, c.geom2)]
    assert mus == [pytest.approx(0.4)]
