"""Inputs and modes of an abstraction are checked against the collect spec it pins: a
datum the automaton never records (a typo, the wrong phase) is a SpecError at the input's
line, not a run where every row is skipped."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from typer.testing import CliRunner

from roll_cli.abstraction import check_abstraction, load_abstraction_spec, load_chain
from roll_cli.abstraction.recorded import load_recorded
from roll_cli.cli.app import app
from roll_cli.core.errors import SpecError
from tests.abstraction.factories import write_yaml

ROOT = Path(__file__).resolve().parents[2]

NAV = """\
abstraction:
  name: nav
  source: {experience: navigation, collect: ../navigation_time.yaml}
  inputs:
    start: start@begin
    goal: goal@begin
  steps:
    - features:
        distance: "distance(start, goal)"
"""

GRIPS = """\
abstraction:
  name: grips
  source: {experience: place, collect: ../place.yaml}
  inputs:
    robot: robot@begin
    arm: parent/used-arm@end
  steps:
    - join: {mode: grip, take: each}
    - features:
        right: "arm == 'right'"
"""


@pytest.fixture
def specs(tmp_path: Path) -> Path:
    """A copy of the shipped collect specs with an ``abstract/`` directory beside them."""
    for name in ("navigation_time.yaml", "place.yaml"):
        shutil.copy(ROOT / "specs" / name, tmp_path / name)
    (tmp_path / "abstract").mkdir()
    return tmp_path


def test_recorded_data_of_the_shipped_place_spec() -> None:
    (place,) = load_recorded(ROOT / "specs" / "place.yaml")
    assert (place.path, place.begin, place.end) == ("place", ("object-goal",), ("used-arm", "outcome"))
    assert [c.path for c in place.children] == ["place/grip", "place/release"]
    assert place.children[0].begin == ("robot", "object", "time")


def test_typo_in_an_input_is_a_spec_error_at_its_line(specs: Path) -> None:
    p = write_yaml(specs / "abstract" / "nav.yaml", NAV.replace("start: start@begin", "start: strat@begin"))
    with pytest.raises(SpecError, match=r"'strat@begin'.*records at begin: start, goal, carrying, time") as e:
        load_abstraction_spec(p)
    assert e.value.file == str(p) and e.value.line == 5
    with pytest.raises(SpecError, match="strat@begin"):
        check_abstraction(p)  # roll spec validate


def test_wrong_phase_lists_what_is_recorded_at_each(specs: Path) -> None:
    p = write_yaml(specs / "abstract" / "g.yaml", GRIPS.replace("parent/used-arm@end", "parent/used-arm@begin"))
    with pytest.raises(SpecError) as e:
        load_chain(p)
    msg = e.value.message
    assert "'parent/used-arm@begin'" in msg and "at begin: object-goal; at end: used-arm, outcome" in msg
    assert e.value.line == 6
    # the same data at the phase it is recorded at, and the child's own column, are fine
    assert load_chain(write_yaml(specs / "abstract" / "g.yaml", GRIPS))[0].inputs[1][1] == "parent/used-arm@end"


def test_columns_only_exist_after_the_join_that_makes_them(specs: Path) -> None:
    last = GRIPS.replace("take: each", "take: last")
    with pytest.raises(SpecError, match=r"'robot@begin'.*automaton 'place' records at begin: object-goal;"):
        load_chain(write_yaml(specs / "abstract" / "g.yaml", last))  # the place row has no robot
    p = write_yaml(specs / "abstract" / "g.yaml", last.replace("robot@begin", "grip/robot@begin"))
    with pytest.raises(SpecError, match=r"no columns 'parent/'.*'grip/'"):
        load_chain(p)  # take: last makes grip/<column>, not parent/<column>
    ok = GRIPS.replace("take: each", "take: last").replace("robot@begin", "grip/robot@begin").replace(
        "parent/used-arm@end", "used-arm@end")
    assert load_chain(write_yaml(specs / "abstract" / "g.yaml", ok))


def test_meta_columns_and_interval_phases(specs: Path) -> None:
    text = NAV.replace("goal: goal@begin", "goal: goal@begin\n    o: outcome\n    t: t_end")
    assert load_chain(write_yaml(specs / "abstract" / "nav.yaml", text))
    p = write_yaml(specs / "abstract" / "nav.yaml", NAV.replace("goal: goal@begin", "goal: goal@interval"))
    with pytest.raises(SpecError, match=r"'goal@interval'"):
        load_chain(p)
    p = write_yaml(specs / "abstract" / "nav.yaml", NAV.replace("goal: goal@begin", "goal: outcom"))
    with pytest.raises(SpecError, match="meta columns are"):
        load_chain(p)


def test_unknown_mode_and_unknown_automaton(specs: Path) -> None:
    p = write_yaml(specs / "abstract" / "g.yaml", GRIPS.replace("mode: grip", "mode: grap"))
    with pytest.raises(SpecError, match=r"child mode 'grap'.*their modes: grip, release") as e:
        load_chain(p)
    assert e.value.line == 8
    p = write_yaml(specs / "abstract" / "g.yaml", GRIPS.replace("experience: place,", "experience: plac,"))
    with pytest.raises(SpecError, match=r"no automaton 'plac' \(its automata: place, place/grip, place/release\)"):
        load_chain(p)
    combined = GRIPS.replace("- join: {mode: grip, take: each}",
                             "- combine: {modes: [grip, release], into: manip}\n    - join: {mode: manip}")
    assert load_chain(write_yaml(specs / "abstract" / "g.yaml", combined))
    p = write_yaml(specs / "abstract" / "g.yaml", combined.replace("mode: manip", "mode: grip"))
    with pytest.raises(SpecError, match=r"child mode 'grip'.*their modes: manip"):
        load_chain(p)


def test_unpinned_sources_are_not_checked(specs: Path) -> None:
    text = NAV.replace(", collect: ../navigation_time.yaml", "").replace("start@begin", "strat@begin")
    assert load_chain(write_yaml(specs / "abstract" / "nav.yaml", text))


def test_cli_validate_and_abstract_exit_2_on_a_typo(specs: Path, tmp_path: Path) -> None:
    p = write_yaml(specs / "abstract" / "nav.yaml", NAV.replace("start: start@begin", "start: strat@begin"))
    runner = CliRunner()
    res = runner.invoke(app, ["spec", "validate", str(p)])
    assert res.exit_code == 2 and f"{p}:5:" in res.output and "strat@begin" in res.output
    db = tmp_path / "new.db"
    res = runner.invoke(app, ["abstract", "--spec", str(p), "--store", str(db)])
    assert res.exit_code == 2 and "strat@begin" in res.output
    assert not db.exists()
