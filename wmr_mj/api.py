"""The Python interface: run a scenario and get its arrays, on one plant or on both, read a run
folder back (docs/api.md).

    import wmr_mj
    run = wmr_mj.simulate({"plant": "analytic", "duration": 20.0})
    run.status, run.metrics["rms_pos"], run.timeseries["p"]
    both = wmr_mj.compare({"duration": 20.0}, out="cmp")   # {"mujoco": Run, "analytic": Run}

Importing this module (and `wmr_mj`) imports neither MuJoCo nor numpy: they are imported by the
first call that needs them.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from wmr_mj.errors import InputError

if TYPE_CHECKING:
    import numpy as np

# The arrays of Run.timeseries, in the order timeseries.npz holds them (docs/api.md describes
# each: shape, units, frame, instant).
TIMESERIES_KEYS: tuple[str, ...] = ("t", "ref", "p", "pose", "wheel_speed", "torque",
                                    "disturbance", "estimate", "inertia")


@dataclass
class Run:
    """One run: what `wmr-mj run` writes into its folder, as Python objects.

    status: "ok", "diverged" or "interrupted".
    diverged_at: the time (s) at which the run was found diverged, else None.
    reason: why it diverged (or was interrupted), else None.
    metrics: metrics.json's `metrics` (the contract's keys and more; NaN as None).
    timeseries: numpy arrays, one row per control step in float64 for a run just simulated;
        for a run loaded from its folder, what timeseries.npz holds: its rows (about
        `output.timeseries_hz`, 25 Hz by default), float32 but `t`, `ref` and `p` when
        decimated, float64 at the full rate. `dt` is their spacing, `rate_hz` their rate.
        Keys: TIMESERIES_KEYS (docs/api.md). Rows after a divergence are NaN.
    scenario: the resolved scenario (as scenario.toml holds it).
    dt: seconds between two rows of `timeseries`.
    document: the whole of metrics.json (also `reference`, `timing`, `provenance`).
    path: the folder the run was written to or read from, else None.
    """

    status: str
    diverged_at: float | None
    reason: str | None
    metrics: dict[str, Any]
    timeseries: dict[str, np.ndarray]
    scenario: dict[str, Any]
    dt: float
    document: dict[str, Any] = field(default_factory=dict, repr=False)
    path: Path | None = None

    @property
    def rate_hz(self) -> float:
        """Rows of `timeseries` per second (1 / dt): the control rate after `simulate`, the
        file's rate after `load`."""
        return 1.0 / self.dt if self.dt > 0 else float("nan")

    @property
    def full_rate(self) -> bool:
        """Whether `timeseries` holds every control step (the scenario's `dt` apart)."""
        return math.isclose(self.dt, float(self.scenario.get("dt", 0.0)), rel_tol=1e-9)

    def save(self, dir: str | Path, *, rerun: bool = True,
             figures: Sequence[str] = ("png",)) -> Path:
        """Write the run into folder `dir` as `wmr-mj run` does (metrics.json, scenario.toml,
        timeseries.npz at the scenario's `output.timeseries_hz`, figure.png in each of
        `figures` ("png", "svg", "pdf"; () for none), and run.rrd unless `rerun` is False; no
        video). Returns the folder; `load(dir)` reads it back."""
        from wmr_mj.outputs.files import check_out_dir
        from wmr_mj.outputs.folder import RUN_FILES
        from wmr_mj.runner import Outcome, save_run

        out = Path(dir)
        check_out_dir(out, field="dir", files=RUN_FILES)
        doc = json.loads(json.dumps(self.document))
        for key in ("files", "checksum", "timeseries"):  # the new files' own, written anew
            doc.pop(key, None)
        doc.update({"status": self.status, "diverged_at": self.diverged_at,
                    "reason": self.reason, "scenario": self.scenario, "metrics": self.metrics})
        ts = self.timeseries if self.timeseries else None
        save_run(out, Outcome(doc, ts, None), rerun=rerun, row_dt=self.dt,
                 figures=_formats(figures))
        self.path = out
        return out


def simulate(scenario: Mapping[str, Any] | str | Path | None = None, *,
             controller: Any = None, out: str | Path | None = None,
             progress: bool = False, figures: Sequence[str] = ("png",)) -> Run:
    """Run one scenario and return it with its full-rate arrays.

    scenario: a table shaped like a scenario TOML file ({"plant": "analytic", "controller":
        {"name": "pd"}}; dotted keys such as "controller.name" work too), merged over the
        defaults whatever the order of its keys; or the path of a TOML file; None: the
        defaults (the paper's set-up, 360 s on MuJoCo).
    controller: an object with `reset()` and `step(obs, ref) -> (tau_r, tau_l)`
        (controllers/base.py) that replaces the scenario's `[controller]`: the run's scenario
        then records `{"name": <its name attribute or class name>, "object": <its class>}`.
    out: a folder to write the files `wmr-mj run` writes (with run.rrd; no video).
    progress: a progress bar on stderr.
    figures: the formats of the figure written into `out` ("png", "svg", "pdf"; () for none).

    Bad input raises wmr_mj.errors.InputError, whose message names the key, the value and what
    is allowed. A run that diverges is returned like any other (`status`, `reason`).
    To run a scenario on both plants, see `compare`.
    """
    from wmr_mj.runner import execute

    sc = _scenario(scenario, controller)
    formats = _formats(figures)
    _check_out(out)
    outcome = execute(sc, out, rerun=True, progress=progress, controller=controller,
                      keep=True, figures=formats)
    return _run(outcome.result, outcome.timeseries or {}, float(sc["dt"]),
                Path(out) if out is not None else None)


def compare(scenario: Mapping[str, Any] | str | Path | None = None, *,
            controller: Any = None, out: str | Path | None = None,
            progress: bool = False, figures: Sequence[str] = ("png",)) -> dict[str, Run]:
    """Run one scenario on both plants, as `wmr-mj run --plant both` does; return
    {"mujoco": Run, "analytic": Run}, each with its full-rate arrays.

    The arguments are simulate's; the scenario's own `plant` is set aside. With `out`, the
    folder gets out/mujoco/ and out/analytic/ (each a run folder), out/compare.png (in each of
    `figures`), out/run.rrd holding both plants (entity paths name the plant; the default
    blueprint overlays them) and out/compare.json (what each run came to, the distance between
    the plants' paths of P, the files with their sha256). A run that is interrupted stops the
    comparison: the plants run so far are returned, and no compare file is written.
    """
    from wmr_mj.both_plants import run_both
    from wmr_mj.runner import execute
    from wmr_mj.scenario import PLANTS

    sc = _scenario(scenario, controller)
    formats = _formats(figures)
    _check_out(out)
    if out is not None:
        outcomes = run_both(sc, out, rerun=True, progress=progress, figures=formats,
                            controller=controller, keep=True)
    else:
        outcomes = {}
        for plant in PLANTS:
            outcomes[plant] = execute({**sc, "plant": plant}, None, progress=progress,
                                      controller=controller, keep=True)
            if outcomes[plant].result["status"] == "interrupted":
                break
    return {plant: _run(o.result, o.timeseries or {}, float(sc["dt"]),
                        Path(out) / plant if out is not None else None)
            for plant, o in outcomes.items()}


def _scenario(scenario: Mapping[str, Any] | str | Path | None, controller: Any
              ) -> dict[str, Any]:
    from wmr_mj.scenario import resolve

    sc = resolve(scenario)
    if controller is not None:
        if not callable(getattr(controller, "step", None)) or \
                not callable(getattr(controller, "reset", None)):
            raise InputError("controller", type(controller).__name__,
                             "an object with reset() and step(obs, ref) -> (tau_r, tau_l)")
        sc["controller"] = controller_table(controller)
    return sc


def _check_out(out: str | Path | None) -> None:
    if out is not None:
        from wmr_mj.outputs.files import check_out_dir
        from wmr_mj.outputs.folder import RUN_FILES

        check_out_dir(Path(out), field="out", files=RUN_FILES)


def _formats(figures: Sequence[str]) -> tuple[str, ...]:
    from wmr_mj.outputs.figure_style import parse_formats

    if isinstance(figures, str):
        return parse_formats(figures, "figures")
    return parse_formats(",".join(figures), "figures") if figures else ()


def controller_table(controller: Any) -> dict[str, Any]:
    """What a scenario records of a controller given as an object: its name (its `name`
    attribute, else its class name) and its class. Such a scenario does not resolve again:
    the object is not in it."""
    cls = type(controller)
    name = getattr(controller, "name", None)
    return {"name": str(name) if name else cls.__name__,
            "object": f"{cls.__module__}.{cls.__qualname__}"}


def load(dir: str | Path) -> Run:
    """The run written in folder `dir` (by `wmr-mj run`, `paper`, `sweep`, `simulate(out=...)`
    or `Run.save`). Its timeseries are the file's rows, at the file's rate and precision
    (`Run.rate_hz`, `Run.full_rate`; about `output.timeseries_hz`, 25 Hz by default, mostly
    float32), not the control step's."""
    import numpy as np

    path = Path(dir)
    try:
        doc = json.loads((path / "metrics.json").read_text())
    except FileNotFoundError:
        raise InputError("dir", str(path), "a run folder with its metrics.json (a run that "
                         "finished writing)") from None
    except (OSError, ValueError) as e:
        raise InputError("dir", str(path), f"a run folder whose metrics.json reads as JSON "
                         f"({type(e).__name__}: {e})") from None
    ts: dict[str, np.ndarray] = {}
    dt = float(doc.get("scenario", {}).get("dt", 0.0))
    npz = path / "timeseries.npz"
    if npz.exists():
        try:
            with np.load(npz, allow_pickle=False) as z:
                ts = {k: z[k] for k in z.files if k not in ("dt", "stride")}
                if "dt" in z.files:
                    dt = float(z["dt"])
                elif len(ts.get("t", ())) > 1:
                    dt = float(ts["t"][1] - ts["t"][0])
        except Exception as e:  # a truncated or foreign file
            raise InputError("dir", str(path), f"a run folder whose timeseries.npz reads "
                             f"({type(e).__name__}: {e})") from None
    return _run(doc, ts, dt, path)


def _run(doc: dict[str, Any], ts: dict[str, np.ndarray], dt: float, path: Path | None) -> Run:
    from wmr_mj.outputs.files import json_safe

    doc = json.loads(json.dumps(json_safe(doc)))  # as metrics.json holds it: NaN -> None
    return Run(status=doc["status"], diverged_at=doc.get("diverged_at"),
               reason=doc.get("reason"), metrics=doc.get("metrics", {}),
               timeseries=ts, scenario=doc["scenario"], dt=dt, document=doc, path=path)
