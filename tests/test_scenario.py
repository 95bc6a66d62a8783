"""Scenario defaults, precedence and validation of the output keys."""

import pytest

from wmr_mj.errors import InputError
from wmr_mj.scenario import defaults, resolve


def test_timeseries_rate_default_toml_and_override(tmp_path):
    assert defaults()["output"] == {"timeseries_hz": 25.0}
    cfg = tmp_path / "s.toml"
    cfg.write_text("[output]\ntimeseries_hz = 20.0\n")
    assert resolve(cfg)["output"]["timeseries_hz"] == 20.0
    assert resolve(cfg, {"output.timeseries_hz": 0})["output"]["timeseries_hz"] == 0


def test_a_scenario_file_without_the_output_table_gets_the_default(tmp_path):
    # scenario.toml files written before the key existed still resolve.
    cfg = tmp_path / "old.toml"
    cfg.write_text('plant = "analytic"\nduration = 2.0\n')
    assert resolve(cfg)["output"]["timeseries_hz"] == 25.0


@pytest.mark.parametrize("value", [-1, -0.5, "fast", True, float("nan"), float("inf"), [100]])
def test_bad_timeseries_rate_names_the_key_and_what_is_allowed(value):
    with pytest.raises(InputError) as e:
        resolve(overrides={"output.timeseries_hz": value})
    msg = str(e.value)
    assert msg.startswith("output.timeseries_hz: ") and ">= 0" in msg and "\n" not in msg


def test_unknown_output_key_is_refused():
    with pytest.raises(InputError, match="did you mean 'timeseries_hz'"):
        resolve(overrides={"output.timeseries_hs": 10})


def test_a_constant_inertia_can_be_chosen_from_flags_and_from_toml(tmp_path):
    # The fuzzy defaults (phi_range, mf, ...) must not follow into a constant table, in either
    # order of the flags; scale carries over.
    for over in ({"controller.inertia.kind": "constant", "controller.inertia.value": 0.2},
                 {"controller.inertia.value": 0.2, "controller.inertia.kind": "constant",
                  "controller.inertia.scale": 2.0}):
        table = resolve(overrides=over)["controller"]["inertia"]
        assert table["kind"] == "constant" and table["value"] == 0.2
        assert set(table) == {"kind", "scale", "value"}
    cfg = tmp_path / "c.toml"
    cfg.write_text('[controller.inertia]\nkind = "constant"\nvalue = [0.2, 0.3]\n')
    assert resolve(cfg)["controller"]["inertia"] == {"kind": "constant", "scale": 1.0,
                                                     "value": [0.2, 0.3]}
    # And back: the fuzzy kind gets its defaults again.
    back = resolve(cfg, {"controller.inertia.kind": "fuzzy"})["controller"]["inertia"]
    assert back == defaults()["controller"]["inertia"]


def test_a_constant_inertia_without_its_value_is_refused_in_one_line():
    with pytest.raises(InputError) as e:
        resolve(overrides={"controller.inertia.kind": "constant"})
    assert str(e.value).startswith("controller.inertia.value: ")
