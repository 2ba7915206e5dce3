"""Learned functions on a real store (SQLite file and PostgreSQL) follow the registry:
a plain reference serves the pinned version if there is one, else the newest; ``@pinned``,
``@newest`` and ``@N`` choose; what cannot be served is refused before any run, in one
line naming the problem; a pin or an unpin is seen by the next warm call, which asks the
store nothing else while nothing changed."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
import sqlalchemy as sa

from roll_cli.core.errors import SpecError
from roll_cli.core.geometry import Pose
from roll_cli.learning import LearnedFunction
from roll_cli.learning.functions import NoModelError, learned_choices, models_used
from roll_cli.stages.learn import learn, learned_functions_on_store, model_for, problem_on_store
from roll_cli.store import open_store
from tests.abstraction.factories import random_navs, write_run, write_yaml
from tests.models.common import LEARNING, train_versions, write_specs

S, G = Pose(0.0, 0.0), Pose(3.0, 4.0)


def _impl(store: Any, ref: str | Path) -> LearnedFunction:
    from roll_cli.world.toy import ToyWorld

    f = learned_functions_on_store(store, [ref], ToyWorld().functions())["nav_time"].fn
    assert isinstance(f, LearnedFunction)
    return f


def test_plain_reference_serves_the_pin_else_the_newest(store_url: str, tmp_path: Path) -> None:
    spec = write_specs(tmp_path)
    train_versions(store_url, spec, 3)
    with open_store(store_url) as st, open_store(store_url) as other:
        f = _impl(st, spec)
        f(None, S, G, False)
        assert f.last_version == 3
        other.pin_model("nav_time", 1)  # another handle (another process, e.g. `roll models pin`)
        f(None, S, G, False)
        assert f.last_version == 1  # the next call of the same function: no restart
        other.pin_model("nav_time", 2)
        f(None, S, G, False)
        f(None, S, G, False)
        assert f.last_version == 2
        other.unpin_model("nav_time")
        f(None, S, G, False)
        assert f.last_version == 3
        assert f.chosen_calls == {(3, "newest"): 2, (1, "pinned"): 1, (2, "pinned"): 2}
        assert f.calls == {3: 2, 1: 1, 2: 2}


def test_warm_calls_ask_nothing_while_the_pin_stays(store_url: str, tmp_path: Path) -> None:
    spec = write_specs(tmp_path)
    train_versions(store_url, spec, 2)
    with open_store(store_url) as st:
        st.pin_model("nav_time", 1)
        f = _impl(st, spec)
        first = f(None, S, G, False)
        seen: list[str] = []

        @sa.event.listens_for(st.engine, "before_cursor_execute")
        def _log(conn: Any, cursor: Any, statement: str, *args: Any) -> None:
            seen.append(statement)

        for _ in range(30):
            assert f(None, S, G, False) == first
        assert f.last_version == 1
        assert seen == []  # the token is asked on the probe connection; no pin or model query


@pytest.mark.parametrize("alias,version,chosen", [("@1", 1, "explicit"), ("@newest", 3, "newest"),
                                                  ("@pinned", 2, "pinned"), ("", 2, "pinned")])
def test_aliases_choose(store_url: str, tmp_path: Path, alias: str, version: int, chosen: str) -> None:
    spec = write_specs(tmp_path)
    train_versions(store_url, spec, 3)
    with open_store(store_url) as st:
        st.pin_model("nav_time", 2)
        before = learned_choices({"nav_time": learned_functions_on_store(st, [f"{spec}{alias}"])["nav_time"]})
        assert before == {}
        fns = learned_functions_on_store(st, [f"{spec}{alias}"])
        fns["nav_time"].fn(None, S, G, False)
        assert models_used({}, fns) == [{"function": "nav_time", "model": "nav_time", "version": version,
                                         "chosen": chosen, "calls": 1}]
        problem = problem_on_store(st, spec)[0]
        sel = {"@1": 1, "@newest": "newest", "@pinned": "pinned", "": None}[alias]
        assert model_for(st, problem, selector=sel)[0] == version


def test_what_cannot_be_served_is_refused_before_any_run(store_url: str, tmp_path: Path) -> None:
    spec = write_specs(tmp_path)
    train_versions(store_url, spec, 2)
    with open_store(store_url) as st:
        with pytest.raises(SpecError, match=r"learning problem 'nav_time' has no pinned version \(nav_time@pinned\); "
                                            r"pin one with roll models pin nav_time VERSION"):
            learned_functions_on_store(st, [f"{spec}@pinned"])
        with pytest.raises(SpecError, match="learning problem 'nav_time' has no model version 5"):
            learned_functions_on_store(st, [f"{spec}@5"])
        with pytest.raises(SpecError, match=r"expected @pinned, @newest or @N"):
            learned_functions_on_store(st, [f"{spec}@latest"])
        with pytest.raises(SpecError, match=r"expected @pinned, @newest or @N"):
            learned_functions_on_store(st, [f"{spec}@0"])
        # a plain reference before any pin is fine, and so is @newest
        assert learned_functions_on_store(st, [spec, ]) and learned_functions_on_store(st, [f"{spec}@newest"])


def test_a_version_of_other_learner_code_is_refused(store_url: str, tmp_path: Path) -> None:
    """v1 is trained from the spec; the spec's features then change (another code hash)
    and v2 is trained from the edit. The edited spec never serves v1: not as ``@1``, not
    pinned; its plain reference without a pin serves v2 (the newest of its code)."""
    spec = write_specs(tmp_path)
    train_versions(store_url, spec, 1)
    edited = write_yaml(tmp_path / "learn" / "nav_time.yaml",
                        LEARNING.replace("features: [distance, turn, carrying]", "features: [distance, carrying]"))
    with open_store(store_url) as st:
        write_run(st, random_navs(40, seed=5), seed=9)
    assert learn(edited, store_url).version == 2
    with open_store(store_url) as st:
        assert st.model_code_hash("nav_time", 1) != st.model_code_hash("nav_time", 2)
        with pytest.raises(SpecError, match=r"model 'nav_time' v1 \(explicit\) was trained from another version of "
                                            r"its learning spec or abstraction"):
            learned_functions_on_store(st, [f"{edited}@1"])
        f = _impl(st, edited)
        assert f.model()[0] == 2  # type: ignore[index]
        st.pin_model("nav_time", 1)
        for ref in (f"{edited}@pinned", edited):  # the pin is refused before any run, plain or not
            with pytest.raises(SpecError, match=r"v1 \(pinned\) was trained from another version"):
                learned_functions_on_store(st, [ref])
        with pytest.raises(NoModelError, match=r"v1 \(pinned\) was trained from another version"):
            f(None, S, G, False)  # pinned while it was in use: a call never answers from the other code's model


def test_plan_declared_aliases(tmp_path: Path) -> None:
    """``learned: [SPEC@ALIAS]`` in a plan file: the alias is kept with the spec, a bad one
    is one error at the plan's line, and a file whose name has an ``@`` stays a file."""
    from roll_cli.plan.parser import declared_learned, split_model_alias
    from roll_cli.stages.session import learning_refs_for, learning_specs_for

    spec = write_specs(tmp_path)
    at_file = write_yaml(tmp_path / "learn" / "a@b.yaml", LEARNING.replace("name: nav_time", "name: other")
                         .replace("function: nav_time(", "function: other("))
    plan = write_yaml(tmp_path / "p.yaml", "learned: [learn/nav_time.yaml@pinned, learn/a@b.yaml]\n"
                                           "plans:\n  p:\n    body:\n      - return: 1\n")
    assert declared_learned(plan) == ((spec.resolve(), "pinned"), (at_file.resolve(), None))
    assert learning_specs_for(plan) == [spec.resolve(), at_file.resolve()]
    assert learning_refs_for(plan, [f"{at_file}@3"]) == [(at_file, "3"), (spec.resolve(), "pinned")]
    assert split_model_alias("x/y.yaml@12") == ("x/y.yaml", "12") and split_model_alias("@3") == ("@3", None)
    bad = write_yaml(tmp_path / "bad.yaml", "plans:\n  p:\n    body:\n      - return: 1\n"
                                            "learned:\n  - learn/nav_time.yaml@latest\n")
    with pytest.raises(SpecError, match=r"model alias @'latest': expected @pinned, @newest or @N") as got:
        declared_learned(bad)
    assert got.value.file == str(bad.resolve()) and got.value.line == 6
