"""The abstraction engine on plain experience records: features, filters, automaton
transformations, chains and input conversion."""

from __future__ import annotations

import math

import pytest

from roll_cli.abstraction import compile_chain, load_chain, parse_abstraction, row_from_experience
from roll_cli.core.enums import TaskStatus
from roll_cli.core.errors import EvaluationError, SpecError
from roll_cli.core.geometry import Pose
from roll_cli.spec import load_yaml_text, validate
from tests.abstraction.factories import NAV_ABSTRACTION, nav, place, write_yaml


def _spec(text: str, file: str = "a.yaml"):
    doc = load_yaml_text(text, file)
    validate(doc, "abstraction", file)
    return parse_abstraction(doc, file)


def _rows(exps):
    """Source rows from a flat list of experiences (children linked by parent_key)."""
    by_parent: dict[int | None, list] = {}
    for e in exps:
        by_parent.setdefault(e.parent_key, []).append(e)

    def build(e):
        kids = [build(c) for c in by_parent.get(e.key, [])]
        return row_from_experience(e, id=e.key, run_id=1, plan="p", children=kids)

    return [build(e) for e in by_parent.get(None, [])]


def test_navigation_features_filter_and_skip() -> None:
    a = compile_chain([_spec(NAV_ABSTRACTION)], "raw1")
    s, g = Pose(0, 0, 0, 0), Pose(3, 4, 0, 1.0)
    exps = [nav(1, s, g, True), nav(2, s, g, outcome=TaskStatus.FAILED), nav(3, s, g, cut_off=True)]
    res = a.apply(_rows(exps))
    assert res.seen == 3 and len(res.rows) == 1
    assert res.filtered == 2  # the failed one and the cut-off (cancelled) one
    row = res.rows[0]
    assert row.source_id == 1
    f = row.features
    assert f["distance"] == pytest.approx(5.0)
    assert f["turn"] == pytest.approx(math.atan2(4, 3))
    assert f["carrying"] == 1
    assert f["duration"] == pytest.approx(exps[0].t_end - exps[0].t_begin)
    assert f["mean_speed"] == pytest.approx(0.5)  # samples 0, 0.5, 1.0
    assert f["speed_area"] == pytest.approx(1.0)  # trapezoid over t = 0, 1, 2
    assert f["plan"] == "p"


def test_failing_expression_skips_the_row_not_the_batch() -> None:
    a = compile_chain([_spec(NAV_ABSTRACTION.replace('- filter: "outcome == \'succeeded\'"', "- filter: true"))],
                      "raw1")
    s, g = Pose(0, 0), Pose(1, 0)
    res = a.apply(_rows([nav(1, s, g), nav(2, s, g, cut_off=True)]))
    assert len(res.rows) == 1 and res.skipped == 1
    assert "experience 2" in res.errors[0]


def test_combine_split_join_and_counts() -> None:
    exps = place(10, Pose(0, 0), Pose(1, 0), [False, False, True]) + place(20, Pose(0, 0), Pose(0.5, 0.5), [True])
    spec = _spec("""
abstraction:
  name: episodes
  source: {experience: place}
  steps:
    - split: {mode: grip, when: "outcome == 'succeeded'", into: [grip_ok, grip_failed]}
    - features:
        failed_grips: "len(each('grip_failed', 'id'))"
        ok_grips: "len(each('grip_ok', 'id'))"
    - combine: {modes: [grip_ok, grip_failed, release], into: manipulation}
    - features:
        steps: "len(each('manipulation', 'id'))"
        failures: "count(each('manipulation', 'outcome'), 'failed')"
        manip_time: "sum(each('manipulation', 'duration'))"
        first_kind: "each('manipulation', 'automaton')[0]"
""")
    a = compile_chain([spec], "raw")
    rows = {r.source_id: r.features for r in a.apply(_rows(exps)).rows}
    assert rows[10] == {"failed_grips": 2, "ok_grips": 1, "steps": 4, "failures": 2, "manip_time": 7.0,
                        "first_kind": "place/grip"}
    assert rows[20]["failed_grips"] == 0 and rows[20]["steps"] == 2


def test_join_each_gives_one_row_per_child_with_parent_data() -> None:
    exps = place(10, Pose(0, 0), Pose(1, 0), [False, True], arm="right") + place(20, Pose(0, 0), Pose(0, 2), [])
    spec = _spec("""
abstraction:
  name: grips
  source: {experience: place}
  inputs: {robot: robot@begin, object: object@begin, arm: parent/used-arm@end}
  steps:
    - join: {mode: grip}
    - features:
        ok: "outcome == 'succeeded'"
        reach: "distance(robot, object)"
        right: "arm == 'right'"
        occ: occurrence
""")
    res = compile_chain([spec], "raw").apply(_rows(exps))
    assert [r.source_id for r in res.rows] == [11, 12]  # the grips' own ids
    assert [r.features["ok"] for r in res.rows] == [False, True]
    assert [r.features["occ"] for r in res.rows] == [0, 1]
    assert all(r.features["right"] and r.features["reach"] == pytest.approx(1.0) for r in res.rows)
    assert res.filtered == 1  # the place without any grip

    last = _spec(spec_text := """
abstraction:
  name: last_grip
  source: {experience: place}
  steps:
    - join: {mode: grip, take: last}
    - features: {last_ok: "col('grip/outcome') == 'succeeded'", n: "len(each('grip', 'id'))"}
""")
    assert spec_text
    rows = compile_chain([last], "raw").apply(_rows(exps)).rows
    assert [(r.source_id, r.features["last_ok"], r.features["n"]) for r in rows] == [(10, True, 2)]


def test_two_level_chain_and_input_conversion(tmp_path) -> None:
    base = write_yaml(tmp_path / "abstract" / "nav.yaml", NAV_ABSTRACTION)
    top = write_yaml(tmp_path / "abstract" / "nav_far.yaml", """
abstraction:
  name: nav_far
  source: {abstraction: nav}
  steps:
    - filter: "distance > 2"
    - features:
        distance: distance
        per_metre: "duration / distance"
        load: "carrying * distance"
""")
    chain = load_chain(top)
    assert [s.name for s in chain] == ["nav", "nav_far"] and chain[1].source.file.resolve() == base.resolve()
    a = compile_chain(chain, "raw1")
    assert a.lineage[0] == "raw1" and len(a.lineage) == 3 and a.parent is not None
    s = Pose(0, 0)
    exps = [nav(1, s, Pose(1, 0)), nav(2, s, Pose(4, 0), True), nav(3, s, Pose(0, 3))]
    level1 = a.parent.apply(_rows(exps))
    level2 = a.apply(a.parent.source_rows((r.source_id, r.features, r.collected_at) for r in level1.rows))
    assert [r.source_id for r in level2.rows] == [2, 3]
    assert level2.rows[0].features["load"] == pytest.approx(4.0)

    conv = a.conversion(["start", "goal", "carrying"], ["distance", "load"])
    assert conv.features({"start": s, "goal": Pose(4, 0), "carrying": True}) == {
        "distance": pytest.approx(4.0), "load": pytest.approx(4.0)}
    # the raw columns of a row give the same arguments back
    cols = _rows([exps[1]])[0].columns
    assert conv.features(conv.args_from_columns(cols)) == {k: pytest.approx(v) for k, v in
                                                          {"distance": 4.0, "load": 4.0}.items()}
    with pytest.raises(EvaluationError):
        conv.features({"start": s, "goal": "nowhere", "carrying": True})


def test_conversion_refuses_what_a_call_cannot_supply(tmp_path) -> None:
    a = compile_chain([_spec(NAV_ABSTRACTION)], "raw1")
    with pytest.raises(SpecError, match="not an input"):
        a.conversion(["start", "destination"], ["distance"])
    with pytest.raises(SpecError, match="not a parameter"):
        a.conversion(["start"], ["distance"])
    with pytest.raises(SpecError, match="duration.*needs .t_(begin|end)"):
        a.conversion(["start", "goal"], ["duration"])
    with pytest.raises(SpecError, match="not a feature"):
        a.conversion(["start", "goal"], ["nope"])


def test_spec_version_is_content_and_source() -> None:
    a1 = compile_chain([_spec(NAV_ABSTRACTION)], "raw1")
    a2 = compile_chain([_spec(NAV_ABSTRACTION)], "raw1")
    a3 = compile_chain([_spec(NAV_ABSTRACTION)], "raw2")
    a4 = compile_chain([_spec(NAV_ABSTRACTION.replace("t_end - t_begin", "t_end - t_begin + 0"))], "raw1")
    assert a1.content_hash == a2.content_hash
    assert len({a1.content_hash, a3.content_hash, a4.content_hash}) == 3
