"""``roll abstract`` and ``roll learn`` on a real store (SQLite file and PostgreSQL):
incremental abstraction, version separation, models through the store, learned functions
that pick up new versions, and a plan that calls a learned function mid-run."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest

from roll_cli.core.errors import LearningError, SpecError
from roll_cli.core.geometry import Pose
from roll_cli.expr import Function
from roll_cli.learning import ModelRefused, predict_rows
from roll_cli.stages.abstract import abstract, compile_on_store, stored_rows
from roll_cli.stages.learn import learn, learned_functions_on_store, model_for, problem_on_store
from roll_cli.store import open_store
from tests.abstraction.factories import (
    NAV_ABSTRACTION,
    NAV_LEARNING,
    nav,
    place,
    random_navs,
    write_run,
    write_yaml,
)

FAR = """\
abstraction:
  name: nav_far
  source: {abstraction: nav}
  steps:
    - filter: "distance > 1.5"
    - features: {distance: distance, turn: turn, carrying: carrying, duration: duration, plan: plan}
"""


@pytest.fixture
def specs(tmp_path: Path) -> Path:
    write_yaml(tmp_path / "abstract" / "nav.yaml", NAV_ABSTRACTION)
    write_yaml(tmp_path / "abstract" / "nav_far.yaml", FAR)
    write_yaml(tmp_path / "learn" / "nav_time.yaml", NAV_LEARNING)
    write_yaml(tmp_path / "learn" / "far_time.yaml", NAV_LEARNING.replace("name: nav_time", "name: far_time")
               .replace("experience: nav", "experience: nav_far"))
    return tmp_path


def test_incremental_two_level_chain(store_url: str, specs: Path) -> None:
    with open_store(store_url) as st:
        write_run(st, random_navs(8, seed=1), plan="set-the-table")
    r1 = abstract(specs / "abstract" / "nav_far.yaml", store_url)
    base = r1.below[0]
    assert (base.name, base.processed, base.written) == ("nav", 8, 8)
    assert r1.processed == 8 and r1.written == r1.total == 8 - r1.filtered
    again = abstract(specs / "abstract" / "nav_far.yaml", store_url)
    assert again.processed == 0 and again.below[0].processed == 0 and again.total == r1.total

    with open_store(store_url) as st:
        ids = write_run(st, [*random_navs(3, seed=2, key0=1), nav(4, Pose(0, 0), Pose(5, 0), cut_off=True),
                             nav(5, Pose(0, 0), Pose(5, 0), outcome="failed")], plan="random-navigation")
    r2 = abstract(specs / "abstract" / "nav_far.yaml", store_url)
    assert r2.below[0].processed == 5 and r2.below[0].written == 3 and r2.below[0].filtered == 2
    assert r2.below[0].watermark == max(ids)
    assert r2.total == r1.total + r2.written
    with open_store(store_url) as st:
        a = compile_on_store(st, specs / "abstract" / "nav_far.yaml")
        rows = stored_rows(st, a)
    assert {f["plan"] for _, f, _ in rows} <= {"set-the-table", "random-navigation"}
    assert all(f["distance"] > 1.5 for _, f, _ in rows)
    assert all(at is not None for _, _, at in rows)
    # each version is registered with its lineage
    import sqlalchemy as sa

    with open_store(store_url) as st, st.engine.connect() as conn:
        text = conn.execute(sa.text("select text from specs where kind = 'abstraction' and content_hash = :h"),
                            {"h": r2.content_hash}).scalar()
    assert text and f"# lineage: {' '.join(r2.lineage)}" in text and "name: nav_far" in text


def test_spec_versions_never_mix(store_url: str, specs: Path) -> None:
    with open_store(store_url) as st:
        write_run(st, random_navs(6, seed=3))
    old = abstract(specs / "abstract" / "nav.yaml", store_url)
    write_yaml(specs / "abstract" / "nav.yaml", NAV_ABSTRACTION.replace("t_end - t_begin", "(t_end - t_begin) * 2"))
    new = abstract(specs / "abstract" / "nav.yaml", store_url)
    assert new.content_hash != old.content_hash
    assert new.processed == 6 and new.total == 6 and old.total == 6  # the new version starts from scratch
    with open_store(store_url) as st:
        a = compile_on_store(st, specs / "abstract" / "nav.yaml")
        durations_new = sorted(f["duration"] for _, f, _ in stored_rows(st, a))
        old_rows = st.abstract_rows("nav", old.content_hash)
    assert durations_new == pytest.approx(sorted(2 * r.features["duration"] for r in old_rows))
    # a new raw spec version is a new abstraction version too (unpinned source: the newest)
    with open_store(store_url) as st:
        write_run(st, random_navs(2, seed=4, spec_hash="nav-spec-v2"), spec=("navigation-time", "nav-spec-v2"))
    v2 = abstract(specs / "abstract" / "nav.yaml", store_url)
    assert v2.source_hash == "nav-spec-v2" and v2.content_hash != new.content_hash and v2.total == 2


def test_learn_round_trip_and_learned_function(store_url: str, specs: Path) -> None:
    lp = specs / "learn" / "nav_time.yaml"
    with pytest.raises(LearningError, match="at least 10 training rows"):
        learn(lp, store_url)  # an empty store: too little data
    with open_store(store_url) as st:
        write_run(st, random_navs(40, seed=5))
        fns = learned_functions_on_store(st, [lp], {"programmed": Function(lambda s, g: 42.0, 2, 2)})
        f = fns["nav_time"]
        args = (Pose(0, 0), Pose(2, 1), True)
        assert f.fn(None, *args) == 42.0  # before any model: the programmed fallback
        r1 = learn(lp, store_url)
        assert r1.version == 1 and r1.n_rows == 40 and set(r1.metrics) >= {"mae", "rmse"}
        j = r1.to_json()
        assert j["training_rows"] == 40 and j["cv_mae"] == pytest.approx(r1.metrics["mae"], abs=1e-4)
        p1 = f.fn(None, *args)
        assert f.fn.last_version == 1 and p1 != 42.0

        row = st.latest_model("nav_time")
        assert row.spec_hash == r1.spec_hash and len(row.trained_on) == 40 and row.meta["target"] == "duration"
        problem, _ = problem_on_store(st, lp)
        version, model = model_for(st, problem)
        assert version == 1 and model.predict([[2.23606797749979, 0.4636476090008061, 1.0]])[0] == pytest.approx(p1)

        write_run(st, random_navs(40, seed=6, key0=100))
        r2 = learn(lp, store_url)
        assert r2.version == 2 and r2.n_rows == 80 and r2.abstraction.written == 40
        f.fn(None, *args)
        assert f.fn.last_version == 2  # the running function uses the new model at once

        raw = st.experiences("navigation", with_children=False)[:5]
        from roll_cli.abstraction import row_from_stored

        preds = predict_rows(problem, model_for(st, problem)[1], [row_from_stored(e).columns for e in raw])
        assert len(preds) == 5 and all(p > 0 for p in preds)


def test_model_store_refuses_untrusted(store_url: str, specs: Path) -> None:
    import fractions

    from roll_cli.learning import dump_model, make_learner

    with open_store(store_url) as st:
        problem, _ = problem_on_store(st, specs / "learn" / "nav_time.yaml")
        est = make_learner("sklearn.tree.DecisionTreeRegressor", {}).fit([[0, 0, 0], [1, 1, 1]], [0, 1])
        est.extra_ = fractions.Fraction(1, 2)
        st.save_model(problem.name, problem.content_hash, dump_model(est), {}, [], {"code_hash": problem.code_hash})
        with pytest.raises(ModelRefused, match="untrusted"):
            model_for(st, problem)


def test_two_problems_share_one_chain(tmp_path: Path, store_url: str, specs: Path) -> None:
    with open_store(store_url) as st:
        write_run(st, random_navs(30, seed=7))
    far = learn(specs / "learn" / "far_time.yaml", store_url)
    near = learn(specs / "learn" / "nav_time.yaml", store_url)
    assert far.abstraction.below[0].content_hash == near.abstraction.content_hash
    assert far.n_rows < near.n_rows == 30


def test_shipped_specs_end_to_end(tmp_path: Path) -> None:
    """specs/abstract/navigation.yaml pins specs/navigation_time.yaml; specs/learn/* train."""
    url = f"sqlite:///{tmp_path / 'roll.db'}"
    nav_hash = hashlib.sha256(Path("specs/navigation_time.yaml").read_bytes()).hexdigest()
    place_hash = hashlib.sha256(Path("specs/place.yaml").read_bytes()).hexdigest()
    with open_store(url) as st:
        write_run(st, random_navs(30, seed=9, spec_hash=nav_hash), spec=("navigation-time", nav_hash))
        places = []
        import random

        rnd = random.Random(3)
        for i in range(30):
            robot = Pose(0, 0, 0, rnd.uniform(-3, 3))
            obj = Pose(rnd.uniform(0.2, 1.5), rnd.uniform(-1, 1))
            reach_ok = ((obj.x ** 2 + obj.y ** 2) ** 0.5) < 0.9
            places += place(1000 + 10 * i, robot, obj, [reach_ok] if reach_ok else [False, False],
                            spec_hash=place_hash)
        write_run(st, places, spec=("place", place_hash))
    r = learn("specs/learn/navigation_time.yaml", url)
    assert r.n_rows == 30 and r.abstraction.source_hash == nav_hash
    g = learn("specs/learn/grip_success.yaml", url)
    assert g.kind == "classification" and g.n_rows > 30 and 0.5 <= g.metrics["accuracy"] <= 1.0
    with open_store(url) as st:
        fns = learned_functions_on_store(st, ["specs/learn/grip_success.yaml"], {})
        near = fns["grip_success"].fn(None, Pose(0, 0), Pose(0.3, 0.1))
        far = fns["grip_success"].fn(None, Pose(0, 0), Pose(2.5, 0.1))
    assert 0.0 <= far < near <= 1.0


def test_bad_specs_are_spec_errors(tmp_path: Path, specs: Path) -> None:
    url = f"sqlite:///{tmp_path / 'roll.db'}"
    write_yaml(specs / "learn" / "bad.yaml", NAV_LEARNING.replace("[distance, turn, carrying]", "[distance, speed]"))
    with pytest.raises(SpecError, match="'speed' is not a feature"):
        learn(specs / "learn" / "bad.yaml", url)
    write_yaml(specs / "learn" / "bad2.yaml", NAV_LEARNING.replace("target: duration", "target: nope"))
    with pytest.raises(SpecError, match="target 'nope'"):
        learn(specs / "learn" / "bad2.yaml", url)


PLAN = """\
plans:
  go:
    params: [goal]
    body:
      - let: {eta: "nav_time(fluent('robot'), goal, fluent('carrying'))"}
      - navigate: {goal: goal}
      - return: eta
"""


def test_plan_calls_learned_function_mid_run(tmp_path: Path, specs: Path) -> None:
    """A plan run by the interpreter in the toy world calls the learned function: first the
    world's programmed default, then, after training, the new model without a restart; a
    problem without fallback fails the task with ``no-model``."""
    from roll_cli.plan import Interpreter, load_library
    from roll_cli.world.toy import ToyWorld

    url = f"sqlite:///{tmp_path / 'roll.db'}"
    lp = write_yaml(specs / "learn" / "nav_time.yaml",
                    NAV_LEARNING.replace("programmed(start, goal)", "programmed_navigation_time(start, goal)"))
    plan_file = write_yaml(tmp_path / "plan.yaml", PLAN)
    world = ToyWorld()
    goal = Pose(3.0, 4.0)
    with open_store(url) as st:
        fns = learned_functions_on_store(st, [lp], world.functions())
        lib = load_library(plan_file, primitives=world.primitives(), functions=tuple({**world.functions(), **fns}))
        interp = Interpreter(lib, world, functions=fns)
        first = interp.run("go", {"goal": goal}, seed=0)
        assert str(first.status) == "succeeded" and first.result == pytest.approx(5.0)  # distance / speed 1.0

        write_run(st, random_navs(40, seed=11))
        learn(lp, url)
        second = interp.run("go", {"goal": goal}, seed=0)
        problem, _ = problem_on_store(st, lp)
        _, model = model_for(st, problem)
        assert second.result == pytest.approx(model.predict([[5.0, abs(__import__("math").atan2(4, 3)), 0.0]])[0])
        assert second.result != pytest.approx(5.0)

        bare = write_yaml(specs / "learn" / "bare.yaml",
                          NAV_LEARNING.replace("name: nav_time", "name: bare").replace(
                              '  fallback: "programmed(start, goal)"\n', ""))
        fns2 = learned_functions_on_store(st, [bare], world.functions())
        interp2 = Interpreter(lib, world, functions=fns2)
        failed = interp2.run("go", {"goal": goal}, seed=0)
    assert str(failed.status) == "failed" and failed.failure_class == "no-model"


def test_every_shipped_learning_spec_checks_without_a_store() -> None:
    from roll_cli.abstraction import check_abstraction
    from roll_cli.stages.learn import check_learning_spec

    for p in sorted(Path("specs/abstract").glob("*.yaml")):
        assert check_abstraction(p).feature_names
    for p in sorted(Path("specs/learn").glob("*.yaml")):
        problem = check_learning_spec(p)
        assert problem.conversion.params == problem.spec.params


def test_shipped_grip_context_on_a_real_place_collect(tmp_path: Path) -> None:
    """specs/abstract/grip_context.yaml reads what specs/place.yaml records: a real collect
    of plans/cook_pasta.yaml in the kitchen gives one row per grip, none skipped."""
    from roll_cli.stages.run import collect

    url = f"sqlite:///{tmp_path / 'roll.db'}"
    res = collect(["specs/place.yaml"], "plans/cook_pasta.yaml", url)
    grips = res.counts()["place/grip"]["activations"]
    assert grips >= 1
    r = abstract("specs/abstract/grip_context.yaml", url)
    assert (r.processed, r.skipped, r.errors) == (res.counts()["place"]["activations"], 0, ())
    assert r.written == r.total == grips
    with open_store(url) as st:
        rows = stored_rows(st, compile_on_store(st, "specs/abstract/grip_context.yaml"))
    # place-object grips light objects with the right hand (plans/library.yaml)
    assert {f["left_arm"] for _, f, _ in rows} == {0}
    assert all(f["reach"] > 0 and f["grip_time"] > 0 for _, f, _ in rows)
    top = abstract("specs/abstract/grip_success.yaml", url)
    assert top.total == top.written > 0 and top.skipped == 0


KNN = NAV_LEARNING.replace("{class: sklearn.tree.DecisionTreeRegressor, params: {random_state: 0, min_samples_leaf: 2}}",
                           "{class: sklearn.neighbors.KNeighborsRegressor, params: {n_neighbors: 25}}")


def _model_count(url: str) -> int:
    import sqlalchemy as sa

    with open_store(url) as st, st.engine.connect() as conn:
        return int(conn.execute(sa.text("select count(*) from models")).scalar() or 0)


def test_estimator_errors_are_learning_errors(store_url: str, specs: Path) -> None:
    """More neighbours than the cross-validation folds have rows: the estimator's own
    ValueError becomes a LearningError naming the spec and the learner; nothing stored."""
    assert "KNeighborsRegressor" in KNN
    lp = write_yaml(specs / "learn" / "knn.yaml", KNN)
    with open_store(store_url) as st:
        write_run(st, random_navs(28, seed=12))
    with pytest.raises(LearningError, match=r"KNeighborsRegressor failed while 5-fold cross-validation "
                                            r"\(28 rows\).*n_neighbors") as e:
        learn(lp, store_url)
    assert e.value.file == str(lp) and e.value.line == 7
    assert _model_count(store_url) == 0


def test_cli_learn_estimator_error_exits_2(tmp_path: Path, specs: Path) -> None:
    from typer.testing import CliRunner

    from roll_cli.cli.app import app

    db = tmp_path / "roll.db"
    with open_store(str(db)) as st:
        write_run(st, random_navs(28, seed=12))
    lp = write_yaml(specs / "learn" / "knn.yaml", KNN)
    res = CliRunner().invoke(app, ["learn", "--spec", str(lp), "--store", str(db)])
    assert res.exit_code == 2, res.output
    assert "Traceback" not in res.output and f"{lp}:7:" in res.output and "n_neighbors" in res.output
    assert _model_count(str(db)) == 0


@pytest.mark.parametrize("learner", ["sklearn.ensemble.HistGradientBoostingRegressor"])
def test_models_that_would_be_refused_are_never_stored(store_url: str, specs: Path, learner: str) -> None:
    # categorical features make its model hold a functools.partial, outside the trust list
    params = "{max_iter: 20, random_state: 0, categorical_features: [2]}"
    lp = write_yaml(specs / "learn" / "nav_time.yaml", NAV_LEARNING.replace(
        "{class: sklearn.tree.DecisionTreeRegressor, params: {random_state: 0, min_samples_leaf: 2}}",
        f"{{class: {learner}, params: {params}}}"))
    with open_store(store_url) as st:
        write_run(st, random_navs(30, seed=13))
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # MLP: did not converge in 20 iterations
        with pytest.raises(LearningError, match=rf"learner {learner} makes models that roll would refuse.*"
                                                r"untrusted types: \S") as e:
            learn(lp, store_url)
    assert e.value.file == str(lp)
    assert _model_count(store_url) == 0
    with open_store(store_url) as st:
        assert st.model_versions("nav_time") == []
        import sqlalchemy as sa

        with st.engine.connect() as conn:
            n = conn.execute(sa.text("select count(*) from specs where kind = 'learning'")).scalar()
    assert n == 0


@pytest.mark.parametrize("change", [("distance(start, goal)", "__import__('os')"),
                                    ("distance(start, goal)", "distance(start, nosuchname)")])
def test_failed_abstract_and_learn_leave_no_new_store(tmp_path: Path, specs: Path, change: tuple[str, str]) -> None:
    write_yaml(specs / "abstract" / "nav.yaml", NAV_ABSTRACTION.replace(*change))
    for stage, spec in ((abstract, specs / "abstract" / "nav.yaml"), (learn, specs / "learn" / "nav_time.yaml")):
        db = tmp_path / "fresh" / f"{stage.__name__}.db"
        with pytest.raises(SpecError, match=change[1].split("(")[0]):
            stage(spec, str(db))
        assert not db.exists()
        assert not db.parent.exists() or not any(db.parent.iterdir())


def test_learn_without_data_on_a_new_store_leaves_no_file(tmp_path: Path, specs: Path) -> None:
    db = tmp_path / "new.db"
    with pytest.raises(LearningError, match="at least 10 training rows"):
        learn(specs / "learn" / "nav_time.yaml", str(db))
    assert not db.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["abstract", "learn"]


#: ``go`` of PLAN, called twice by one plan.
TOUR = PLAN + """\
  tour:
    params: [a, b]
    body:
      - go: {goal: a}
        label: first
        bind: eta1
      - go: {goal: b}
        label: second
        bind: eta2
      - return: "[eta1, eta2]"
"""


def test_one_run_uses_the_model_trained_while_it_runs(tmp_path: Path, specs: Path) -> None:
    """Within a single run: the first call gets the programmed fallback; a model that
    ``roll learn`` stores while the robot drives (here: when the first trip ends) is used
    by the very next call of the same run, without a restart."""
    from roll_cli.learning import LearnedFunction
    from roll_cli.plan import Interpreter, PlanListener, load_library
    from roll_cli.world.toy import ToyWorld

    url = f"sqlite:///{tmp_path / 'roll.db'}"
    lp = write_yaml(specs / "learn" / "nav_time.yaml",
                    NAV_LEARNING.replace("programmed(start, goal)", "programmed_navigation_time(start, goal)"))
    plan_file = write_yaml(tmp_path / "tour.yaml", TOUR)
    world = ToyWorld()
    with open_store(url) as st:
        fns = learned_functions_on_store(st, [lp], world.functions())
        impl = fns["nav_time"].fn
        assert isinstance(impl, LearnedFunction)
        versions: list[int | None] = []

        class TrainWhenFirstTripEnds(PlanListener):
            def on_task_end(self, event) -> None:  # type: ignore[no-untyped-def]
                if event.task.label in ("first", "second"):
                    versions.append(impl.last_version)
                if event.task.label == "first":
                    write_run(st, random_navs(40, seed=11))
                    learn(lp, url)

        lib = load_library(plan_file, primitives=world.primitives(), functions=tuple({**world.functions(), **fns}))
        summary = Interpreter(lib, world, listeners=[TrainWhenFirstTripEnds()], functions=fns).run(
            "tour", {"a": Pose(3.0, 4.0), "b": Pose(0.0, 0.0)}, seed=0)
    assert summary.listener_errors == () and str(summary.status) == "succeeded"
    assert versions == [None, 1]                         # fallback, then the model of this run's own training
    eta1, eta2 = summary.result
    assert eta1 == pytest.approx(5.0)                    # programmed: distance / speed
    assert eta2 != pytest.approx(5.0)


def test_behaviour_model_conditioned_on_a_learned_classifier(tmp_path: Path) -> None:
    """A PHHA's conditional table of grip success, given the probability the learned
    ``grip_success`` classifier predicts (issue 8): a behaviour-model spec names the
    learning spec, its condition calls the learned function on each grip's begin data."""
    import random

    from roll_cli.stages.model import learn_model

    url = f"sqlite:///{tmp_path / 'roll.db'}"
    place_hash = hashlib.sha256(Path("specs/place.yaml").read_bytes()).hexdigest()
    rnd = random.Random(5)
    places = []
    for i in range(80):
        robot = Pose(0, 0, 0, rnd.uniform(-3, 3))
        obj = Pose(rnd.uniform(0.2, 1.6), rnd.uniform(-1, 1))
        ok = ((obj.x ** 2 + obj.y ** 2) ** 0.5) < 0.9
        places += place(1000 + 10 * i, robot, obj, [ok] if ok else [False, False], spec_hash=place_hash)
    with open_store(url) as st:
        write_run(st, places, spec=("place", place_hash))
    learn("specs/learn/grip_success.yaml", url)
    spec = tmp_path / "grip_given_p.yaml"
    spec.write_text(f"""behaviour-model:
  automaton: place
  learned: [{Path('specs/learn/grip_success.yaml').resolve()}]
  conditions:
    - node: place/grip
      given: "grip_success(begin('robot'), begin('object'))"
      bins: [0, 0.5, 1.0]
""", encoding="utf-8")
    model = learn_model(None, url, model_spec=spec).model
    (cond,) = model["conditions"]
    rows = {r["bin"]: r for r in cond["rows"]}
    assert cond["evaluation_errors"] == 0
    assert sum(r["n"] for r in rows.values()) == model["nodes"]["place/grip"]["n"]
    low, high = rows["[0, 0.5)"], rows["[0.5, 1]"]
    assert low["n"] > 10 and high["n"] > 10
    assert high["failure_rate"] < 0.2 < 0.8 < low["failure_rate"]   # the classifier separates them
    # without the learned spec the condition names an unknown function, before any store work
    bad = tmp_path / "bad.yaml"
    bad.write_text(spec.read_text().replace("  learned:", "  # learned:"), encoding="utf-8")
    with pytest.raises(SpecError, match="grip_success"):
        learn_model(None, url, model_spec=bad)
