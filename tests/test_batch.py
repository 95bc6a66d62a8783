"""The batch's resume check: a folder counts only for exactly the same resolved scenario."""

import json

from wmr_mj.batch import completed
from wmr_mj.outputs.completeness import seal
from wmr_mj.runner import run_scenario
from wmr_mj.scenario import resolve


def _finished(run_dir, sc) -> None:
    run_scenario(sc, run_dir, rerun=False, progress=False)


def test_a_folder_written_at_another_timeseries_rate_is_run_again(tmp_path):
    sc = resolve(overrides={"plant": "analytic", "duration": 0.1})
    _finished(tmp_path / "same", sc)
    assert completed(tmp_path / "same", sc, rerun=False) is not None
    full = resolve(overrides={"plant": "analytic", "duration": 0.1, "output.timeseries_hz": 0})
    assert completed(tmp_path / "same", full, rerun=False) is None
    # Written before output.timeseries_hz existed: a full-rate file, not what is asked for now.
    # (Re-sealed, so that the scenario is the only thing that differs.)
    _finished(tmp_path / "old", sc)
    m = tmp_path / "old" / "metrics.json"
    doc = json.loads(m.read_text())
    del doc["scenario"]["output"]
    m.write_text(json.dumps(seal(doc)))
    assert completed(tmp_path / "old", sc, rerun=False) is None


def test_longer_runs_are_scheduled_first():
    from wmr_mj.batch import expected_cost, paper_matrix

    runs = paper_matrix(10.0, trajectories=("circle",), controllers=("pd",),
                        disturbances=("none",), plants=("mujoco", "analytic"))
    by_plant = {sc["plant"]: expected_cost(sc) for sc in runs}
    assert by_plant["mujoco"] > 10 * by_plant["analytic"] > 0
    longer = paper_matrix(20.0, trajectories=("circle",), controllers=("pd",),
                          disturbances=("none",), plants=("analytic",))[0]
    assert expected_cost(longer) == 2 * by_plant["analytic"]


def test_the_paper_matrix_has_the_feasible_disturbance_and_the_old_one_on_request():
    from wmr_mj.batch import paper_matrix

    runs = paper_matrix(1.0)
    assert len(runs) == 54
    assert {sc["disturbance"]["name"] for sc in runs} == {"none", "paper", "feasible"}
    old = paper_matrix(1.0, disturbances=("none", "paper"))
    assert len(old) == 36 and old == [sc for sc in runs if sc["disturbance"]["name"] != "feasible"]
