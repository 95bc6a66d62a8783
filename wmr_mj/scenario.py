"""The scenario: everything a run needs, as one nested table of plain data.

Precedence (lowest to highest): DEFAULTS below < the TOML file (`--config`) < command-line flags
(and sweep values), each given as a dotted key such as `disturbance.amplitude`. The resolved
scenario is written back as scenario.toml, so that `run --config DIR/scenario.toml` repeats it.

The defaults reproduce the paper: circle (one lap in 360 s, the paper's speed, whatever the
duration), pd-afc, the paper disturbance, the mujoco plant, 360 s at 1 ms.
"""

from __future__ import annotations

import copy
import difflib
import math
import tomllib
from pathlib import Path
from typing import Any

import tomli_w

from wmr_mj.disturbances import DISTURBANCE_DEFAULTS
from wmr_mj.disturbances import MODES as DISTURBANCE_MODES
from wmr_mj.disturbances import NAMES as DISTURBANCE_NAMES
from wmr_mj.errors import (
    MAX_DIVERGENCE_ERROR,
    MAX_MAGNITUDE,
    MAX_SEED,
    MAX_STEPS,
    MIN_DT,
    MIN_POSITIVE,
    InputError,
    check_magnitude,
    is_number,
    within,
)
from wmr_mj.sensors import SENSOR_DEFAULTS

PLANTS = ("mujoco", "analytic")
CONTROLLER_NAMES = ("pd", "afc", "pd-afc")


def _controller_defaults() -> dict[str, Any]:
    from wmr_mj.controllers.inertia import INERTIA_DEFAULTS

    return {
        "name": "pd-afc",
        "form": "velocity",
        "kp": [0.98, 0.98, 0.98],
        "kd": [0.005, 0.005, 0.005],
        "feedforward": True,
        "accel_filter_hz": 0.0,
        # How the AFC inner loop is closed (controllers/tracking.py): "sampled" or "algebraic";
        # "linear" extrapolates the sampled loop's estimate one step.
        "afc_loop": "sampled",
        "afc_predict": "none",
        "inertia": copy.deepcopy(INERTIA_DEFAULTS),
    }


def _trajectory_defaults() -> dict[str, dict[str, Any]]:
    import wmr_mj.environment.registry  # noqa: F401  (registers the roundabout trajectory)
    from wmr_mj.trajectories.registry import TRAJECTORY_DEFAULTS

    return TRAJECTORY_DEFAULTS


def defaults() -> dict[str, Any]:
    TRAJECTORY_DEFAULTS = _trajectory_defaults()

    return {
        "plant": "mujoco",
        "duration": 360.0,
        "dt": 0.001,
        "seed": 0,
        "trajectory": {"name": "circle", **copy.deepcopy(TRAJECTORY_DEFAULTS["circle"])},
        "controller": _controller_defaults(),
        "disturbance": dict(DISTURBANCE_DEFAULTS),
        "sensors": dict(SENSOR_DEFAULTS),
        "robot": {"preset": "paper"},
        "divergence": {"max_error": 1e9},
        # auto: the roundabout's roads for the roundabout trajectory, nothing otherwise
        "environment": {"name": "auto"},
        # Rate of the rows written to timeseries.npz, Hz (0: every control step). Metrics, the
        # video and run.rrd are made from the full-rate log whatever this is.
        "output": {"timeseries_hz": 100.0},
    }


# Tables whose keys are checked by the module that owns them, not against DEFAULTS.
_OPEN_TABLES = {"trajectory", "robot", "controller.inertia"}


def load_toml(path: str | Path) -> dict[str, Any]:
    path = Path(path)
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise InputError("--config", str(path), "an existing TOML file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError("--config", str(path), f"a readable UTF-8 TOML file ({e})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise InputError("--config", str(path), f"valid TOML ({e})") from None


def merge(base: dict[str, Any], over: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """Deep-merge `over` into a copy of `base`, refusing keys `base` does not know."""
    out = copy.deepcopy(base)
    for key, value in over.items():
        dotted = f"{prefix}{key}"
        if prefix.rstrip(".") in _OPEN_TABLES:
            out[key] = copy.deepcopy(value)
            continue
        if key not in out:
            near = difflib.get_close_matches(key, list(out), n=1)
            hint = f" (did you mean {near[0]!r}?)" if near else ""
            raise InputError(dotted, value, f"a key among {sorted(out)}{hint}")
        if isinstance(out[key], dict):
            if not isinstance(value, dict):
                raise InputError(dotted, value, "a table")
            if (key == "trajectory" and isinstance(value.get("name"), str)
                    and value["name"] != out[key].get("name")):
                # A different trajectory starts from its own defaults, not the circle's.
                out[key] = {"name": value["name"],
                            **copy.deepcopy(_trajectory_defaults().get(value["name"], {}))}
            if (dotted == "controller.inertia" and isinstance(value.get("kind"), str)
                    and value["kind"] != out[key].get("kind")):
                from wmr_mj.controllers.inertia import switch_kind

                out[key] = switch_kind(out[key], value["kind"])
            out[key] = merge(out[key], value, f"{dotted}.")
        else:
            out[key] = copy.deepcopy(value)
    return out


def set_dotted(table: dict[str, Any], dotted: str, value: Any) -> dict[str, Any]:
    """Return a copy of `table` with `dotted` (e.g. 'disturbance.amplitude') set to value."""
    over: dict[str, Any] = {}
    node = over
    parts = dotted.split(".")
    for part in parts[:-1]:
        node = node.setdefault(part, {})
    node[parts[-1]] = value
    return merge(table, over)


def resolve(config: str | Path | None = None, overrides: dict[str, Any] | None = None
            ) -> dict[str, Any]:
    """Defaults < TOML < overrides (dotted keys), validated."""
    sc = defaults()
    if config is not None:
        sc = merge(sc, load_toml(config))
    for key, value in (overrides or {}).items():
        if value is not None:
            sc = set_dotted(sc, key, value)
    return validate(sc)


def _fmt(x: float) -> str:
    return str(x) if isinstance(x, int) else f"{x:g}"


def _number(sc: dict[str, Any], key: str, lo: float | None = None, lo_open: bool = True,
            integer: bool = False, note: str = "", hi: float = MAX_MAGNITUDE) -> None:
    node: Any = sc
    for part in key.split("."):
        node = node[part]
    ok = within(node, hi)
    if ok and integer:
        ok = isinstance(node, int) or float(node).is_integer()
    if ok and lo is not None:
        ok = node > lo if lo_open else node >= lo
    if not ok:
        kind = "an integer" if integer else "a finite number"
        if lo is None:
            bound = f" within ±{_fmt(hi)}"
        else:
            bound = f" {'>' if lo_open else '>='} {_fmt(lo)} and <= {_fmt(hi)}"
        raise InputError(key, node, f"{kind}{bound}{note}")


def _choice(value: Any, key: str, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise InputError(key, value, f"one of {list(allowed)}")


def _zero_or_at_least(value: Any, key: str, lo: float, unit: str) -> None:
    """A small positive value that divides (a time, a rate) is refused: 0 or at least lo."""
    if 0 < value < lo:
        raise InputError(key, value, f"0, or a number >= {lo:g} and <= {MAX_MAGNITUDE:g}{unit}")


# Numbers bounded otherwise than by MAX_MAGNITUDE (every other number of a scenario is within it),
# and numbers bounded more tightly by the module that owns them (with its own wording).
_WIDER = {"seed": MAX_SEED, "divergence.max_error": MAX_DIVERGENCE_ERROR}
_OWNED = {"controller.inertia.table_points", "controller.inertia.universe_points"}


def _check_magnitudes(node: Any, key: str) -> None:
    """Every number under `node` finite and within ±MAX_MAGNITUDE (or its _WIDER bound)."""
    if isinstance(node, dict):
        for k, v in node.items():
            _check_magnitudes(v, f"{key}.{k}" if key else str(k))
    elif isinstance(node, list):
        for v in node:
            _check_magnitudes(v, key)
    elif is_number(node) and key not in _OWNED:
        check_magnitude(key, node, _WIDER.get(key, MAX_MAGNITUDE))


def validate(sc: dict[str, Any]) -> dict[str, Any]:
    """Check every field; build the parts that check themselves (robot, trajectory, IN).

    The bounds are wmr_mj.errors' (README, "Bounds").
    """
    from wmr_mj.controllers.inertia import make_inertia
    from wmr_mj.params import robot_params

    _choice(sc["plant"], "plant", PLANTS)
    _number(sc, "duration", 0.0, note=" (s)")
    _number(sc, "dt", MIN_DT, lo_open=False, note=" (s)")
    _number(sc, "seed", 0, lo_open=False, integer=True, hi=MAX_SEED)
    sc["seed"] = int(sc["seed"])
    duration, dt = sc["duration"], sc["dt"]
    if dt > duration:
        raise InputError("dt", dt, f"<= duration ({duration:g} s)")
    steps = duration / dt
    if steps > MAX_STEPS:
        raise InputError("duration", duration, f"at most {MAX_STEPS:g} steps of dt={dt:g} s")
    if abs(steps - round(steps)) > 1e-9 * steps:
        # a rounded step count would run another duration than the one recorded
        raise InputError("dt", dt, f"a divisor of duration ({duration:g} s / {dt:g} s = "
                         f"{steps:.6g} steps, not a whole number)")
    c = sc["controller"]
    _choice(c["name"], "controller.name", CONTROLLER_NAMES)
    _choice(c["form"], "controller.form", ("velocity", "position"))
    for g in ("kp", "kd"):
        v = c[g]
        if is_number(v):
            c[g] = v = [float(v)] * 3
        if not (isinstance(v, list) and len(v) == 3 and all(within(x) for x in v)):
            raise InputError(f"controller.{g}", v,
                             f"a number or 3 numbers [x, y, phi] within ±{MAX_MAGNITUDE:g}")
    if not isinstance(c["feedforward"], bool):
        raise InputError("controller.feedforward", c["feedforward"], "true or false")
    _number(sc, "controller.accel_filter_hz", 0.0, lo_open=False)
    _zero_or_at_least(c["accel_filter_hz"], "controller.accel_filter_hz", MIN_POSITIVE,
                      " Hz (0 = off)")
    _check_afc_loop(sc)
    dist = sc["disturbance"]
    _choice(dist["name"], "disturbance.name", DISTURBANCE_NAMES)
    _choice(dist["mode"], "disturbance.mode", DISTURBANCE_MODES)
    for k in ("amplitude", "phase"):
        _number(sc, f"disturbance.{k}")
    # Faster than the Nyquist rate the sampled disturbance is another, slower one.
    _number(sc, "disturbance.frequency", hi=math.pi / dt, note=" (rad/s: the Nyquist rate pi/dt)")
    _number(sc, "disturbance.fraction", 0.0, lo_open=False,
            note=" (of the wheels' friction-torque bound, for the feasible disturbance)")
    for k in SENSOR_DEFAULTS:
        if "std" in k:
            _number(sc, f"sensors.{k}", 0.0, lo_open=False)
        else:
            _number(sc, f"sensors.{k}")
    _number(sc, "divergence.max_error", 0.0, hi=MAX_DIVERGENCE_ERROR)
    _choice(sc["environment"]["name"], "environment.name", ("auto", "none", "roundabout"))
    _number(sc, "output.timeseries_hz", 0.0, lo_open=False,
            note=" (Hz of the rows written to timeseries.npz; 0 = every control step)")
    traj = sc["trajectory"]
    if not isinstance(traj.get("name"), str):
        raise InputError("trajectory.name", traj.get("name"), "a built-in name or a .csv path")
    from wmr_mj.trajectories.registry import timing_of

    timing = timing_of(traj)  # period and speed: numbers >= 0, not both set (built later)
    if timing is not None:
        # a tiny period (or a huge speed, bounded below) divides into infinities
        _zero_or_at_least(timing.period, "trajectory.period", MIN_DT, " s")
        _zero_or_at_least(timing.speed, "trajectory.speed", MIN_POSITIVE, " m/s")
    robot = robot_params(sc["robot"])  # its own bounds, with the robot's own wording
    _check_magnitudes({k: v for k, v in sc.items() if k != "robot"}, "")
    make_inertia(c["inertia"], params=robot)
    return sc


def _check_afc_loop(sc: dict[str, Any]) -> None:
    """The AFC loop's options, and what the algebraic loop cannot take: it reads the plant's
    acceleration response at the instant, not the sensors, so their noise and bias would not
    enter it (refused rather than silently left out)."""
    from wmr_mj.controllers.tracking import AFC_LOOPS, AFC_PREDICTS

    c = sc["controller"]
    _choice(c["afc_loop"], "controller.afc_loop", AFC_LOOPS)
    _choice(c["afc_predict"], "controller.afc_predict", AFC_PREDICTS)
    if c["afc_loop"] != "algebraic" or c["name"] == "pd":
        return
    # As TrackingController refuses them, here too: a sweep refuses before any run.
    if c["accel_filter_hz"]:
        raise InputError("controller.accel_filter_hz", c["accel_filter_hz"],
                         "0 with controller.afc_loop = 'algebraic' (a filter has no direct "
                         "feedthrough: it would break the algebraic loop)")
    if c["afc_predict"] != "none":
        raise InputError("controller.afc_predict", c["afc_predict"],
                         "'none' with controller.afc_loop = 'algebraic' (its estimate is of the "
                         "same instant: there is nothing to predict)")
    for k in SENSOR_DEFAULTS:
        v = sc["sensors"][k]
        if v != 0:
            raise InputError(f"sensors.{k}", v, "0 with controller.afc_loop = 'algebraic' (it "
                             "reads the plant's acceleration response, not the sensors)")


def to_toml(sc: dict[str, Any]) -> str:
    return tomli_w.dumps(sc)


def label(sc: dict[str, Any]) -> str:
    """A short name for folders and plots: trajectory-controller-disturbance-plant, then any
    non-default AFC loop, IN kind, prediction and disturbance mode."""
    traj = Path(sc["trajectory"]["name"]).stem
    name = f"{traj}-{sc['controller']['name']}-{sc['disturbance']['name']}-{sc['plant']}"
    # A reading other than the default is named too, so that two readings of one run never
    # share a folder: -algebraic, -model, -linear, -common, -differential.
    c, d = sc["controller"], sc["disturbance"]
    extras = [v for v, default in ((c.get("afc_loop"), "sampled"),
                                   (c.get("inertia", {}).get("kind"), "fuzzy"),
                                   (c.get("afc_predict"), "none"), (d.get("mode"), "both"))
              if v is not None and v != default]
    return "-".join([name, *extras])
