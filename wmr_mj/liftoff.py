"""What throws the MuJoCo robot off the floor under the paper's disturbance: the first control
steps of a run, measured.

    python -m wmr_mj.liftoff [--steps N] [--amplitude A]

Runs the default scenario's first steps on MuJoCo (the circle at the paper's speed, PD-AFC, the
paper's disturbance), through the project's own build, controller and plant, and after each step
reads the chassis' vertical speed and pitch rate and each drive wheel's contact force with the
floor (mj_contactForce: normal and friction). Then the same on MjSpec edits of the same model
(VARIANTS): frictionless drive wheels, what the wheel-hinge reaction alone does to the chassis;
and the contact solver's options the model chose, to show whether the launch depends on them.
docs/paper-mapping.md, "MuJoCo and the paper's disturbance", states what it shows.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np

from wmr_mj.build import build
from wmr_mj.scenario import resolve

_WHEELS = ("wheel_right", "wheel_left")


@dataclass(frozen=True)
class StepForces:
    """The state after one control step."""

    t: float
    vz: float            # chassis (A) vertical speed, m/s, world frame
    pitch_rate: float    # chassis angular speed about its own y axis (the axle), rad/s
    normal: tuple[float, float]    # floor contact normal force per drive wheel (r, l), N
    friction: tuple[float, float]  # floor contact friction force per drive wheel, N
    disturbance: tuple[float, float]  # the step's disturbance torque (r, l), N m


def frictionless_wheels(spec: mujoco.MjSpec) -> None:
    """Give the drive wheels' collision geoms zero friction, winning MuJoCo's mixing with the
    floor (which takes the larger coefficient at equal priority) and a normal-only contact."""
    for name in _WHEELS:
        g = spec.geom(name)
        g.friction = [0.0, 0.0, 0.0]
        g.condim = 1
        g.priority = 1


def _option(**kw: Any) -> Callable[[mujoco.MjSpec], None]:
    def edit(spec: mujoco.MjSpec) -> None:
        for k, v in kw.items():
            setattr(spec.option, k, v)

    return edit


# Edits of the model, by name ("as is": none).
VARIANTS: dict[str, Callable[[mujoco.MjSpec], None] | None] = {
    "as is": None,
    "frictionless drive wheels": frictionless_wheels,
    "impratio 1 (the model has 10)": _option(impratio=1.0),
    "pyramidal friction cones (the model has elliptic)": _option(
        cone=mujoco.mjtCone.mjCONE_PYRAMIDAL),
}


def first_steps(steps: int = 3, variant: str = "as is",
                overrides: dict[str, Any] | None = None) -> list[StepForces]:
    """The first `steps` control steps of the default MuJoCo run (with `overrides`) on the model
    edited by VARIANTS[variant]."""
    over = {"plant": "mujoco", "trajectory.period": 360.0, "duration": max(steps, 1) * 0.001,
            "dt": 0.001, **(overrides or {})}
    parts = build(resolve(overrides=over))
    edit = VARIANTS[variant]
    if edit is not None:
        # The plant is rebuilt on the edited model; everything else is the scenario's.
        from wmr_mj.build import initial_state
        from wmr_mj.plants.mujoco_plant import MujocoPlant

        parts.plant = MujocoPlant(parts.params, dt=parts.plant.dt, decorate=edit)
        parts.plant.reset(*initial_state(parts.ref[0], parts.params))
    plant, ctrl = parts.plant, parts.controller
    m, d = plant.model, plant.data
    wheel_geoms = [m.geom(n).id for n in _WHEELS]
    floor = m.geom("floor").id
    chassis_dof = int(m.joint("root").dofadr[0])
    f6 = np.zeros(6)
    out = []
    with plant.stepping():  # MuJoCo's warnings kept, as in a run
        for k in range(steps):
            tau = ctrl.step(plant.obs, parts.ref[k].tolist())
            dr, dl = float(parts.dist[k, 0]), float(parts.dist[k, 1])
            plant.step(*tau, dr, dl)
            # Contact forces of the step just taken: mj_step leaves the constraint forces of the
            # state it started from, which are the ones that acted during the step.
            normal, friction = [0.0, 0.0], [0.0, 0.0]
            for i in range(d.ncon):
                c = d.contact[i]
                for w, g in enumerate(wheel_geoms):
                    if {c.geom1, c.geom2} == {g, floor}:
                        mujoco.mj_contactForce(m, d, i, f6)
                        normal[w] += float(f6[0])
                        friction[w] += math.hypot(f6[1], f6[2])
            v = d.qvel
            out.append(StepForces(float(d.time), float(v[chassis_dof + 2]),
                                  float(v[chassis_dof + 4]), (normal[0], normal[1]),
                                  (friction[0], friction[1]), (dr, dl)))
    return out


def _table(rows: list[StepForces]) -> str:
    lines = ["step  t (s)   vz (m/s)  pitch rate (rad/s)  normal r, l (N)        "
             "friction r, l (N)      disturbance r, l (N m)"]
    for k, r in enumerate(rows):
        lines.append(f"{k:>4}  {r.t:.3f}  {r.vz:+9.4f}  {r.pitch_rate:+18.4f}  "
                     f"{r.normal[0]:10.4g} {r.normal[1]:10.4g}  "
                     f"{r.friction[0]:10.4g} {r.friction[1]:10.4g}  "
                     f"{r.disturbance[0]:10.4g} {r.disturbance[1]:10.4g}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m wmr_mj.liftoff", description=__doc__)
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--amplitude", type=float, default=None,
                    help="disturbance.amplitude, N m (default: the paper's)")
    a = ap.parse_args(argv)
    over = {} if a.amplitude is None else {"disturbance.amplitude": a.amplitude}
    for name in VARIANTS:
        print(f"the model {name}" if name == "as is" else name)
        print(_table(first_steps(a.steps, name, over)))
        print()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
