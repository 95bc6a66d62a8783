"""Both plants side by side (`run --plant both`, `wmr_mj.compare`), the figure of every run and its
formats, and `paper` with CSV trajectories and --config tables honoured or refused."""

from __future__ import annotations

import csv
import hashlib
import json
from pathlib import Path

import pytest

import wmr_mj
from wmr_mj.cli import main
from wmr_mj.outputs.completeness import check_run, checksum
from wmr_mj.outputs.recording import entity_paths

SHORT = ["--controller", "pd-afc", "--disturbance", "feasible", "--duration", "0.2"]


def _one_line(capsys, code: int, rc: int, *needles: str) -> str:
    err = capsys.readouterr().err.strip()
    assert rc == code, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    for n in needles:
        assert n in err, err
    return err


def _blueprint_queries(rrd: Path) -> list[list[str]]:
    """The contents of every view of the recording's blueprint, read with rerun's own reader."""
    from rerun.chunk import RrdReader

    reader = RrdReader(str(rrd))
    (bp,) = reader.blueprints()
    out = []
    for chunk in reader.stream(store=bp).filter(components="ViewContents:query"):
        out += chunk.to_record_batch().column("ViewContents:query").to_pylist()
    return out


def test_run_plant_both_writes_two_run_folders_a_figure_and_one_recording(tmp_path, capsys):
    out = tmp_path / "both"
    assert main(["run", "--plant", "both", *SHORT, "--out", str(out)]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert [ln.split(":")[0] for ln in lines[:2]] == ["circle-pd-afc-feasible-mujoco",
                                                      "circle-pd-afc-feasible-analytic"]
    assert lines[2].startswith("both plants: ") and "compare.png" in lines[2]
    for plant in ("mujoco", "analytic"):
        doc, problem = check_run(out / plant, rerun=True)
        assert problem is None
        assert doc["scenario"]["plant"] == plant and "figure.png" in doc["files"]
    assert sorted(p.name for p in out.iterdir()) == ["analytic", "compare.json", "compare.png",
                                                     "mujoco", "run.rrd"]
    index = json.loads((out / "compare.json").read_text())
    assert index["checksum"] == checksum(index)
    assert set(index["files"]) == {"compare.png", "run.rrd"}
    for name, entry in index["files"].items():
        data = (out / name).read_bytes()
        assert (len(data), hashlib.sha256(data).hexdigest()) == (entry["bytes"], entry["sha256"])
    assert (out / "compare.png").read_bytes()[:4] == b"\x89PNG"
    assert index["plants"]["mujoco"]["status"] == "ok"
    assert 0 <= index["gap_p"]["rms"] <= index["gap_p"]["max"] < 0.01  # the plants agree
    # One recording of both plants, its entity paths naming the plant, read back by rerun.
    ents = entity_paths(out / "run.rrd")
    for plant in ("mujoco", "analytic"):
        assert f"world/circle/{plant}/pd-afc/feasible/path_p" in ents
        assert f"plots/circle/feasible/{plant}/pd-afc/err_x" in ents
    # The blueprint overlays them: every view shows both plants.
    queries = _blueprint_queries(out / "run.rrd")
    assert len(queries) >= 5
    for q in queries:
        text = " ".join(q)
        assert "/mujoco/" in text and "/analytic/" in text, q
    # A single run into the same folder leaves nothing of the comparison in it.
    assert main(["run", "--plant", "analytic", *SHORT, "--out", str(out)]) == 0
    assert not (out / "compare.json").exists() and not (out / "compare.png").exists()


def test_a_run_writes_its_figure_in_the_formats_asked(tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["run", "--plant", "analytic", "--duration", "0.5", "--no-rerun",
                 "--figure-format", "svg,pdf", "--out", str(out)]) == 0
    capsys.readouterr()
    doc, problem = check_run(out, rerun=False)
    assert problem is None
    assert {"figure.svg", "figure.pdf"} <= set(doc["files"]) and "figure.png" not in doc["files"]
    svg = (out / "figure.svg").read_text()
    assert svg.lstrip().startswith("<?xml") and svg.rstrip().endswith("</svg>")
    pdf = (out / "figure.pdf").read_bytes()
    assert pdf.startswith(b"%PDF-") and b"%%EOF" in pdf[-32:]
    # A damaged figure fails the folder's check like any of its files.
    (out / "figure.pdf").write_bytes(pdf[:100])
    assert "figure.pdf" in check_run(out, rerun=False).problem
    rc = main(["run", "--plant", "analytic", "--figure-format", "jpeg", "--out", str(out)])
    _one_line(capsys, 2, rc, "--figure-format", "'jpeg'", "png,svg,pdf")


def test_compare_from_python_without_files():
    both = wmr_mj.compare({"duration": 0.1, "disturbance": {"name": "none"}})
    assert list(both) == ["mujoco", "analytic"]
    assert [r.scenario["plant"] for r in both.values()] == ["mujoco", "analytic"]
    assert all(r.status == "ok" and r.path is None for r in both.values())
    assert both["mujoco"].timeseries["p"].shape == both["analytic"].timeseries["p"].shape


PAPER = ["paper", "--duration", "1", "--controllers", "pd-afc", "--disturbances", "none",
         "--plants", "analytic", "--readings", "none", "--jobs", "1"]


def _summary(out: Path) -> list[dict[str, str]]:
    return list(csv.DictReader((out / "summary.csv").open()))


def test_paper_runs_a_csv_trajectory(tmp_path, capsys):
    path = tmp_path / "lap.csv"
    path.write_text("x,y\n0,0\n1,0\n1,1\n0,1\n")
    out = tmp_path / "p"
    assert main([*PAPER, "--trajectories", f"circle,{path}", "--out", str(out)]) == 0
    assert [r["trajectory"] for r in _summary(out)] == ["circle", "lap"]
    assert all(r["status"] == "ok" for r in _summary(out))
    assert (out / "figures" / "lap-none.png").exists()
    doc = json.loads((out / "lap-pd-afc-none-analytic" / "metrics.json").read_text())
    assert doc["scenario"]["trajectory"]["name"] == str(path)
    # A CSV that does not exist is refused before anything runs.
    capsys.readouterr()
    rc = main([*PAPER, "--trajectories", str(tmp_path / "nope.csv"), "--out",
               str(tmp_path / "q")])
    _one_line(capsys, 2, rc, "nope.csv")
    assert not (tmp_path / "q").exists()


def test_paper_config_tables_are_honoured_or_refused(tmp_path, capsys):
    cfg = tmp_path / "leaf.toml"
    cfg.write_text('[trajectory]\nname = "leaf"\n')
    out = tmp_path / "p"
    assert main([*PAPER, "--config", str(cfg), "--out", str(out)]) == 0
    assert [r["trajectory"] for r in _summary(out)] == ["leaf"]  # not the circle
    # The axis given in two places that disagree: one line, nothing run.
    capsys.readouterr()
    rc = main([*PAPER, "--config", str(cfg), "--trajectories", "circle", "--out",
               str(tmp_path / "q")])
    _one_line(capsys, 2, rc, "--trajectories", "'leaf'")
    # Options of one trajectory in a matrix of several: refused, naming the key and the run.
    opts = tmp_path / "opts.toml"
    opts.write_text("[trajectory]\nradius = 2.0\n")
    rc = main([*PAPER, "--config", str(opts), "--trajectories", "circle,leaf", "--out",
               str(tmp_path / "q")])
    _one_line(capsys, 2, rc, "--config", "trajectory.radius", "leaf-pd-afc-none-analytic")
    # A duration in the file beside --duration: refused.
    dur = tmp_path / "dur.toml"
    dur.write_text("duration = 3.0\n")
    rc = main([*PAPER, "--config", str(dur), "--out", str(tmp_path / "q")])
    _one_line(capsys, 2, rc, "--duration", "3.0")
    assert not (tmp_path / "q").exists()


@pytest.mark.parametrize("flag", ["--plants", "--controllers"])
def test_paper_config_names_an_axis(tmp_path, flag):
    cfg = tmp_path / "c.toml"
    cfg.write_text('plant = "analytic"\n' if flag == "--plants" else
                   '[controller]\nname = "pd"\n')
    args = [a for a in PAPER]
    i = args.index(flag)
    del args[i:i + 2]
    out = tmp_path / "p"
    assert main([*args, "--trajectories", "circle", "--config", str(cfg), "--out",
                 str(out)]) == 0
    rows = _summary(out)
    assert len(rows) == 1
    assert rows[0]["plant" if flag == "--plants" else "controller"] == (
        "analytic" if flag == "--plants" else "pd")
