"""Run folders through the command line: complete only when every file matches its recorded
sha256, cleared of an earlier run before reuse, held by one live run at a time, and a write
fault (full disk, a folder where a file must go) is one line and exit status 1."""

import csv
import json
import os
import pickle
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import run_cli_in_process

from wmr_mj.errors import OutputError
from wmr_mj.outputs.completeness import check_run, seal
from wmr_mj.outputs.folder import LOCK_NAME, FolderLock
from wmr_mj.runner import run_scenario
from wmr_mj.scenario import resolve

PY = [sys.executable, "-m", "wmr_mj.cli"]
# Analytic runs of the paper matrix, a second long: seconds per command.
PAPER = ["paper", "--duration", "1", "--trajectories", "circle", "--disturbances", "none",
         "--plants", "analytic", "--jobs", "1"]
RUN = "circle-pd-none-analytic"


def _cli(*args: str) -> subprocess.CompletedProcess:
    return run_cli_in_process(args)


def _one_line(r: subprocess.CompletedProcess, code: int, *needles: str) -> str:
    assert r.returncode == code, (r.returncode, r.stderr)
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert "Traceback" not in r.stderr
    for n in needles:
        assert n in lines[0], lines[0]
    return lines[0]


def _no_temp_files(folder: Path) -> None:
    assert not [p for p in folder.rglob(".*") if ".tmp-" in p.name]


def _not_ok(folder: Path) -> None:
    """No metrics.json that claims a finished run."""
    m = folder / "metrics.json"
    if m.exists():
        assert json.loads(m.read_text())["status"] not in ("ok", "diverged")


def _analytic(tmp_path: Path, name: str = "r", rerun: bool = True, **over) -> Path:
    sc = resolve(overrides={"plant": "analytic", "duration": 0.2, **over})
    out = tmp_path / name
    run_scenario(sc, out, rerun=rerun, progress=False)
    return out


# --- the check itself ------------------------------------------------------------------------

def test_a_fresh_folder_passes_and_every_kind_of_damage_fails(tmp_path):
    sc = resolve(overrides={"plant": "analytic", "duration": 0.2})
    src = _analytic(tmp_path, "src")
    assert check_run(src, sc).problem is None
    doc = json.loads((src / "metrics.json").read_text())
    assert set(doc["files"]) == {"scenario.toml", "timeseries.npz", "run.rrd"}
    assert all(len(v["sha256"]) == 64 and v["bytes"] > 0 for v in doc["files"].values())

    def damaged(how) -> str:
        d = tmp_path / f"d{len(list(tmp_path.iterdir()))}"
        shutil.copytree(src, d)
        how(d)
        v = check_run(d, sc)
        assert v.doc is None
        return v.problem

    def truncate(d, name="timeseries.npz"):
        p = d / name
        p.write_bytes(p.read_bytes()[: p.stat().st_size // 2])

    def flip(d, name="run.rrd"):
        p = d / name
        b = bytearray(p.read_bytes())
        b[len(b) // 2] ^= 0xFF
        p.write_bytes(bytes(b))

    def edit(d):
        m = d / "metrics.json"
        doc = json.loads(m.read_text())
        doc["metrics"]["rms_pos"] = 1e-9
        m.write_text(json.dumps(doc, indent=2))

    def resealed_other_scenario(d):
        m = d / "metrics.json"
        doc = json.loads(m.read_text())
        doc["scenario"]["seed"] = 7
        m.write_text(json.dumps(seal(doc)))

    assert "timeseries.npz" in damaged(truncate)
    assert "run.rrd" in damaged(flip)
    assert "scenario.toml" in damaged(lambda d: (d / "scenario.toml").unlink())
    assert "checksum" in damaged(edit)
    assert "another scenario" in damaged(resealed_other_scenario)
    assert "metrics.json" in damaged(lambda d: (d / "metrics.json").write_text("{"))
    # Asked for with a recording, a folder written without one is not complete.
    plain = _analytic(tmp_path, "plain", rerun=False)
    assert "run.rrd" in check_run(plain, sc, rerun=True).problem
    assert check_run(plain, sc, rerun=False).problem is None


def test_output_error_crosses_a_process_pool():
    e = OutputError.from_os("/x/run.rrd", OSError(28, "No space left on device"))
    back = pickle.loads(pickle.dumps(e))
    assert str(back) == str(e) == "cannot write /x/run.rrd: No space left on device (ENOSPC)"


def test_a_process_may_hold_its_folder_twice_but_another_may_not(tmp_path):
    with FolderLock(tmp_path / "f") as a, FolderLock(tmp_path / "f"):
        assert (tmp_path / "f" / LOCK_NAME).read_text().strip() == str(os.getpid())
        code = ("import sys; from wmr_mj.outputs.folder import FolderLock\n"
                "from wmr_mj.errors import InputError\n"
                f"try:\n    FolderLock({str(tmp_path / 'f')!r}).acquire()\n"
                "except InputError as e:\n    print(e); sys.exit(3)\n")
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           timeout=60)
        assert r.returncode == 3 and f"process {os.getpid()}" in r.stdout, r
        assert a is not None
    assert not (tmp_path / "f" / LOCK_NAME).exists()


# --- resume by paper and sweep -----------------------------------------------------------------

def _summary(out: Path) -> list[dict[str, str]]:
    return list(csv.DictReader((out / "summary.csv").open()))


def test_paper_redoes_a_truncated_npz_and_a_hand_edited_metrics_json(tmp_path):
    out = tmp_path / "p"
    args = [*PAPER, "--controllers", "pd,afc,pd-afc", "--out", str(out)]
    r = _cli(*args)
    assert r.returncode == 0, r.stderr
    first = _summary(out)
    assert [row["status"] for row in first] == ["ok"] * 3
    npz = out / "circle-pd-none-analytic" / "timeseries.npz"
    npz.write_bytes(npz.read_bytes()[:1000])
    m = out / "circle-afc-none-analytic" / "metrics.json"
    doc = json.loads(m.read_text())
    doc["metrics"]["rms_pos"] = 1e-9
    m.write_text(json.dumps(doc, indent=2))

    r = _cli(*args)
    assert r.returncode == 0, r.stderr
    redone = [ln for ln in r.stderr.splitlines() if "redoing" in ln]
    assert len(redone) == 2, r.stderr
    assert "circle-pd-none-analytic" in redone[0] and "timeseries.npz" in redone[0]
    assert "circle-afc-none-analytic" in redone[1] and "checksum" in redone[1]
    assert "1 already complete" in r.stderr  # the intact pd-afc run
    for row in first:
        assert check_run(out / f"circle-{row['controller']}-none-analytic").problem is None
    assert _summary(out) == first  # the measured value, not the edit
    assert (out / "report.md").exists() and (out / "paper.rrd").exists()


def test_sweep_redoes_a_truncated_npz(tmp_path):
    out = tmp_path / "s"
    args = ["sweep", "--param", "plant=analytic", "--param", "duration=0.5", "--param",
            "controller.name=pd", "--jobs", "1", "--out", str(out)]
    r = _cli(*args)
    assert r.returncode == 0, r.stderr
    rows = list(csv.DictReader((out / "sweep.csv").open()))
    run_dir = out / rows[0]["run"]
    npz = run_dir / "timeseries.npz"
    npz.write_bytes(npz.read_bytes()[:1000])
    r = _cli(*args)
    assert r.returncode == 0, r.stderr
    assert "redoing" in r.stderr and "0 already complete" in r.stderr
    assert check_run(run_dir, rerun=False).problem is None
    assert list(csv.DictReader((out / "sweep.csv").open())) == rows


# --- a used folder ----------------------------------------------------------------------------

def test_a_run_into_a_used_folder_leaves_nothing_of_the_earlier_run(tmp_path):
    out = tmp_path / "r"
    base = ["run", "--plant", "analytic", "--duration", "0.5", "--out", str(out)]
    assert _cli(*base).returncode == 0
    assert (out / "run.rrd").exists()
    (out / ".timeseries.tmp-999999.npz").write_bytes(b"left by a killed writer")
    (out / "notes.txt").write_text("the user's own file")
    # A list edited by hand (its checksum fails) does not make the user's file a run's output.
    m = out / "metrics.json"
    doc = json.loads(m.read_text())
    doc["files"]["notes.txt"] = {"sha256": "0" * 64, "bytes": 19}
    m.write_text(json.dumps(doc))
    r = _cli(*base[:-2], "--controller", "pd", "--no-rerun", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert not (out / "run.rrd").exists()  # the earlier run's recording is gone
    assert (out / "notes.txt").exists()  # what is not a run's output stays
    _no_temp_files(out)
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["scenario"]["controller"]["name"] == "pd"
    assert set(doc["files"]) == {"scenario.toml", "timeseries.npz", "figure.png"}
    assert sorted(p.name for p in out.iterdir()) == ["figure.png", "metrics.json", "notes.txt",
                                                     "scenario.toml", "timeseries.npz"]


def test_a_live_run_holds_its_folder_and_a_dead_ones_lock_is_taken_over(tmp_path):
    out = tmp_path / "r"
    assert _cli("run", "--plant", "analytic", "--duration", "0.5", "--out", str(out)
                ).returncode == 0
    assert (out / "run.rrd").exists() and (out / "timeseries.npz").exists()
    # 600 s in the Python loop: some 40 s, so that the run is alive while we look.
    proc = subprocess.Popen([*PY, "run", "--plant", "analytic", "--duration", "600",
                             "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env={**os.environ, "WMR_MJ_NO_COMPILE": "1"})
    try:
        lock = out / LOCK_NAME
        deadline = time.monotonic() + 120
        # Held, and the earlier run's files cleared (right after taking the lock), long before
        # the loop ends.
        while time.monotonic() < deadline and proc.poll() is None:
            if (lock.exists() and lock.read_text().strip() == str(proc.pid)
                    and not (out / "run.rrd").exists()
                    and not (out / "timeseries.npz").exists()):
                break
            time.sleep(0.05)
        assert proc.poll() is None, proc.communicate()
        assert lock.read_text().strip() == str(proc.pid)
        assert not (out / "run.rrd").exists() and not (out / "timeseries.npz").exists()
        r = _cli("run", "--plant", "analytic", "--duration", "0.5", "--out", str(out))
        _one_line(r, 2, "--out", f"process {proc.pid}", LOCK_NAME)
        assert proc.poll() is None, "the refused run must not disturb the live one"
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=60)
    assert proc.returncode == 130
    assert not (out / LOCK_NAME).exists()
    _not_ok(out)
    _no_temp_files(out)
    assert not (out / "run.rrd").exists() and not (out / "timeseries.npz").exists()

    # A lock file left by a process that died (SIGKILL leaves it behind): taken over.
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (out / LOCK_NAME).write_text(f"{dead.pid}\n")
    r = _cli("run", "--plant", "analytic", "--duration", "0.5", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert not (out / LOCK_NAME).exists()
    assert check_run(out).problem is None


# --- write faults -----------------------------------------------------------------------------

@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_while_writing_stops_at_once_and_leaves_no_partial_file(tmp_path, sig):
    out = tmp_path / "r"
    # Every step kept (95 MB of npz for 500 s): writing it takes long enough to be caught at.
    proc = subprocess.Popen([*PY, "run", "--plant", "analytic", "--duration", "500", "--set",
                             "output.timeseries_hz=0", "--out", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        if out.exists() and list(out.glob(".timeseries.tmp-*.npz")):
            break
        time.sleep(0.002)
    assert proc.poll() is None
    t0 = time.monotonic()
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    print(f"stopped {time.monotonic() - t0:.2f} s after the signal")
    assert proc.returncode == 130, err
    assert err.strip() == "wmr-mj: interrupted"
    assert time.monotonic() - t0 < 10
    _no_temp_files(out)
    _not_ok(out)
    assert not (out / "timeseries.npz").exists() and not (out / LOCK_NAME).exists()


def test_a_folder_where_a_file_must_go(tmp_path):
    out = tmp_path / "r"
    (out / "timeseries.npz").mkdir(parents=True)
    (out / "timeseries.npz" / "x").write_text("in the way")
    r = _cli("run", "--plant", "analytic", "--duration", "0.5", "--out", str(out))
    # Seen before the run starts: bad input (exit 2), nothing simulated.
    _one_line(r, 2, str(out / "timeseries.npz"), "is a folder")
    _not_ok(out)
    _no_temp_files(out)

    # Inside a run of the paper's, found only when that run clears its folder: a fault while
    # writing (exit 1), after the progress lines.
    p = tmp_path / "p"
    (p / RUN / "timeseries.npz").mkdir(parents=True)
    (p / RUN / "timeseries.npz" / "x").write_text("in the way")
    r = _cli(*PAPER, "--controllers", "pd", "--out", str(p))
    assert r.returncode == 1, r.stderr
    assert "Traceback" not in r.stderr
    line = r.stderr.strip().splitlines()[-1]
    assert line.startswith(f"wmr-mj: cannot remove {p / RUN / 'timeseries.npz'}: Is a directory"
                           ), line
    _no_temp_files(p)
    assert not (p / "summary.csv").exists()


def _unshare_ok() -> bool:
    if not shutil.which("unshare") or os.geteuid() != 0:
        return False
    r = subprocess.run(["unshare", "-m", "sh", "-c", "mount -t tmpfs -o size=16k none /mnt"],
                       capture_output=True, timeout=30)
    return r.returncode == 0


needs_tmpfs = pytest.mark.skipif(not _unshare_ok(),
                                 reason="needs root and unshare -m (a tmpfs in a mount namespace)")


_LISTING = "=== files left:"


def _on_full_disk(tmp_path: Path, size: str, *args: str) -> tuple[subprocess.CompletedProcess,
                                                                   float, list[str]]:
    """Run the CLI with DIR on a `size` tmpfs, in a private mount namespace; return the process,
    its wall time and the files left on the tmpfs (listed inside the namespace)."""
    mnt = tmp_path / "mnt"
    mnt.mkdir()
    cli = " ".join(f"'{a}'" for a in [*PY, *args])
    script = (f"mount -t tmpfs -o size={size} none '{mnt}' && {cli}; rc=$?; "
              f"echo '{_LISTING}'; find '{mnt}' -mindepth 1 -type f | sort; exit $rc")
    t0 = time.monotonic()
    r = subprocess.run(["unshare", "-m", "sh", "-c", script], capture_output=True, text=True,
                       timeout=120)
    wall = time.monotonic() - t0
    assert _LISTING in r.stdout, (r.stdout, r.stderr)
    return r, wall, r.stdout.split(_LISTING, 1)[1].split()


@needs_tmpfs
@pytest.mark.parametrize("duration,fails", [("60", "timeseries.npz"), ("30", "run.rrd"),
                                            ("2", "figure.png")])
def test_a_full_disk_is_one_line_and_leaves_no_partial_claim(tmp_path, duration, fails):
    mnt = tmp_path / "mnt"
    # The figure (a few hundred kB) is written before run.rrd: without it, run.rrd fills the disk.
    formats = "none" if fails == "run.rrd" else "png"
    r, wall, files = _on_full_disk(tmp_path, "200k", "run", "--plant", "analytic", "--duration",
                                   duration, "--figure-format", formats, "--out", str(mnt / "run"))
    print(f"full disk at {fails}: exit {r.returncode} after {wall:.1f} s (with start-up)")
    _one_line(r, 1, str(mnt / "run" / fails), "No space left on device")
    assert wall < 60  # not a hang; the fault itself is a few ms after the loop
    names = [Path(f).name for f in files]
    assert not [n for n in names if ".tmp-" in n], files
    assert "metrics.json" not in names and fails not in names, files


@needs_tmpfs
def test_a_full_disk_under_the_paper_pool(tmp_path):
    mnt = tmp_path / "mnt"
    # Two runs on two workers: the error crosses the pool and ends the command.
    r, wall, files = _on_full_disk(
        tmp_path, "200k", "paper", "--duration", "20", "--trajectories", "circle",
        "--controllers", "pd,afc", "--disturbances", "none", "--plants", "analytic",
        "--jobs", "2", "--out", str(mnt / "p"))
    line = r.stderr.strip().splitlines()[-1]
    assert r.returncode == 1, r.stderr
    assert "No space left on device" in line and "Traceback" not in r.stderr
    assert wall < 90
    names = [Path(f).name for f in files]
    assert not [n for n in names if ".tmp-" in n], files
    assert "metrics.json" not in names and "summary.csv" not in names, files


@needs_tmpfs
def test_a_full_disk_while_ffmpeg_writes_the_video(tmp_path):
    mnt = tmp_path / "mnt"
    # The npz (about 120 kB for 6 s) fits; the video does not.
    r, wall, files = _on_full_disk(tmp_path, "150k", "run", "--disturbance", "none",
                                   "--duration", "6", "--set", "trajectory.period=360",
                                   "--no-rerun", "--figure-format", "none", "--video", "--out",
                                   str(mnt / "run"))
    _one_line(r, 1, str(mnt / "run" / "video.mp4"), "No space left on device")
    names = [Path(f).name for f in files]
    assert not [n for n in names if ".tmp-" in n], files
    assert "metrics.json" not in names and "video.mp4" not in names, files


def test_an_interrupt_before_the_run_begins_leaves_nothing_of_the_earlier_run(tmp_path,
                                                                              monkeypatch):
    """A signal while a long run's tables are built (seconds, before the loop): the folder no
    longer holds the earlier run's files, which would stand for a run that was not asked for."""
    import wmr_mj.runner as runner
    from wmr_mj.scenario import resolve

    out = tmp_path / "r"
    r = _cli("run", "--plant", "analytic", "--duration", "0.5", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert (out / "metrics.json").exists() and (out / "timeseries.npz").exists()
    (out / "notes.txt").write_text("the user's")

    def interrupted(sc, controller=None):
        raise KeyboardInterrupt

    monkeypatch.setattr(runner, "build", interrupted)
    with pytest.raises(KeyboardInterrupt):
        runner.run_scenario(resolve(overrides={"plant": "analytic", "duration": 1.0}), out)
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt"]
