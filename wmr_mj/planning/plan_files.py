"""The files of `wmr-mj plan MAP`: path.csv, plan.png and plan.json, written atomically."""

from __future__ import annotations

import io
import os
from pathlib import Path
from typing import Any

import numpy as np

from wmr_mj.environment.maps import Map, RoadRules
from wmr_mj.environment.roundabout import Roundabout
from wmr_mj.environment.shapes import Box, Cylinder, Grid
from wmr_mj.outputs.files import atomic_path, atomic_write_json, atomic_write_text
from wmr_mj.planning.laser_simulator import Plan


def _as_map(env: Map | Roundabout, grid: Grid) -> Map:
    """A Roundabout given on its own becomes the map it spans (its grid's extent, no walls)."""
    if isinstance(env, Map):
        return env
    x0, x1, y0, y1 = grid.extent
    return Map(name="roundabout", bounds=(x0, y0, x1, y1), resolution=grid.resolution,
               obstacles=tuple(env.obstacles()), walls=False, road=RoadRules(env))


def write_plan(plan: Plan, env: Map | Roundabout, grid: Grid, out_dir: str | os.PathLike[str],
               path_csv: bool = True) -> dict[str, Path]:
    """Write path.csv (x,y waypoints), plan.png (map, rays, nodes, path) and plan.json.

    A partial plan (a search that stopped short of the goal) gets plan.png and plan.json only
    (`path_csv` False): there is no path to drive. Returns the paths written, by name.
    """
    m = _as_map(env, grid)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"plan.png": out / "plan.png", "plan.json": out / "plan.json"}
    if path_csv:
        paths["path.csv"] = out / "path.csv"
        buf = io.StringIO()
        buf.write("x,y\n")
        np.savetxt(buf, plan.path_xy, delimiter=",", fmt="%.6f")
        atomic_write_text(paths["path.csv"], buf.getvalue())

    atomic_write_json(paths["plan.json"], plan_summary(plan, m))

    with atomic_path(paths["plan.png"]) as tmp:
        _figure(plan, m, grid, tmp)
    return dict(sorted(paths.items()))


def plan_summary(plan: Plan, m: Map | None = None) -> dict[str, Any]:
    """The content of plan.json (the contract's keys first, then extras)."""
    doc: dict[str, Any] = {
        "start": [float(v) for v in plan.start],
        "goal": [float(v) for v in plan.goal],
        "rule": dict(plan.rule),
        "length": float(plan.length),
        "min_clearance": float(plan.min_clearance),
        "entry": plan.entry,
        "exit": plan.exit,
        "nodes": int(len(plan.nodes)),
        "lane": plan.lane,
        "required_clearance": float(plan.required_clearance),
        "waypoints": int(len(plan.path_xy)),
        "rays": int(len(plan.rays)),
        "planning_time_s": float(plan.planning_time),
        "map": plan.map_name,
        "margin": float(plan.margin),
        "reached": bool(plan.reached),
        "iterations": int(plan.iterations),
    }
    if m is not None:
        doc["environment"] = m.describe()
    return doc


def _figure(plan: Plan, m: Map, grid: Grid, path: Path) -> None:
    # The Agg canvas directly, not pyplot: no global state, safe in worker processes.
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    x0, y0, x1, y1 = m.bounds
    aspect = (y1 - y0) / (x1 - x0)
    fig = Figure(figsize=(10, max(4.0, min(12.0, 10 * aspect)) + 1.0), dpi=150)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    draw_map(ax, m, grid)

    if plan.rays:
        from matplotlib.collections import LineCollection

        segs = np.array([[o, h] for o, h in plan.rays])
        ax.add_collection(LineCollection(segs, colors="#ff8c00", linewidths=0.3, alpha=0.08,
                                         zorder=2))
        # A proxy, so that the legend shows the ray colour at full strength.
        ax.plot([], [], color="#ff8c00", lw=1.0, label=f"laser rays ({len(plan.rays)})")
    ax.plot(plan.nodes[:, 0], plan.nodes[:, 1], "o", ms=2.0, color="#2a6fdb", alpha=0.7,
            zorder=3, label=f"nodes ({len(plan.nodes)})")
    if plan.reached:
        ax.plot(plan.path_xy[:, 0], plan.path_xy[:, 1], "-", lw=2.0, color="#c2185b", zorder=4,
                label=f"path ({plan.length:.1f} m)")
    else:
        end = plan.nodes[-1]
        ax.plot(plan.nodes[:, 0], plan.nodes[:, 1], "-", lw=1.2, color="#2a6fdb", zorder=4,
                label="search, stopped short")
        ax.plot(*end, marker="X", ms=11, color="#b71c1c", ls="none", zorder=5,
                label=f"stopped ({np.linalg.norm(plan.goal - end):.1f} m from the goal)")
    ax.plot(*plan.start, marker="^", ms=10, color="#2e7d32", ls="none", zorder=5,
            label="start")
    ax.plot(*plan.goal, marker="*", ms=14, color="#b71c1c", ls="none", zorder=5, label="goal")

    if m.road is not None:
        head = (f"{plan.entry} arm → {plan.exit} arm, {plan.lane} lane; "
                f"{plan.rule['side']}-hand traffic, {plan.rule['circulation']} circulation")
    else:
        head = f"map '{plan.map_name}', no road rules"
    state = (f"min clearance {plan.min_clearance:.2f} m" if plan.reached
             else "goal NOT reached with this margin")
    ax.set_title(f"Laser-simulator plan: {head}\n{state} (required "
                 f"{plan.required_clearance:.2f} m = robot half-width + margin "
                 f"{plan.margin:g} m)", fontsize=10)
    ax.legend(loc="upper right", fontsize=8, framealpha=0.9)
    fig.savefig(path, bbox_inches="tight")


def draw_map(ax: Any, m: Map, grid: Grid | None = None) -> None:
    """Draw a map on matplotlib axes: the planner's grid (occupied grey), every physical shape
    (mapped filled, unmapped hatched orange), walls, the road rules' lane markings and
    circulation, axes in metres."""
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Circle, FancyArrowPatch, Polygon

    grid = grid if grid is not None else m.grid
    # The map the planner saw: free white, occupied cells grey.
    ax.imshow(grid.occupied, origin="lower", extent=grid.extent, interpolation="nearest",
              cmap=ListedColormap(["#ffffff", "#c9c9c9"]), vmin=0, vmax=1, zorder=0)
    unmapped = {id(o) for o in m.unmapped}
    for o in m.physical():
        hidden = id(o) in unmapped
        if o.name.startswith("env/island"):
            face, edge = "#8fbf7f", "#4f7f3f"
        elif o.name.startswith("env/barrier"):
            face, edge = "#d9534f", "none"
        elif hidden:
            face, edge = "none", "#e65100"
        elif o.name.startswith("env/wall_"):
            face, edge = "#5d5d5d", "none"
        else:
            face, edge = "#7a7a7a", "none"
        style = dict(facecolor=face, edgecolor=edge, lw=1.2 if hidden else 0.8, zorder=1,
                     hatch="///" if hidden else None)
        if isinstance(o, Cylinder):
            ax.add_patch(Circle(o.center, o.radius, **style))
        elif isinstance(o, Box):
            ax.add_patch(Polygon(o.corners(), closed=True, **style))
    if m.unmapped:
        ax.plot([], [], color="#e65100", lw=1.2, label="unmapped (scene only)")

    if m.road is not None:
        env = m.road.roundabout
        # Lane markings (dashed): the arms' centre lines and the ring's lane dividers.
        a0 = float(np.sqrt(env.ring_outer_radius ** 2 - env.arm_half_width ** 2))
        for k in range(4):
            u, _ = env.arm_frame(k)
            ax.plot([a0 * u[0], env.arm_end * u[0]], [a0 * u[1], env.arm_end * u[1]],
                    ls=(0, (4, 4)), lw=0.8, color="#9e9e9e", zorder=1)
        theta = np.linspace(0.0, 2 * np.pi, 361)
        for k in range(1, env.ring_lanes):
            rr = env.island_radius + k * env.lane_width
            ax.plot(rr * np.cos(theta), rr * np.sin(theta), ls=(0, (4, 4)), lw=0.8,
                    color="#9e9e9e", zorder=1)
        # The legal direction of circulation, as an arrow on the island.
        r = 0.55 * env.island_radius
        sign = env.circulation_sign
        b0, b1 = np.radians(-60.0 * sign + 90), np.radians(60.0 * sign + 90)
        ax.add_patch(FancyArrowPatch((r * np.cos(b0), r * np.sin(b0)),
                                     (r * np.cos(b1), r * np.sin(b1)),
                                     connectionstyle=f"arc3,rad={0.5 * sign}", arrowstyle="-|>",
                                     mutation_scale=18, lw=1.5, color="#1b5e20", zorder=2))
        ax.text(0, -0.25 * env.island_radius, env.circulation, ha="center", va="center",
                fontsize=8, color="#1b5e20", zorder=2)

    x0, y0, x1, y1 = m.bounds
    pad = 0.5 if m.walls else 0.0
    ax.set_xlim(x0 - pad, x1 + pad)
    ax.set_ylim(y0 - pad, y1 + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(True, lw=0.3, alpha=0.5)
