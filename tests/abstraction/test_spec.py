"""Abstraction specs: schema, names and references are checked with file and line."""

from __future__ import annotations

import pytest

from roll_cli.abstraction import compile_chain, load_abstraction_spec, load_chain
from roll_cli.core.errors import SpecError
from tests.abstraction.factories import NAV_ABSTRACTION, write_yaml


def test_shipped_specs_load_and_compile() -> None:
    for name in ["navigation", "grip_context", "grip_success", "place_episode"]:
        a = compile_chain(load_chain(f"specs/abstract/{name}.yaml"), "raw")
        assert a.feature_names


def test_schema_violation_has_file_and_line(tmp_path) -> None:
    p = write_yaml(tmp_path / "bad.yaml", NAV_ABSTRACTION.replace("    - filter:", "    - flter:"))
    with pytest.raises(SpecError) as e:
        load_abstraction_spec(p)
    assert e.value.file == str(p) and e.value.line == 7


def test_unknown_name_in_feature_is_reported_at_its_line(tmp_path) -> None:
    p = write_yaml(tmp_path / "bad.yaml", NAV_ABSTRACTION.replace("distance(start, goal)", "distance(start, gaol)"))
    with pytest.raises(SpecError, match="gaol") as e:
        compile_chain([load_abstraction_spec(p)], "raw")
    assert e.value.line == 10


def test_duplicate_feature_and_missing_references(tmp_path) -> None:
    p = write_yaml(tmp_path / "dup.yaml", NAV_ABSTRACTION + "    - features: {distance: 1}\n")
    with pytest.raises(SpecError, match="twice"):
        load_abstraction_spec(p)
    p = write_yaml(tmp_path / "ref.yaml", "abstraction: {name: x, source: {abstraction: nothere}, "
                   "steps: [{features: {a: 1}}]}\n")
    with pytest.raises(SpecError, match="nothere"):
        load_abstraction_spec(p)
    p = write_yaml(tmp_path / "col.yaml", "abstraction: {name: x, source: {experience: n, collect: no.yaml}, "
                   "steps: [{features: {a: 1}}]}\n")
    with pytest.raises(SpecError, match="collect"):
        load_abstraction_spec(p)


def test_cycle_and_modes_on_abstract_rows(tmp_path) -> None:
    write_yaml(tmp_path / "a.yaml", "abstraction: {name: a, source: {abstraction: b}, steps: [{features: {x: 1}}]}\n")
    write_yaml(tmp_path / "b.yaml", "abstraction: {name: b, source: {abstraction: a}, steps: [{features: {x: 1}}]}\n")
    with pytest.raises(SpecError, match="cycle"):
        load_chain(tmp_path / "a.yaml")
    write_yaml(tmp_path / "nav.yaml", NAV_ABSTRACTION)
    write_yaml(tmp_path / "c.yaml", "abstraction: {name: c, source: {abstraction: nav}, "
               "steps: [{join: {mode: grip}}, {features: {x: 1}}]}\n")
    with pytest.raises(SpecError, match="child modes"):
        compile_chain(load_chain(tmp_path / "c.yaml"), "raw")


def test_no_features_is_an_error(tmp_path) -> None:
    p = write_yaml(tmp_path / "nf.yaml", "abstraction: {name: x, source: {experience: n}, steps: [{filter: true}]}\n")
    with pytest.raises(SpecError, match="features"):
        load_abstraction_spec(p)
