"""`--version`, defaults in `--help`, one working example per command; LICENSE and CITATION.cff
agree with pyproject."""

from __future__ import annotations

import shlex
import tomllib
from pathlib import Path

import pytest

from wmr_mj.cli import EXAMPLES, _parser, main

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]


def test_version_is_the_packages(capsys):
    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0
    assert capsys.readouterr().out.strip() == f"wmr-mj {PYPROJECT['version']}"


def test_every_command_has_an_example_that_parses():
    parser = _parser()
    commands = set(parser._subparsers._group_actions[0].choices)
    assert set(EXAMPLES) == commands
    for name, example in EXAMPLES.items():
        words = shlex.split(example)
        assert words[:2] == ["wmr-mj", name]
        assert parser.parse_args(words[1:]).command == name


@pytest.mark.parametrize("command", sorted(EXAMPLES))
def test_help_shows_defaults_and_the_example(command, capsys):
    with pytest.raises(SystemExit):
        main([command, "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert f"example: {EXAMPLES[command]}" in text
    if command != "replay":  # its options have no default worth printing but --port's, in words
        assert "(default: " in text or "(default " in text


def test_license_and_citation_match_pyproject():
    assert PYPROJECT["license"]["text"] == "MIT"
    lic = (ROOT / "LICENSE").read_text()
    assert lic.startswith("MIT License") and "the wmr-mj developers" in lic
    yaml = pytest.importorskip("yaml")
    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text())
    assert cff["cff-version"] == "1.2.0" and cff["license"] == "MIT"
    assert cff["version"] == PYPROJECT["version"]
    (paper,) = cff["references"]
    assert paper["title"] == ("An Intelligent Robust Control of Wheeled Mobile Robot in "
                              "Restricted Environment")
