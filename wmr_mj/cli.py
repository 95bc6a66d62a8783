"""The `wmr-mj` command (contract: docs/interface.md). Parses, validates, calls down, prints.

Exit status: 0 success; 1 the job ran but failed its own check, or an output could not be written
(one line naming the file and the OS error); 2 bad input, with one line on stderr naming what is
wrong and what is allowed.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
import time
from pathlib import Path
from typing import Any

from wmr_mj import interrupt
from wmr_mj.argtypes import (
    FULL_RATE,
    add_full_rate,
    non_negative_float,
    positive_float,
    positive_int,
)
from wmr_mj.errors import (
    MAX_JOBS,
    MAX_MAGNITUDE,
    MAX_RUNS,
    MAX_SCHEDULER_TIMEOUT,
    InputError,
    OutputError,
    PlanningError,
    within,
)
from wmr_mj.gl import prepare_environment, require_offscreen_rendering
from wmr_mj.outputs.files import check_out_dir
from wmr_mj.outputs.folder import RUN_FILES, hold, release_all

DEFAULT_OUT = Path("recordings")

# MUJOCO_GL is read by mujoco when it is first imported, so it is settled before any command
# runs: egl where there is no display, and a value mujoco would refuse set aside.
prepare_environment()


class _HelpFormatter(argparse.RawDescriptionHelpFormatter):
    """Each option's default after its help, unless the help already names it or there is none
    to name; the epilog's examples kept as written."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if ("default" in text or default in (None, False, [], argparse.SUPPRESS)
                or not action.option_strings):
            return text
        return f"{text} (default: %(default)s)"


# One example per command, shown under its --help.
EXAMPLES = {
    "run": "wmr-mj run --trajectory leaf --controller pd-afc --disturbance none --duration 20 "
           "--video --set video.camera=overview",
    "validate": "wmr-mj validate --profile spin",
    "paper": "wmr-mj paper --quick --trajectories circle --plants analytic",
    "sweep": "wmr-mj sweep --param controller.name=pd,afc,pd-afc --param "
             "disturbance.amplitude=1:1e4:log:5",
    "plan": "wmr-mj plan roundabout --entry south --exit north",
    "replay": "wmr-mj replay --web recordings/run-circle-pd-afc-paper-mujoco/run.rrd",
}


class _Parser(argparse.ArgumentParser):
    def __init__(self, *args: Any, **kwargs: Any) -> None:
        kwargs.setdefault("formatter_class", _HelpFormatter)
        super().__init__(*args, **kwargs)

    def error(self, message: str) -> None:  # one line, exit 2, no usage dump
        # Our value parsers name their flag already: "argument --dt: --dt: got ..." says it twice.
        m = re.match(r"argument (\S+): (?=\1: )", message)
        if m:
            message = message[m.end():]
        self.exit(2, f"wmr-mj: {message} (see `wmr-mj {self.prog.split()[-1]} --help`)\n"
                  if " " in self.prog else f"wmr-mj: {message} (see `wmr-mj --help`)\n")


def _seed(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--seed: got {text!r}; allowed: an integer >= 0") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"--seed: got {text!r}; allowed: an integer >= 0")
    return v


QUICK = 60.0


def _port(text: str) -> int:
    allowed = f"--port: got {text!r}; allowed: an integer from 0 (any free port) to 65535"
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(allowed) from None
    if not 0 <= v <= 65535:
        raise argparse.ArgumentTypeError(allowed)
    return v


def _point(name: str):
    def parse(text: str) -> tuple[float, float]:
        allowed = f"{name}: got {text!r}; allowed: X,Y (two numbers within ±{MAX_MAGNITUDE:g} m)"
        try:
            x, y = (float(v) for v in text.split(","))
        except ValueError:
            raise argparse.ArgumentTypeError(allowed) from None
        if not (within(x) and within(y)):
            raise argparse.ArgumentTypeError(allowed)
        return x, y

    return parse


def _parser() -> argparse.ArgumentParser:
    from wmr_mj._version import __version__

    p = _Parser(prog="wmr-mj", description=__doc__.split("\n")[0],
                epilog="Every command, flag, file and key: docs/interface.md. Examples:\n  "
                + "\n  ".join(EXAMPLES.values()))
    p.add_argument("--version", action="version", version=f"wmr-mj {__version__}")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)

    from wmr_mj.registry import CONTROLLERS, DISTURBANCES, TRAJECTORIES

    r = sub.add_parser("run", help="run one scenario")
    r.add_argument("--config", help="scenario TOML (flags override it)")
    r.add_argument("--trajectory", help=" | ".join([*TRAJECTORIES.names(), "PATH.csv"]))
    # The names registered here, in this process or by installed packages (wmr_mj/registry.py).
    r.add_argument("--controller", choices=CONTROLLERS.names())
    r.add_argument("--disturbance", choices=DISTURBANCES.names())
    r.add_argument("--plant", choices=["mujoco", "analytic", "both"],
                   help="both: the same scenario on each plant, into OUT/mujoco and "
                        "OUT/analytic, with OUT/compare.png and one OUT/run.rrd of both")
    r.add_argument("--duration", type=positive_float("--duration", MAX_MAGNITUDE), help="seconds")
    r.add_argument("--dt", type=positive_float("--dt", MAX_MAGNITUDE), help="control step, seconds")
    r.add_argument("--seed", type=_seed)
    r.add_argument("--out", help="output folder (default recordings/run-<scenario>)")
    r.add_argument("--rerun", action=argparse.BooleanOptionalAction, default=True,
                   help="write run.rrd (default on)")
    r.add_argument("--video", action="store_true", help="write video.mp4 (mujoco plant)")
    r.add_argument("--figure-format", default="png", metavar="FORMATS",
                   help="formats of figure.png (compare.png with --plant both): a subset of "
                        "png,svg,pdf, or none (default png)")
    r.add_argument("--strict", action="store_true", help="exit 1 if the run diverges")
    add_full_rate(r)
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="any dotted scenario key, e.g. disturbance.amplitude=100 (repeatable)")

    v = sub.add_parser("validate", help="open-loop agreement of the two plants")
    v.add_argument("--profile", default="straight", help="straight | arc | spin | sine | PATH.csv")
    v.add_argument("--duration", type=positive_float("--duration", MAX_MAGNITUDE))
    v.add_argument("--tol", type=positive_float("--tol", MAX_MAGNITUDE), default=0.01,
                   help="allowed deviation as a fraction of the distance (default 0.01)")
    v.add_argument("--json", action="store_true")
    v.add_argument("--config", help="scenario TOML whose [robot] table is used")

    pp = sub.add_parser("paper", help="reproduce the paper's matrix (Sec. 4) with a report")
    pp.add_argument("--duration", type=positive_float("--duration", MAX_MAGNITUDE),
                    help="seconds per run (default 360, or 60 with --quick)")
    pp.add_argument("--quick", action="store_true",
                    help=f"the same matrix and physics for {QUICK:g} s a run: part of each "
                    "path, at the path's own speed")
    add_full_rate(pp)
    pp.add_argument("--out", help="output folder (default recordings/paper[-quick])")
    pp.add_argument("--jobs", type=positive_int("--jobs", MAX_JOBS),
                    help="local worker processes (default: all cores; ignored with "
                    "--scheduler)")
    pp.add_argument("--config", help="scenario TOML applied to every run (e.g. a [robot] "
                    "table); a table that names a trajectory, controller or disturbance, or a "
                    "plant or duration, is that axis' only value")
    for flag, registry in (("--trajectories", TRAJECTORIES), ("--controllers", CONTROLLERS),
                           ("--disturbances", DISTURBANCES)):
        # The default is read when the command runs: an installed package's names are tagged
        # only once imported.
        extra = " and PATH.csv files" if flag == "--trajectories" else ""
        pp.add_argument(flag, help=f"a subset of {','.join(registry.names())}{extra} (default: "
                        f"those tagged 'paper', {','.join(_declared_paper(registry))})")
    pp.add_argument("--plants", help="a subset of mujoco,analytic (default both)")
    pp.add_argument("--figure-format", default="png", metavar="FORMATS",
                    help="formats of the figures: a subset of png,svg,pdf (default png)")
    from wmr_mj.readings import NAMES as READING_NAMES

    pp.add_argument("--readings", default=",".join(READING_NAMES),
                    help="readings of the zero-error claim run beside the matrix (PD-AFC, the "
                         f"paper's disturbance): a subset of {','.join(READING_NAMES)}, or none")

    _batch_arguments(pp)

    sw = sub.add_parser("sweep", help="a grid of scenarios over dotted keys (pool or Dask)")
    _sweep_arguments(sw)

    pl = sub.add_parser("plan", help="plan a path with the laser simulator on a map")
    pl.add_argument("what", metavar="MAP",
                    help="roundabout, factory, or FILE.toml with an [environment] map")
    pl.add_argument("--out", help="output folder (default recordings/plan-<map>)")
    pl.add_argument("--entry", help="roundabout: east | north | west | south (default south)")
    pl.add_argument("--exit", help="roundabout: east | north | west | south (default north)")
    pl.add_argument("--side", choices=["right", "left"],
                    help="roundabout: traffic side, right circulates counter-clockwise, left "
                         "clockwise (default right)")
    pl.add_argument("--lane", choices=["inner", "outer"],
                    help="roundabout: ring lane (default inner)")
    pl.add_argument("--margin", type=non_negative_float("--margin", MAX_MAGNITUDE), default=0.5,
                    help="clearance beyond the robot's half-width, m (default 0.5)")
    pl.add_argument("--start", type=_point("--start"),
                    help="X,Y in metres (default: the map's; roundabout: the entry lane)")
    pl.add_argument("--goal", type=_point("--goal"),
                    help="X,Y in metres (default: the map's; roundabout: the exit lane)")

    rp = sub.add_parser("replay", help="open a .rrd recording in the rerun viewer")
    rp.add_argument("file")
    rp.add_argument("--web", action="store_true",
                    help="serve rerun's web viewer on 127.0.0.1 and print its address (no "
                    "display needed); Ctrl-C stops it")
    rp.add_argument("--port", type=_port, default=None,
                    help="the web viewer's port with --web (0: any free port; default 9090)")
    for name, parser in sub.choices.items():
        if name in EXAMPLES:
            parser.epilog = f"example:\n  {EXAMPLES[name]}"
    return p


def _batch_arguments(p: argparse.ArgumentParser) -> None:
    """The flags `paper` and `sweep` share: where the runs go and how many may be asked for."""
    from wmr_mj.dask_cluster import DEFAULT_TIMEOUT

    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="a running Dask scheduler, e.g. tcp://10.0.0.1:8786 (docs/scale.md)")
    p.add_argument("--scheduler-timeout",
                   type=positive_float("--scheduler-timeout", MAX_SCHEDULER_TIMEOUT),
                   default=DEFAULT_TIMEOUT, metavar="SECONDS",
                   help=f"how long to wait for the scheduler to answer, and then for a first "
                        f"worker, before giving up (default {DEFAULT_TIMEOUT:g})")
    p.add_argument("--max-runs", type=positive_int("--max-runs"), default=MAX_RUNS,
                   metavar="N", help=f"refuse more runs than N, counted before anything is "
                                     f"resolved (default {MAX_RUNS})")


def _sweep_arguments(p: argparse.ArgumentParser) -> None:
    from wmr_mj.metrics import METRIC_KEYS
    from wmr_mj.studies import STUDIES
    from wmr_mj.sweep import DEFAULT_METRIC, DEFAULT_OUT

    p.add_argument("--config", help="scenario TOML applied to every run (flags override it)")
    p.add_argument("--param", action="append", default=[], metavar="KEY=V1,V2,...",
                   help="a swept dotted scenario key; values are TOML scalars or ranges "
                        "lo:hi:log:N, lo:hi:lin:N (repeatable: the grid is the full product)")
    p.add_argument("--out", help=f"output folder (default {DEFAULT_OUT}, or "
                                 f"{DEFAULT_OUT}-<study> with --study)")
    p.add_argument("--jobs", type=positive_int("--jobs", MAX_JOBS),
                   help="local worker processes (default: all cores; ignored with --scheduler)")
    p.add_argument("--repeats", type=positive_int("--repeats"), default=1,
                   help="runs per combination, seeds = base seed + 0..K-1 (default 1)")
    p.add_argument("--study", choices=sorted(STUDIES),
                   help="a built-in study (its axes; --param replaces or adds axes)")
    p.add_argument("--metric", default=None,
                   help=f"the metric of sweep.png (default {DEFAULT_METRIC}; one of "
                        f"{', '.join(METRIC_KEYS)})")
    p.add_argument("--rerun", action=argparse.BooleanOptionalAction, default=False,
                   help="write each run's run.rrd (default off: sweeps stay light)")
    add_full_rate(p)
    p.add_argument("--figure-format", default="png", metavar="FORMATS",
                   help="formats of sweep.png: a subset of png,svg,pdf (default png)")
    _batch_arguments(p)


def _declared_paper(registry: Any) -> list[str]:
    """The names tagged 'paper' whose tags are known without importing anything."""
    return [n for n in registry.names() if not registry.get(n).plugin
            and "paper" in registry.get(n).tags]


def _parse_set(items: list[str]) -> dict[str, Any]:
    from wmr_mj.sweep.grid import parse_overrides

    return parse_overrides(items, "--set")


def figure_formats(text: str, flag: str = "--figure-format") -> tuple[str, ...]:
    """--figure-format: () for none, else a subset of png,svg,pdf."""
    from wmr_mj.outputs.figure_style import parse_formats

    return () if text.strip().lower() == "none" else parse_formats(text, flag)


def _cmd_run(a: argparse.Namespace) -> int:
    from wmr_mj.runner import run_scenario
    from wmr_mj.scenario import label, resolve

    figures = figure_formats(a.figure_format)
    both = a.plant == "both"
    over = {"trajectory.name": a.trajectory, "controller.name": a.controller,
            "disturbance.name": a.disturbance, "plant": None if both else a.plant,
            "duration": a.duration, "dt": a.dt, "seed": a.seed}
    over.update(_parse_set(a.set))
    if a.full_rate:
        over.update(FULL_RATE)
    sc = resolve(a.config, over)
    name = label({**sc, "plant": "both"}) if both else label(sc)
    out = Path(a.out) if a.out else DEFAULT_OUT / f"run-{name}"
    check_out_dir(out, files=RUN_FILES)
    if a.video and sc["plant"] != "mujoco" and not both:
        raise InputError("--video", True, "only with --plant mujoco (or both)")
    if a.video:
        require_offscreen_rendering()  # before the run, not after it
    if both:
        return _run_both(a, sc, out, figures)
    res = run_scenario(sc, out, rerun=a.rerun, video=a.video, figures=figures)
    print(result_line(label(sc), res, out))
    status = res["status"]
    if status == "interrupted":
        return 130
    return 1 if (a.strict and status != "ok") else 0


def _run_both(a: argparse.Namespace, sc: dict[str, Any], out: Path,
              figures: tuple[str, ...]) -> int:
    from wmr_mj.both_plants import run_both
    from wmr_mj.scenario import label

    outcomes = run_both(sc, out, rerun=a.rerun, video=a.video, figures=figures)
    for plant, o in outcomes.items():
        print(result_line(label(o.result["scenario"]), o.result, out / plant))
    statuses = [o.result["status"] for o in outcomes.values()]
    if "interrupted" in statuses:
        return 130
    made = [f"{out / f'compare.{fmt}'}" for fmt in figures]
    if a.rerun:
        made.append(str(out / "run.rrd"))
    print(f"both plants: {', '.join(made + [str(out / 'compare.json')])}")
    return 1 if (a.strict and any(s != "ok" for s in statuses)) else 0


def result_line(name: str, res: dict[str, Any], out: Path) -> str:
    """`run`'s one line: the figures of a finished run; for any other, only its status, when
    it stopped and why (a run that did not finish has no result figures)."""
    from wmr_mj.divergence import time_text

    status = res["status"]
    if status == "ok":
        m = res["metrics"]
        return (f"{name}: ok; rms_pos={m['rms_pos']:.4g} m, max_pos={m['max_pos']:.4g} m, "
                f"effort_rms={m['effort_rms']:.4g} N m; "
                f"{_speed(res['timing'])} -> {out}")
    dt = float(res["scenario"]["dt"])
    t = res["diverged_at"] if status == "diverged" else res["timing"]["steps"] * dt
    return f"{name}: {status} at t={time_text(t, dt)} s ({res['reason']}) -> {out}"


def _speed(timing: dict[str, Any]) -> str:
    """The run's speed over its whole wall time (the loop and every file written, a video
    included), and the loop's alone where the two differ."""
    loop = timing["realtime_factor"]
    total = timing.get("total_realtime_factor")
    if total is None or f"{total:.1f}" == f"{loop:.1f}":
        return f"{loop:.1f}x real time"
    return f"{total:.1f}x real time (the loop alone {loop:.1f}x)"


def _cmd_validate(a: argparse.Namespace) -> int:
    from wmr_mj.params import robot_params
    from wmr_mj.scenario import resolve
    from wmr_mj.validate import run_validation

    params = robot_params(resolve(a.config)["robot"] if a.config else None)
    res = run_validation(params, a.profile, a.duration, a.tol)
    if a.json:
        print(json.dumps(res.to_json(), indent=2))
    elif res.non_finite_at is not None:
        # no pose, no deviation: a number that is not a result is not printed as one
        bad = [name for name, s in res.plants.items()
               if not all(math.isfinite(s[k]) for k in ("x", "y", "phi"))]
        print(f"FAILED: the pose of the {' and '.join(bad) or 'plants'} plant is not finite "
              f"from t={res.non_finite_at:.3f} s on; the plants are not compared")
    else:
        for name, s in res.plants.items():
            print(f"{name:>8}: x={s['x']:+.4f} m  y={s['y']:+.4f} m  phi={s['phi']:+.4f} rad  "
                  f"v={s['v']:+.4f} m/s  w={s['w']:+.4f} rad/s")
        if res.judged_on == "heading":
            print(f"angle turned {res.angle_turned:.4f} rad; largest heading deviation "
                  f"{res.max_heading_deviation:.4g} rad = "
                  f"{res.max_heading_deviation / res.angle_turned:.3%} (tol {res.tol:.3%})")
        else:
            print(f"distance {res.distance:.4f} m; largest deviation {res.max_deviation:.4g} m = "
                  f"{res.max_deviation / max(res.distance, 1e-12):.3%} (tol {res.tol:.3%})")
        print("ok" if res.ok else "FAILED: the plants disagree beyond the tolerance")
    return 0 if res.ok else 1


def _subset(flag: str, text: str, allowed: tuple[str, ...]) -> list[str]:
    # a repeated item is the same runs asked twice: kept once, in the order first given
    items = list(dict.fromkeys(s.strip() for s in text.split(",") if s.strip()))
    bad = [s for s in items if s not in allowed]
    if bad or not items:
        raise InputError(flag, text, f"a comma-separated subset of {','.join(allowed)}")
    return items


def _cmd_paper(a: argparse.Namespace) -> int:
    from wmr_mj import batch
    from wmr_mj import readings as rd
    from wmr_mj.engine import Stats, close_backend, default_jobs, open_backend
    from wmr_mj.environment.registry import make_environment
    from wmr_mj.outputs.figure_style import parse_formats
    from wmr_mj.outputs.report import write_report, write_summary_csv
    from wmr_mj.paper_axes import check_honoured, paper_axes
    from wmr_mj.progress import Progress
    from wmr_mj.scenario import label

    figures = parse_formats(a.figure_format)
    ax = paper_axes(a.config, {"trajectories": a.trajectories, "controllers": a.controllers,
                               "disturbances": a.disturbances, "plants": a.plants},
                    a.duration, a.quick, QUICK, batch.PLANTS)
    duration, trajectories, controllers, disturbances, plants = (
        ax.duration, ax.trajectories, ax.controllers, ax.disturbances, ax.plants)
    out = Path(a.out) if a.out else DEFAULT_OUT / ("paper-quick" if a.quick else "paper")
    check_out_dir(out, files=("summary.csv", "readings.csv", "report.md", "paper.rrd"))
    names = [] if a.readings.strip() == "none" else _subset("--readings", a.readings, rd.NAMES)
    # Readings of the claim under the paper's disturbance: run only where the matrix has it.
    names = names if "paper" in disturbances else []
    # Counted before any scenario is resolved: plugins can make the axes long.
    n = (batch.count_matrix(trajectories, controllers, disturbances, plants)
         + rd.count_readings(trajectories, names, plants))
    if n > a.max_runs:
        raise InputError("paper", f"{n} runs", f"at most {a.max_runs} runs (--max-runs N "
                         "allows more)")
    scenarios = batch.paper_matrix(duration, trajectories, controllers, disturbances, plants,
                                   base=a.config)
    check_honoured(a.config, scenarios)  # every key of the file kept, or one line
    extra = rd.readings_matrix(duration, trajectories, names, plants, base=a.config)
    if a.full_rate:
        for sc in [*scenarios, *(sc for _, sc in extra)]:
            sc["output"]["timeseries_hz"] = FULL_RATE["output.timeseries_hz"]
    every_sc = scenarios + [sc for _, sc in extra]
    jobs = min(a.jobs or default_jobs(), len(every_sc))
    backend, where = open_backend(a.scheduler, a.scheduler_timeout, jobs)
    try:
        # Once the backend is known to work, so that a refusal leaves no folder behind. One
        # paper command per folder at a time; released when the command returns.
        hold(out)
        print(f"wmr-mj paper: {len(scenarios)} runs and {len(extra)} readings of {duration:g} s "
              f"on {where} -> {out}", file=sys.stderr, flush=True)
        stats = Stats()
        progress = Progress(costs={label(sc): batch.expected_cost(sc) for sc in every_sc})
        every = batch.run_batch(every_sc, out, report=progress, backend=backend, stats=stats)
        # The report names the workers the runs had: a cluster's, not this machine's cores.
        if a.scheduler:
            jobs = len({span[1] for span in stats.spans}) or jobs  # span[1]: the worker
    finally:
        close_backend(backend)
    wall = stats.wall_s
    rows = every[:len(scenarios)]
    reading_rows = [{"reading": r.name, **row} for (r, _), row in zip(extra,
                                                                     every[len(scenarios):],
                                                                     strict=True)]
    write_summary_csv(out / "summary.csv", rows, batch.SUMMARY_COLUMNS)
    write_summary_csv(out / "readings.csv", reading_rows, batch.READINGS_COLUMNS)
    obstacles = {}
    for sc in scenarios:
        env = make_environment(sc)
        if env is not None:
            obstacles[sc["trajectory"]["name"]] = env.obstacle_dicts()
    print("wmr-mj paper: writing figures, report.md and paper.rrd", file=sys.stderr)
    write_report(out, rows, duration, {"wall_s": wall, "jobs": jobs}, obstacles,
                 readings=reading_rows, formats=figures)
    n_div = sum(r["status"] == "diverged" for r in rows)
    n_err = sum(r["status"] == "error" for r in every)
    print(f"{len(rows)} runs ({n_div} diverged, {n_err} failed) in {wall:.0f} s. Report: "
          f"{out / 'report.md'}; figures: {out / 'figures'}; replay: wmr-mj replay "
          f"{out / 'paper.rrd'}")
    # A run that failed (status "error", its reason on stderr) is a row, and the exit status 1.
    return 1 if n_err else 0


def _cmd_sweep(a: argparse.Namespace) -> int:
    from wmr_mj import sweep
    from wmr_mj.engine import close_backend, default_jobs, expected_cost, open_backend
    from wmr_mj.metrics import METRIC_KEYS
    from wmr_mj.progress import Progress
    from wmr_mj.studies import STUDIES

    study = STUDIES[a.study] if a.study else None
    metric = a.metric or (study.metric if study else sweep.DEFAULT_METRIC)
    if metric not in METRIC_KEYS:
        raise InputError("--metric", metric, f"one of {', '.join(METRIC_KEYS)}")
    from wmr_mj.outputs.figure_style import parse_formats

    formats = parse_formats(a.figure_format)
    # Counted from the text of the axes, before any range is expanded or scenario resolved.
    params = [sweep.parse_param(item, a.max_runs) for item in a.param]
    study_axes = [sweep.parse_param(x, a.max_runs) for x in study.axes] if study else []
    axes = sweep.merge_axes(study_axes, params)
    sweep.check_run_count(axes, a.repeats, a.max_runs)
    out = Path(a.out) if a.out else (
        sweep.DEFAULT_OUT.with_name(f"{sweep.DEFAULT_OUT.name}-{study.name}") if study
        else sweep.DEFAULT_OUT)
    check_out_dir(out, files=("sweep.csv", "sweep.png", "sweep.svg", "sweep.pdf", "study.md"))
    base = {**(study.base if study else {}), **(FULL_RATE if a.full_rate else {})}
    tasks = sweep.plan_grid(axes, a.config, base, a.repeats)
    n_comb = len(tasks) // a.repeats
    jobs = a.jobs or default_jobs()
    backend, where = open_backend(a.scheduler, a.scheduler_timeout, jobs)
    stats: dict[str, int] = {}
    try:
        # Once everything is known to work, so that a refusal leaves no folder behind. One sweep
        # per folder at a time; the CLI releases it when the command returns.
        hold(out)
        print(f"wmr-mj sweep: {len(tasks)} runs ({n_comb} combinations x {a.repeats} "
              f"repeat(s)) on {where} -> {out}", file=sys.stderr, flush=True)
        t0 = time.perf_counter()
        progress = Progress(costs={t.name: expected_cost(t.scenario) for t in tasks})
        client = getattr(backend, "client", None)
        rows = sweep.run_sweep(tasks, out, jobs=jobs if client is None else 1, client=client,
                               rerun=a.rerun, report=progress, stats=stats)
    finally:
        close_backend(backend)
    wall = time.perf_counter() - t0
    sweep.write_csv(out / "sweep.csv", axes, rows)
    sweep.plot_sweep(out / "sweep.png", axes, rows, metric, formats=formats)
    extra = ""
    if study is not None:
        path = study.write_report(out, axes, tasks, rows, wall, stats)
        extra = f", {path}"
    n_div = sum(r["status"] == "diverged" for r in rows)
    n_err = sum(r["status"] == "error" for r in rows)
    print(f"{len(rows)} runs ({n_div} diverged, {n_err} failed) in {wall:.0f} s: "
          f"{out / 'sweep.csv'}, {out / 'sweep.png'}{extra}")
    return 1 if n_err else 0


def _cmd_plan(a: argparse.Namespace) -> int:
    from wmr_mj.environment.maps import load_map, roundabout_map
    from wmr_mj.planning.plan_files import write_plan
    from wmr_mj.planning.planner import plan

    road_flags = {k: getattr(a, k) for k in ("entry", "exit", "side", "lane")
                  if getattr(a, k) is not None}
    if a.what == "roundabout":
        m = roundabout_map(**road_flags)
    else:
        if road_flags:
            k = next(iter(road_flags))
            raise InputError(f"--{k}", road_flags[k], "only with the roundabout map")
        m = load_map(a.what, "MAP")
    stem = m.name
    out = Path(a.out) if a.out else DEFAULT_OUT / f"plan-{stem}"
    check_out_dir(out, files=("path.csv", "plan.json", "plan.png"))
    try:
        result = plan(m, a.start, a.goal, a.margin, start_key="--start", goal_key="--goal")
    except PlanningError as e:
        if e.plan is not None:
            write_plan(e.plan, m, e.plan.grid, out, path_csv=False)
        print(f"wmr-mj: {e} (plan.png shows how far the search got: {out / 'plan.png'})",
              file=sys.stderr)
        return 1
    write_plan(result, m, result.grid, out)
    what = (f"{result.entry} -> {result.exit} ({result.rule['side']}-hand traffic, "
            f"{result.rule['circulation']})" if result.rule else f"on {stem}")
    print(f"planned {what}: {result.length:.1f} m, {len(result.nodes)} nodes, min clearance "
          f"{result.min_clearance:.2f} m (required {result.required_clearance:.2f}) in "
          f"{result.planning_time:.2f} s -> {out}")
    return 0


# The first four bytes of a rerun recording: RRF2 for the current format, RRF0/RRF1 for older
# ones (the viewer itself says when a recording's version is one it cannot read).
RRD_MAGIC = (b"RRF0", b"RRF1", b"RRF2")


def _cmd_replay(a: argparse.Namespace) -> int:
    path = Path(a.file)
    if not path.is_file() or path.suffix != ".rrd":
        raise InputError("FILE", a.file, "an existing .rrd file")
    try:
        with path.open("rb") as f:
            magic = f.read(4)
    except OSError as e:
        raise InputError("FILE", a.file, f"a readable .rrd file ({e.strerror})") from None
    if magic not in RRD_MAGIC:
        raise InputError("FILE", a.file, "a rerun recording (its first bytes are RRF2, or "
                         f"RRF0/RRF1 for older ones; this file starts with {magic!r})")
    from wmr_mj import replay

    if a.port is not None and not a.web:
        raise InputError("--port", a.port, "only with --web")
    try:
        if not a.web:
            replay.require_display(a.file)
            return replay.open_native(path)
        port = replay.DEFAULT_PORT if a.port is None else a.port
        return replay.serve_web(path, port, lambda url: print(
            f"wmr-mj replay: {path} in rerun's web viewer at {url} (Ctrl-C stops it)",
            flush=True))
    except replay.ViewerError as e:
        print(f"wmr-mj: replay: {e}", file=sys.stderr)
        return 1


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    with interrupt.handling():
        return _main(args)


def _main(args: argparse.Namespace) -> int:
    try:
        commands = {"run": _cmd_run, "validate": _cmd_validate, "paper": _cmd_paper,
                    "sweep": _cmd_sweep,
                    "plan": _cmd_plan,
                    "replay": _cmd_replay}
        return commands[args.command](args)
    except PlanningError as e:  # a sound request whose goal the planner cannot reach
        print(f"wmr-mj: {e}", file=sys.stderr)
        return 1
    except InputError as e:
        print(f"wmr-mj: {e}", file=sys.stderr)
        return 2
    except OutputError as e:  # a full disk, a folder where a file must go, no permission
        print(f"wmr-mj: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("wmr-mj: interrupted", file=sys.stderr)
        return 130
    finally:
        release_all()


if __name__ == "__main__":
    sys.exit(main())
