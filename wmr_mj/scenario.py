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
import tomllib
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import tomli_w

from wmr_mj.checks import choice as _choice
from wmr_mj.checks import fmt as _fmt  # noqa: F401  (kept for callers of the old name)
from wmr_mj.checks import number as _number
from wmr_mj.checks import zero_or_at_least as _zero_or_at_least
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
)
from wmr_mj.outputs.video_options import VIDEO_DEFAULTS, check_video
from wmr_mj.registry import CONTROLLERS, DISTURBANCES, Entry, Registry
from wmr_mj.sensors import SENSOR_DEFAULTS

PLANTS = ("mujoco", "analytic")
# The names the defaults pick (the paper's set-up).
DEFAULT_NAMES = {"trajectory": "circle", "controller": "pd-afc", "disturbance": "paper"}


def _trajectory_defaults(name: str) -> dict[str, Any]:
    from wmr_mj.trajectories.registry import trajectory_defaults

    return trajectory_defaults(name)


def defaults() -> dict[str, Any]:
    """The default scenario: each named table starts from its entry's defaults
    (wmr_mj/registry.py)."""
    traj, ctrl, dist = (DEFAULT_NAMES[k] for k in ("trajectory", "controller", "disturbance"))
    return {
        "plant": "mujoco",
        "duration": 360.0,
        "dt": 0.001,
        "seed": 0,
        "trajectory": {"name": traj, **_trajectory_defaults(traj)},
        "controller": {"name": ctrl, **CONTROLLERS.get(ctrl).defaults()},
        "disturbance": {"name": dist, **DISTURBANCES.get(dist).defaults()},
        "sensors": dict(SENSOR_DEFAULTS),
        "robot": {"preset": "paper"},
        "divergence": {"max_error": 1e9},
        # auto: the roundabout's roads for the roundabout and planned trajectories, nothing
        # otherwise; or a built-in map (roundabout, factory), or name = "map" with its shapes
        "environment": {"name": "auto"},
        # Rate of the rows written to timeseries.npz, Hz (0: every control step, float64; a
        # decimated file is float32 but for t, ref and p: runner.written_timeseries). Metrics,
        # the video and run.rrd are made from the full-rate log whatever this is.
        "output": {"timeseries_hz": 25.0},
        # video.mp4, when asked for (`run --video`): camera chase | top | overview, frame size
        # in pixels, frames per second of the clip (wmr_mj/outputs/video_options.py)
        "video": dict(VIDEO_DEFAULTS),
    }


# Tables whose keys are checked by the module that owns them, not against DEFAULTS, and the
# tables within them: a key they do not have yet is taken as it is (a key they have is merged,
# a nested table too).
_OPEN_TABLES = {"trajectory", "robot", "controller", "disturbance", "controller.inertia",
                "environment", "sensors.laser"}
# Tables named by a registry entry: a table that names another entry starts from that entry's
# defaults (trajectories always; controllers and disturbances where the new entry's defaults
# differ from the old one's, so that pd, afc and pd-afc share their gains, and none, paper and
# feasible their sinusoid).
_NAMED = {"controller": CONTROLLERS, "disturbance": DISTURBANCES}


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
    """Deep-merge `over` into a copy of `base`, refusing keys `base` does not know (except in
    an open table). Within a table, the key that picks its entry (`name`, or `kind` for the IN
    estimator) is applied before the others, whatever their order."""
    out = copy.deepcopy(base)
    table = prefix.rstrip(".")
    is_open = any(table == t or table.startswith(f"{t}.") for t in _OPEN_TABLES)
    for key, value in over.items():
        dotted = f"{prefix}{key}"
        if key not in out:
            if is_open:
                out[key] = copy.deepcopy(value)
                continue
            near = difflib.get_close_matches(key, list(out), n=1)
            hint = f" (did you mean {near[0]!r}?)" if near else ""
            raise InputError(dotted, value, f"a key among {sorted(out)}{hint}")
        if isinstance(out[key], dict):
            if not isinstance(value, dict):
                raise InputError(dotted, value, "a table")
            out[key] = _switched(dotted, out[key], value)
            out[key] = merge(out[key], value, f"{dotted}.")
        else:
            out[key] = copy.deepcopy(value)
    return out


def _switched(dotted: str, current: dict[str, Any], value: dict[str, Any]) -> dict[str, Any]:
    """The table `current` as `value` is about to be merged into it: restarted from the defaults
    of the entry `value` names, where it names another one (see _NAMED)."""
    if dotted == "controller.inertia":
        kind = value.get("kind")
        if isinstance(kind, str) and kind != current.get("kind"):
            from wmr_mj.controllers.inertia import switch_kind

            return switch_kind(current, kind)
        return current
    name = value.get("name")
    if not isinstance(name, str) or name == current.get("name"):
        return current
    if dotted == "trajectory":
        # A different trajectory starts from its own defaults, not the circle's.
        known = name.lower().endswith(".csv") or name in _trajectory_names()
        return {"name": name, **(_trajectory_defaults(name) if known else {})}
    registry = _NAMED.get(dotted)
    if registry is None:
        return current
    new = registry.get(name).defaults()
    old_name = current.get("name")
    if isinstance(old_name, str) and old_name in registry and \
            registry.get(old_name).defaults() == new:
        return current
    return {"name": name, **new}


def _trajectory_names() -> tuple[str, ...]:
    from wmr_mj.registry import TRAJECTORIES

    return TRAJECTORIES.names()


def nested(dotted: dict[str, Any]) -> dict[str, Any]:
    """Dotted keys ({'trajectory.period': 100}) as one nested table, whatever their order; a
    key whose value is a table and a dotted key under it combine. None values are left out
    (a flag not given)."""
    out: dict[str, Any] = {}
    # Shallow keys first: a whole table given as one value must not replace keys set below it.
    for key in sorted(dotted, key=lambda k: k.count(".")):
        value = dotted[key]
        if value is None:
            continue
        parts = key.split(".")
        node = out
        for i, part in enumerate(parts[:-1]):
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise InputError(".".join(parts[:i + 1]), child,
                                 f"a table (a key under it is given: {key})")
            node = child
        last = parts[-1]
        if isinstance(value, dict):
            value = nested(value)
            if isinstance(node.get(last), dict):
                value = _combine(value, node[last])
        node[last] = value
    return out


def _combine(shallow: dict[str, Any], deep: dict[str, Any]) -> dict[str, Any]:
    out = dict(shallow)
    for k, v in deep.items():
        out[k] = _combine(out[k], v) if isinstance(out.get(k), dict) and isinstance(v, dict) \
            else v
    return out


def set_dotted(table: dict[str, Any], dotted: str, value: Any) -> dict[str, Any]:
    """Return a copy of `table` with `dotted` (e.g. 'disturbance.amplitude') set to value."""
    return merge(table, nested({dotted: value}))


def resolve(config: str | Path | Mapping[str, Any] | None = None,
            overrides: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """Defaults < config < overrides, validated.

    `config`: a TOML file, or a table shaped like one (nested dicts; dotted keys such as
    'controller.name' are taken apart). `overrides`: dotted keys (command-line flags, sweep
    values; None means not given). Each layer is merged at once, so the order of its keys does
    not matter: `trajectory.period` given before `trajectory.name` applies to the named path.
    A layer that names another trajectory (or a controller or disturbance with other options)
    starts that table from its defaults: what a lower layer set there is dropped.
    """
    sc = defaults()
    if isinstance(config, Mapping):
        sc = merge(sc, nested(dict(config)))
    elif config is not None:
        sc = merge(sc, load_toml(config))
    if overrides:
        sc = merge(sc, nested(dict(overrides)))
    return validate(sc)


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
    controller = _check_named(sc, "controller", CONTROLLERS)
    disturbance = _check_named(sc, "disturbance", DISTURBANCES)
    if disturbance.check is not None:
        disturbance.check(sc)
    from wmr_mj.laser import laser_spec, resolved_table

    sc["sensors"]["laser"] = resolved_table(laser_spec(sc["sensors"], float(dt)))
    for k in SENSOR_DEFAULTS:
        if k == "laser":
            continue
        if "std" in k:
            _number(sc, f"sensors.{k}", 0.0, lo_open=False)
        else:
            _number(sc, f"sensors.{k}")
    _number(sc, "divergence.max_error", 0.0, hi=MAX_DIVERGENCE_ERROR)
    from wmr_mj.environment.maps import BUILTIN_MAPS

    _choice(sc["environment"].get("name"), "environment.name",
            ("auto", "none", *BUILTIN_MAPS, "map"))
    extra = sorted(k for k in sc["environment"] if k != "name")
    if extra and sc["environment"]["name"] != "map":
        raise InputError(f"environment.{extra[0]}", sc["environment"][extra[0]],
                         'keys beside name only with name = "map" (a map of its own)')
    _number(sc, "output.timeseries_hz", 0.0, lo_open=False,
            note=" (Hz of the rows written to timeseries.npz; 0 = every control step)")
    check_video(sc["video"])
    traj = sc["trajectory"]
    if not isinstance(traj.get("name"), str):
        raise InputError("trajectory.name", traj.get("name"), "a built-in name or a .csv path")
    from wmr_mj.trajectories.registry import timing_of

    timing = timing_of(traj)  # period and speed: numbers >= 0, not both set (built later)
    if timing is not None:
        # a tiny period (or a huge speed, bounded below) divides into infinities
        _zero_or_at_least(timing.period, "trajectory.period", MIN_DT, " s")
        _zero_or_at_least(timing.speed, "trajectory.speed", MIN_POSITIVE, " m/s")
    robot_params(sc["robot"])  # its own bounds, with the robot's own wording
    _check_magnitudes({k: v for k, v in sc.items() if k != "robot"}, "")
    # Last: the controller's own check may build what its table describes (the cascade's IN
    # table), which its numbers must be sound for.
    if controller.check is not None:
        controller.check(sc)
    return sc


def _check_named(sc: dict[str, Any], key: str, registry: Registry) -> Entry:
    """The table `key` names a registered entry and sets only its options (all the required
    ones). Returns the entry (whose own check runs last)."""
    table = sc[key]
    if not isinstance(table, dict):
        raise InputError(key, table, "a table")
    entry = registry.get(table.get("name"), f"{key}.name")
    if not entry.open:
        allowed = ["name", *entry.options]
        for k, v in table.items():
            if k not in allowed:
                near = difflib.get_close_matches(k, allowed, n=1)
                hint = f" (did you mean {near[0]!r}?)" if near else ""
                raise InputError(f"{key}.{k}", v, f"a key of {registry.kind} {entry.name!r}, "
                                 f"among {sorted(allowed)}{hint}")
    for k in entry.required:
        if k not in table:
            raise InputError(f"{key}.{k}", None, f"a value (required by {entry.name})")
    return entry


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
    # (A registered controller's table may hold other things under these keys, or none.)
    inertia = c.get("inertia")
    kind = inertia.get("kind") if isinstance(inertia, dict) else None
    extras = [str(v) for v, default in ((c.get("afc_loop"), "sampled"), (kind, "fuzzy"),
                                        (c.get("afc_predict"), "none"), (d.get("mode"), "both"))
              if isinstance(v, str) and v != default]
    return "-".join([name, *extras])
