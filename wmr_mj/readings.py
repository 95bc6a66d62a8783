"""The readings of the paper's claim that PD-AFC keeps the track errors at zero under the paper's
disturbance, which `wmr-mj paper` runs beside its matrix so that the report can judge the claim
reading by reading from runs it made itself.

The matrix's own PD-AFC runs are the project's default reading: the sampled AFC loop (the
measurement one control step old) with the fuzzy IN. Each reading here changes one thing about
that run, named by the scenario keys it sets; why each is a reading of the paper, and what it
measures, is in docs/paper-mapping.md.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from wmr_mj.scenario import resolve


@dataclass(frozen=True)
class Reading:
    name: str
    what: str                  # one line for the report
    plant: str
    overrides: dict[str, Any] = field(default_factory=dict)


# The controller and disturbance of every reading: PD-AFC under the paper's disturbance.
BASE = {"controller.name": "pd-afc", "disturbance.name": "paper"}

READINGS: tuple[Reading, ...] = (
    Reading("algebraic", "the AFC loop closed within the step (delay-free; fuzzy IN)",
            "analytic", {"controller.afc_loop": "algebraic"}),
    Reading("algebraic-mujoco", "the AFC loop closed within the step, on contact physics",
            "mujoco", {"controller.afc_loop": "algebraic"}),
    Reading("common", "the sampled loop, the disturbance on straight motion only",
            "analytic", {"disturbance.mode": "common"}),
    Reading("differential", "the sampled loop, the disturbance on turning only",
            "analytic", {"disturbance.mode": "differential"}),
    Reading("model-linear", "the sampled loop, IN = the reduced inertia matrix with a linear "
            "prediction of the estimate", "analytic",
            {"controller.inertia.kind": "model", "controller.afc_predict": "linear"}),
)
NAMES = tuple(r.name for r in READINGS)
# What the matrix's own PD-AFC run under the paper's disturbance is called among the readings.
DEFAULT_READING = "sampled"
DEFAULT_WHAT = "the sampled loop (measurement one step old), fuzzy IN: the default reading"


def _chosen(names: list[str], plants: list[str]) -> list[Reading]:
    """The named readings whose plant is among `plants` (each reading has one plant)."""
    return [r for r in READINGS if r.name in names and r.plant in plants]


def count_readings(trajectories: list[str], names: list[str], plants: list[str]) -> int:
    """How many runs readings_matrix would make, without resolving any."""
    return len(trajectories) * len(_chosen(names, plants))


def readings_matrix(duration: float, trajectories: list[str], names: list[str],
                    plants: list[str], base: str | Path | None = None
                    ) -> list[tuple[Reading, dict[str, Any]]]:
    """(reading, resolved scenario) for each trajectory and each named reading on a plant in
    `plants`, in a fixed order (trajectory-major)."""
    out = []
    for traj in trajectories:
        for r in _chosen(names, plants):
            over = {"trajectory.name": traj, **BASE, "plant": r.plant, "duration": duration,
                    **r.overrides}
            out.append((r, resolve(base, over)))
    return out

