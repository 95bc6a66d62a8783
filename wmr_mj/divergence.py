"""What a run that did not finish reports: no result figures, and why it stopped in words.

A diverged or interrupted run has no error figure: every metric that is a result is null in
metrics.json (empty in summary.csv and sweep.csv, "—" in the report); counters that are facts
about what happened (collisions) stay. A diverged run's metrics over the rows before its bad step
go under `before_divergence`, with the time span they cover, never under the main keys.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from wmr_mj.params import friction_torque_limit

# Metrics that count what happened, true of the part that ran: kept for every status.
FACT_KEYS = ("collisions",)

MAPPING = "docs/paper-mapping.md"
MAPPING_SECTION = "MuJoCo and the paper's disturbance"


def withheld(metrics: dict[str, Any]) -> dict[str, Any]:
    """`metrics` with every result figure null and the facts kept (same keys, same order)."""
    return {k: (v if k in FACT_KEYS else None) for k, v in metrics.items()}


def reported(status: str, metrics: dict[str, Any]) -> dict[str, Any]:
    """The metrics a row or table may show for a run of this status: all of them for "ok",
    otherwise `withheld` (also for a metrics.json written before figures were withheld)."""
    return dict(metrics) if status == "ok" else withheld(metrics)


def before_divergence(t: np.ndarray, metrics: dict[str, Any]) -> dict[str, Any]:
    """The `before_divergence` entry: `span_s` [first, last] time of the rows the metrics cover
    (the log's finite rows: up to the state before the bad step) and the metrics themselves."""
    good = np.flatnonzero(np.isfinite(t))
    span = [float(t[good[0]]), float(t[good[-1]])] if good.size else None
    return {"span_s": span, "metrics": metrics}


def time_text(t: float, dt: float) -> str:
    """A time to the control step: as many decimals as dt needs (3 at least)."""
    digits = 3
    while digits < 9 and abs(round(dt, digits) - dt) > 1e-3 * dt:
        digits += 1
    return f"{t:.{digits}f}"


def _num(v: float) -> str:
    return f"{v:.0f}" if abs(v) >= 100 else f"{v:#.3g}"


def plant_friction_bound(plant: Any) -> float | None:
    """What a drive wheel's friction can pass to this plant's floor, N m (mu N r with the mu and
    g of its compiled model, as model.friction_bound); None for a plant without friction (the
    ideal model)."""
    if getattr(plant, "name", None) != "mujoco":
        return None
    from wmr_mj.model import wheel_floor_friction

    m = plant.model
    return friction_torque_limit(plant.params, g=float(-m.opt.gravity[2]),
                                 mu=wheel_floor_friction(m))


def friction_note(bound: float | None, dist: np.ndarray | None, steps: int) -> str | None:
    """Why a run diverged, in words, when the disturbance it met (up to and including its bad
    step, `steps` the steps before it) exceeded `bound`, what a drive wheel's friction can pass
    to the floor; None otherwise, and for a plant without a bound."""
    if bound is None or not bound > 0 or dist is None or not len(dist):
        return None
    applied = np.abs(dist[: steps + 1])
    applied = applied[np.isfinite(applied)]
    if not applied.size:
        return None
    peak = float(applied.max())
    if not peak > bound:
        return None
    return (f"the disturbance reached {_num(peak)} N m on a wheel, {_num(peak / bound)}x the "
            f"{_num(bound)} N m that a drive wheel's friction with the floor can pass "
            f"(mu N r): more torque than the floor can take (see {MAPPING}, "
            f"\"{MAPPING_SECTION}\")")


def explained(reason: str | None, note: str | None) -> str | None:
    """The reason of a diverged run with the plain-words cause first, where there is one."""
    if note is None:
        return reason
    return f"{note}. {reason}" if reason else note
