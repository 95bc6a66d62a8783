"""The units of the metrics and of the scenario keys a figure puts on an axis (SI, in the one
style of every figure: "rms_pos (m)"). A key not listed here is labelled by its name alone."""

from __future__ import annotations

METRIC_UNITS: dict[str, str | None] = {
    "rms_x": "m", "rms_y": "m", "rms_pos": "m", "max_x": "m", "max_y": "m", "max_pos": "m",
    "rms_heading": "rad", "iae_pos": "m·s", "effort_rms": "N·m", "collisions": "count",
    "min_clearance": "m", "disturbance_estimate_rms": "N·m", "net_torque_p99": "N·m",
    "net_torque_max": "N·m",
}

KEY_UNITS: dict[str, str] = {
    "duration": "s", "dt": "s", "seed": "integer",
    "trajectory.period": "s", "trajectory.speed": "m/s", "trajectory.radius": "m",
    "disturbance.amplitude": "N·m", "disturbance.frequency": "rad/s", "disturbance.phase": "rad",
    "disturbance.fraction": "fraction of μ N r",
    "divergence.max_error": "m", "output.timeseries_hz": "Hz",
    "sensors.accel_noise_std": "rad/s²", "sensors.accel_bias": "rad/s²",
    "sensors.torque_noise_std": "N·m", "sensors.torque_bias": "N·m",
    "robot.r": "m", "robot.b": "m", "robot.d": "m", "robot.m": "kg", "robot.mw": "kg",
    "robot.castor_x": "m", "robot.castor_trail": "m", "robot.castor_radius": "m",
    "robot.castor_fork_mass": "kg", "robot.castor_wheel_mass": "kg",
    "robot.castor_fork_inertia": "kg·m²", "robot.castor_damping": "N·m·s/rad",
    "robot.chassis_rear": "m", "robot.chassis_front": "m", "robot.chassis_half_width": "m",
    "robot.chassis_thickness": "m", "robot.com_height": "m", "robot.wheel_width": "m",
    "robot.friction": "coefficient",
    "controller.inertia.scale": "factor",
}


def unit_of(key: str) -> str | None:
    """The unit of a metric or a dotted scenario key, None when not known."""
    return METRIC_UNITS.get(key) or KEY_UNITS.get(key)


def axis_label(key: str) -> str:
    """'rms_pos (m)', 'disturbance.amplitude (N·m)'; the key alone when its unit is not known."""
    unit = unit_of(key)
    return f"{key} ({unit})" if unit else key
