"""Open-loop agreement of the two plants: the same torque profile on MuJoCo and on the ideal
model, from rest at the origin, compared pose by pose (`wmr-mj validate`)."""

from __future__ import annotations

import csv
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from wmr_mj.errors import MAX_MAGNITUDE, MAX_PROFILE_ROWS, MAX_STEPS, InputError, within
from wmr_mj.params import RobotParams
from wmr_mj.plants.analytic import AnalyticPlant
from wmr_mj.plants.mujoco_plant import MujocoPlant

TorqueProfile = Callable[[float], tuple[float, float]]


def _sine(t: float) -> tuple[float, float]:
    # Forward drive with a weave: the wheels never reverse, so the castor never flips round
    # (a reversing castor scrubs, and that is a castor study, not a plant-agreement check).
    s = 0.15 * math.sin(2.0 * math.pi * t / 5.0)
    return 0.2 + s, 0.2 - s


# Torques well inside the friction limit (about 12 N m per wheel with the paper robot).
PROFILES: dict[str, TorqueProfile] = {
    "straight": lambda t: (0.1, 0.1),
    "arc": lambda t: (0.3, 0.1),
    "spin": lambda t: (1.0, -1.0),
    "sine": _sine,
}
# What a profile is judged on. The spin profile is about rotation: its translation (the
# centripetal coupling m_c d w^2 pushes A forward) is a by-product, so it is judged on heading
# against the angle turned; every other profile on position against the distance travelled.
JUDGED_ON: dict[str, str] = {"spin": "heading"}
PROFILE_DURATION = 20.0
_FIELD = "profile"


def load_profile_csv(path: str | Path) -> tuple[TorqueProfile, float]:
    """A CSV of `t,tau_r,tau_l`, each row held until the next; the run lasts to the last t."""
    path = Path(path)
    try:
        with open(path, newline="", encoding="utf-8") as f:
            # read as it parses: a file too long, or not text, is refused at its first bad line
            data = _parse_profile(path, csv.reader(f))
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        why = e.strerror if isinstance(e, OSError) else f"{type(e).__name__}: {e}"
        raise InputError(_FIELD, str(path), f"a readable UTF-8 CSV file ({why})") from None
    if len(data) < 2:
        raise InputError(_FIELD, str(path), "at least 2 data rows")
    arr = np.array(data)
    if np.any(np.diff(arr[:, 0]) <= 0) or arr[0, 0] < 0:
        raise InputError(_FIELD, str(path), "t starting at >= 0 and strictly increasing")
    ts, tr, tl = arr[:, 0].tolist(), arr[:, 1].tolist(), arr[:, 2].tolist()

    def profile(t: float) -> tuple[float, float]:
        i = max(0, int(np.searchsorted(ts, t, side="right")) - 1)
        return tr[i], tl[i]

    return profile, float(arr[-1, 0])


def _parse_profile(path: Path, rows: Iterator[list[str]]) -> list[list[float]]:
    header = next(rows, None)
    if header is None or [c.strip() for c in header] != ["t", "tau_r", "tau_l"]:
        raise InputError(_FIELD, str(path), "a CSV whose header is exactly t,tau_r,tau_l")
    data = []
    for i, row in enumerate(rows, start=2):
        if not row:
            continue
        if len(data) == MAX_PROFILE_ROWS:
            raise InputError(_FIELD, f"{path}: more than {MAX_PROFILE_ROWS} rows",
                             f"at most {MAX_PROFILE_ROWS} rows")
        if len(row) != 3:
            raise InputError(_FIELD, f"{path}:{i}", "3 columns t,tau_r,tau_l")
        try:
            vals = [float(c) for c in row]
        except ValueError:
            raise InputError(_FIELD, f"{path}:{i}: {row}", "numbers") from None
        if not all(within(v) for v in vals):
            raise InputError(_FIELD, f"{path}:{i}: {row}",
                             f"finite numbers within ±{MAX_MAGNITUDE:g} (s, N m)")
        data.append(vals)
    return data


@dataclass
class Agreement:
    profile: str
    duration: float
    plants: dict[str, dict[str, float]]
    distance: float
    max_deviation: float
    angle_turned: float
    max_heading_deviation: float
    tol: float
    judged_on: str = "position"
    # Time of the first step at which a plant's pose was not finite (the run stops there; its
    # deviations are then no result and read null in the JSON).
    non_finite_at: float | None = None

    @property
    def ok(self) -> bool:
        if self.non_finite_at is not None:
            return False
        if self.judged_on == "heading":
            return self.max_heading_deviation <= self.tol * self.angle_turned
        return self.max_deviation <= self.tol * self.distance

    def to_json(self) -> dict[str, Any]:
        from wmr_mj.outputs.files import json_safe

        figures = {"distance": self.distance, "max_deviation": self.max_deviation,
                   "angle_turned": self.angle_turned,
                   "max_heading_deviation": self.max_heading_deviation}
        if self.non_finite_at is not None:
            figures = dict.fromkeys(figures)
        return json_safe({"profile": self.profile, "duration": self.duration,
                          "plants": self.plants, **figures, "tol": self.tol,
                          "judged_on": self.judged_on, "ok": self.ok,
                          "non_finite_at": self.non_finite_at})


def run_validation(params: RobotParams, profile: str, duration: float | None = None,
                   tol: float = 0.01, dt: float = 0.001) -> Agreement:
    if profile in PROFILES:
        torque, default_duration = PROFILES[profile], PROFILE_DURATION
    elif profile.endswith(".csv"):
        torque, default_duration = load_profile_csv(profile)
    else:
        raise InputError("--profile", profile, f"one of {sorted(PROFILES)} or a .csv file")
    if duration is None:
        duration, field = default_duration, _FIELD
        value: Any = f"{profile} (last t = {duration:g} s)"
    else:
        field, value = "--duration", duration
    steps = duration / dt
    if not 0 < steps <= MAX_STEPS:
        raise InputError(field, value, f"a duration of at most {MAX_STEPS:g} steps of {dt:g} s")
    if abs(steps - round(steps)) > 1e-9 * steps:
        # a rounded step count would run another duration than the one reported
        raise InputError(field, value, f"a duration of a whole number of {dt:g} s steps")
    plants = (MujocoPlant(params, dt=dt), AnalyticPlant(params, dt=dt))
    mj, an = plants
    # From rest, a real castor has already turned the way it is about to roll: align it with the
    # castor point's initial acceleration, which the ideal model gives after one step.
    probe = AnalyticPlant(params, dt=dt)
    probe.step(*torque(0.0), 0.0, 0.0)
    o = probe.obs
    v0 = params.r * (o.wr + o.wl) / 2
    w0 = params.r * (o.wr - o.wl) / (2 * params.b)
    mj.reset(0.0, 0.0, 0.0, castor_angle=math.atan2(w0 * params.castor_x, v0))
    n = int(round(duration / dt))
    dist = dev = hdev = 0.0
    px, py = an.obs.x, an.obs.y
    non_finite_at = None
    with mj.stepping():  # MuJoCo's warnings kept for its health check
        for k in range(n):
            tr, tl = torque(k * dt)
            mj.step(tr, tl, 0.0, 0.0)
            an.step(tr, tl, 0.0, 0.0)
            a, b = mj.obs, an.obs
            d, h = math.hypot(a.x - b.x, a.y - b.y), abs(a.phi - b.phi)
            if not (math.isfinite(d) and math.isfinite(h)):
                # max() would drop a NaN and report the deviation before it as the result
                non_finite_at = (k + 1) * dt
                break
            dev = max(dev, d)
            hdev = max(hdev, h)
            dist += math.hypot(b.x - px, b.y - py)
            px, py = b.x, b.y
    states = {}
    for plant in plants:
        o, p = plant.obs, params
        states[plant.name] = {"x": o.x, "y": o.y, "phi": o.phi,
                              "v": p.r * (o.wr + o.wl) / 2, "w": p.r * (o.wr - o.wl) / (2 * p.b)}
        if plant.health():
            states[plant.name]["health"] = plant.health()
    return Agreement(profile, duration, states, dist, dev, abs(an.obs.phi), hdev, tol,
                     JUDGED_ON.get(profile, "position"), non_finite_at)
