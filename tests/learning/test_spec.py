"""Learning-problem specs: schema, function signature, durations."""

from __future__ import annotations

import pytest

from roll_cli.core.errors import SpecError
from roll_cli.learning import Output, load_learning_spec
from roll_cli.learning.spec import parse_duration
from tests.abstraction.factories import NAV_LEARNING, write_yaml


def test_shipped_specs_parse() -> None:
    s = load_learning_spec("specs/learn/navigation_time.yaml")
    assert (s.function, s.params) == ("navigation_time", ("start", "goal", "carrying"))
    assert s.learner == "sklearn.tree.DecisionTreeRegressor" and s.target == "duration"
    g = load_learning_spec("specs/learn/grip_success.yaml")
    assert g.output is Output.PROBABILITY and g.learner.endswith("DecisionTreeClassifier")


def test_defaults_and_recency(tmp_path) -> None:
    text = NAV_LEARNING.replace("  learner: {class: sklearn.tree.DecisionTreeRegressor, params: "
                                "{random_state: 0, min_samples_leaf: 2}}\n", "  recency: {half-life: 2d}\n")
    s = load_learning_spec(write_yaml(tmp_path / "l.yaml", text))
    assert s.learner == "sklearn.tree.DecisionTreeRegressor" and s.half_life == 2 * 86400


@pytest.mark.parametrize("change, msg, line", [
    (("function: nav_time(start, goal, carrying)", "function: nav_time(start, start)"), "twice", 3),
    (("function: nav_time(start, goal, carrying)", "function: 'nav time'"), "schema", 3),
    (("target: duration", "target: distance"), "also listed", 6),
    (("class: sklearn.tree.DecisionTreeRegressor", "class: os.system"), "schema", 7),
    (("min-rows: 10", "min-rows: 1"), "schema", 9),
])
def test_bad_specs_name_file_and_line(tmp_path, change, msg, line) -> None:
    p = write_yaml(tmp_path / "l.yaml", NAV_LEARNING.replace(*change))
    with pytest.raises(SpecError, match=msg) as e:
        load_learning_spec(p)
    assert e.value.file == str(p) and e.value.line == line


def test_durations() -> None:
    assert parse_duration("90", file="f", line=1) == 90
    assert parse_duration("30min", file="f", line=1) == 1800
    assert parse_duration(3600, file="f", line=1) == 3600
    for bad in ("soon", "-1h", 0, True):
        with pytest.raises(SpecError):
            parse_duration(bad, file="f", line=1)
