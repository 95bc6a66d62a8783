"""Robot parameters: the paper's values as the preset `paper`, the MuJoCo-only geometry beside
them, and the mass/inertia bookkeeping that makes both plants the same robot.

The paper (Sec. 4) gives r, b, d, m, mw, I, Iw. Everything else (where the castor sits, how big
the chassis box is, friction) the ideal model does not need and the paper does not give; those
values are chosen here and documented in models/wmr/README.md.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

from wmr_mj.errors import MAX_MAGNITUDE, MIN_POSITIVE, InputError


@dataclass(frozen=True)
class RobotParams:
    """One complete parameter set. SI units. `b` is HALF the track (Eq. 2 has r/(2b))."""

    # --- the paper's values (Sec. 4) ---
    r: float = 0.1          # wheel radius, m
    b: float = 0.02         # half the distance between the drive wheels, m
    d: float = 0.5          # axle midpoint A -> centre of mass (and -> tracked point P), m
    m: float = 36.0         # total mass, kg
    mw: float = 0.8         # one drive wheel's mass, kg
    I: float = 18.0  # noqa: E741 (the paper's symbol)
    # total yaw inertia about the vertical axis through A, kg m^2
    Iw: float = 0.00818     # one drive wheel's inertia about its axle, kg m^2
    # --- chosen for the MuJoCo model (not in the paper) ---
    castor_x: float = 1.5       # A -> castor swivel axis, m (3d: each wheel carries m g / 3)
    castor_trail: float = 0.01  # swivel axis -> castor wheel centre, trailing, m (see README)
    castor_radius: float = 0.05  # castor wheel radius, m
    castor_fork_mass: float = 0.1   # kg, part of m
    castor_wheel_mass: float = 0.1  # kg, part of m
    castor_fork_inertia: float = 1e-4  # kg m^2, each axis (a small fork)
    castor_damping: float = 1e-4   # swivel viscous friction, N m s/rad (the axle has none)
    chassis_rear: float = 0.2       # footprint extends this far behind A, m
    chassis_front: float = 1.7      # ... and this far ahead of A, m
    chassis_half_width: float = 0.2  # m
    chassis_thickness: float = 0.08  # m
    com_height: float = 0.1     # chassis centre of mass above the floor, m (low: the track is 4 cm)
    wheel_width: float = 0.016  # visual only: the collision shape is a sphere (see README)
    friction: float = 1.0       # wheel-floor Coulomb friction coefficient
    preset: str = "paper"

    @property
    def mc(self) -> float:
        """Chassis mass in the paper's sense: everything but the two drive wheels."""
        return self.m - 2.0 * self.mw

    @property
    def Im(self) -> float:
        """One drive wheel's inertia about a diameter: Iw / 2 (perpendicular-axis theorem for a
        planar wheel), written Im in models/wmr/README.md."""
        return 0.5 * self.Iw

    @property
    def castor_wheel_axle_inertia(self) -> float:
        return 0.5 * self.castor_wheel_mass * self.castor_radius**2  # a uniform disc

    def chassis_body(self) -> tuple[float, float, float]:
        """(mass, CoM x from A, yaw inertia about its own CoM) of the MuJoCo chassis body.

        Chosen so that the whole MuJoCo robot (chassis body + two wheels + castor fork + castor
        wheel, castor trailing straight back) has total mass m, centre of mass d ahead of A and
        total yaw inertia I about A: the ideal model's three numbers.
        """
        xf = self.castor_x
        xcw = self.castor_x - self.castor_trail
        mcast = self.castor_fork_mass + self.castor_wheel_mass
        mass = self.mc - mcast
        com_x = (self.mc * self.d - self.castor_fork_mass * xf
                 - self.castor_wheel_mass * xcw) / mass
        others = (2.0 * (self.mw * self.b**2 + self.Im)
                  + self.castor_fork_mass * xf**2 + self.castor_fork_inertia
                  + self.castor_wheel_mass * xcw**2 + 0.5 * self.castor_wheel_axle_inertia)
        izz = self.I - others - mass * com_x**2
        return mass, com_x, izz

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


PRESETS: dict[str, RobotParams] = {"paper": RobotParams()}
FIELDS: tuple[str, ...] = tuple(
    f.name for f in dataclasses.fields(RobotParams) if f.name != "preset")

_POSITIVE = ("r", "b", "m", "mw", "I", "Iw", "castor_x", "castor_radius", "castor_fork_mass",
             "castor_wheel_mass", "castor_fork_inertia", "chassis_front", "chassis_half_width",
             "chassis_thickness",
             "com_height", "wheel_width", "friction")
_MAX = MAX_MAGNITUDE
_NON_NEGATIVE = ("d", "castor_trail", "castor_damping", "chassis_rear")


def validate(p: RobotParams, prefix: str = "robot") -> RobotParams:
    """Refuse physically impossible parameter sets, naming the field."""
    # The bounds keep the inertia bookkeeping (squares of lengths times masses, and divisions by
    # them) far from float overflow and underflow; no wheeled robot comes near them in SI units.
    for name in _POSITIVE:
        v = getattr(p, name)
        if not (isinstance(v, (int, float)) and math.isfinite(v) and MIN_POSITIVE <= v <= _MAX):
            raise InputError(f"{prefix}.{name}", v,
                             f"a number >= {MIN_POSITIVE:g} and <= {_MAX:g}")
    for name in _NON_NEGATIVE:
        v = getattr(p, name)
        if not (isinstance(v, (int, float)) and math.isfinite(v)
                and (v == 0 or MIN_POSITIVE <= v <= _MAX)):
            raise InputError(f"{prefix}.{name}", v,
                             f"0, or a number >= {MIN_POSITIVE:g} and <= {_MAX:g}")
    mcast = p.castor_fork_mass + p.castor_wheel_mass
    if p.m <= 2 * p.mw + mcast:
        raise InputError(f"{prefix}.m", p.m,
                         f"more than the wheels and castor together ({2 * p.mw + mcast:g} kg)")
    if p.castor_trail >= p.castor_x:
        raise InputError(f"{prefix}.castor_trail", p.castor_trail, f"< castor_x ({p.castor_x:g})")
    if p.castor_x <= p.d:
        raise InputError(f"{prefix}.castor_x", p.castor_x,
                         f"> d ({p.d:g} m): the castor must be ahead of the centre of mass, "
                         "or the robot tips over")
    if p.chassis_front < p.castor_x:
        raise InputError(f"{prefix}.chassis_front", p.chassis_front,
                         f">= castor_x ({p.castor_x:g} m)")
    if p.castor_radius >= p.r:
        raise InputError(f"{prefix}.castor_radius", p.castor_radius, f"< r ({p.r:g} m)")
    mass, com_x, izz = p.chassis_body()
    if izz <= 0:
        raise InputError(f"{prefix}.I", p.I,
                         f"> {p.I - izz:.6g} kg m^2: the chassis' own inertia about its centre "
                         "of mass would be negative (I is about A and includes m_c d^2)")
    return p


def robot_params(spec: dict[str, Any] | None = None, prefix: str = "robot") -> RobotParams:
    """Build parameters from a scenario table: a preset name plus any overrides.

    `{"preset": "paper", "m": 40.0}` is the paper robot, 4 kg heavier.
    """
    spec = dict(spec or {})
    preset = spec.pop("preset", "paper")
    if preset not in PRESETS:
        raise InputError(f"{prefix}.preset", preset, f"one of {sorted(PRESETS)}")
    overrides: dict[str, Any] = {}
    for key, value in spec.items():
        if key not in FIELDS:
            import difflib

            near = difflib.get_close_matches(key, FIELDS, n=1)
            hint = f" (did you mean {near[0]!r}?)" if near else ""
            raise InputError(f"{prefix}.{key}", value, f"a key among {list(FIELDS)}{hint}")
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise InputError(f"{prefix}.{key}", value, "a number")
        overrides[key] = float(value)
    p = dataclasses.replace(PRESETS[preset], **overrides)
    if overrides:
        p = dataclasses.replace(p, preset=f"{preset}+custom")
    return validate(p, prefix)


@dataclass(frozen=True)
class ReducedModel:
    """The paper's Lagrangian model reduced to wheel speeds (docs/paper-mapping.md, "Model"):
    Mbar eta_dot + Vbar eta = tau."""

    params: RobotParams
    M: tuple[tuple[float, float], tuple[float, float]] = field(init=False)

    def __post_init__(self) -> None:
        p = self.params
        a = p.Iw + p.r**2 * (p.m * p.b**2 + p.I) / (4 * p.b**2)
        c = p.r**2 * (p.m * p.b**2 - p.I) / (4 * p.b**2)
        object.__setattr__(self, "M", ((a, c), (c, a)))

    @property
    def eigen_inertias(self) -> tuple[float, float]:
        """(straight-motion, turning) eigen-inertias of Mbar, kg m^2 (wheel space)."""
        (a, c), _ = self.M
        return a + c, a - c


def static_wheel_load(p: RobotParams, g: float = 9.81) -> float:
    """Normal force on one drive wheel of the robot at rest on level ground, N.

    The weight m g acts at the whole robot's centre of mass, mc d / m ahead of A (the drive
    wheels sit on the axle, the rest at d); the floor holds it at the drive wheels' contacts,
    under A, and at the castor wheel's, under its axle (castor_trail behind the swivel with the
    castor trailing straight back). Moments about A share it by lever arms.
    """
    com_x = p.mc * p.d / p.m
    castor_contact_x = p.castor_x - p.castor_trail
    return 0.5 * (1.0 - com_x / castor_contact_x) * p.m * g


def friction_torque_limit(p: RobotParams, g: float = 9.81, mu: float | None = None) -> float:
    """Largest wheel torque the floor can take before a drive wheel slips, N m: mu N r with the
    static load N of one drive wheel (`static_wheel_load`). `mu` defaults to robot.friction;
    wmr_mj.model.friction_bound gives the coefficient and gravity MuJoCo's model actually uses."""
    return (p.friction if mu is None else mu) * static_wheel_load(p, g) * p.r
