"""The report reads each run's timeseries.npz at the file's own rate, and only once it matches
the sha256 its metrics.json records."""

import numpy as np
import pytest

from wmr_mj.outputs.completeness import Incomplete, seal
from wmr_mj.outputs.files import atomic_savez, atomic_write_json
from wmr_mj.outputs.report import load_decimated


def _write(path, dt: float, n: int, meta: bool) -> None:
    t = np.arange(n) * dt
    arrays = {"t": t, "ref": np.column_stack([t] * 8), "p": np.column_stack([t, -t])}
    if meta:
        arrays |= {"dt": np.float64(dt), "stride": np.int64(round(dt / 1e-3))}
    path.mkdir()
    d = atomic_savez(path / "timeseries.npz", **arrays)
    atomic_write_json(path / "metrics.json",
                      seal({"status": "ok", "files": {"timeseries.npz": d}}))


def test_a_damaged_timeseries_is_not_read(tmp_path):
    run = tmp_path / "r"
    _write(run, 1e-2, 101, True)
    assert len(load_decimated(run)["t"]) > 0
    npz = run / "timeseries.npz"
    npz.write_bytes(npz.read_bytes()[:-100])
    with pytest.raises(Incomplete, match="sha256"):
        load_decimated(run)


@pytest.mark.parametrize("dt,meta,every", [
    (1e-3, False, 20),   # an older, full-rate file without the dt key: from its times
    (1e-3, True, 20),    # output.timeseries_hz = 0
    (1e-2, True, 2),     # the default 100 Hz
    (0.1, True, 1),      # 10 Hz: already below the figures' 50 Hz, read whole
])
def test_load_decimated_accounts_for_the_files_rate(tmp_path, dt, meta, every):
    run = tmp_path / "r"
    _write(run, dt, 2001, meta)
    log = load_decimated(run, hz=50.0)
    np.testing.assert_allclose(log["t"], np.arange(0, 2001, every) * dt)
    assert log["p"].shape == (len(log["t"]), 2)
    if meta:
        assert float(log["dt"]) == pytest.approx(every * dt)
        assert int(log["stride"]) == round(every * dt / 1e-3)
    else:
        assert "dt" not in log
