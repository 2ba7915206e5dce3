"""The paper's learners (issue 17): neural networks, SVMs (scaled in a ``Pipeline``),
histogram gradient boosting, k nearest neighbours, Gaussian processes and random forests
train through ``roll learn``, are stored as skops bytes, load with the trusted loader and
predict inside a plan run by the interpreter (toy world, real SQLite store)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from typer.testing import CliRunner

from roll_cli.cli.app import app
from roll_cli.core.geometry import Pose
from roll_cli.stages.learn import learned_functions_on_store, model_for, problem_on_store
from roll_cli.store import open_store
from tests.abstraction.factories import NAV_ABSTRACTION, NAV_LEARNING, random_navs, write_run, write_yaml

runner = CliRunner()

SCALED = "[[scale, {class: sklearn.preprocessing.StandardScaler}], [model, %s]]"

#: (problem, learner block, expected class, classifier?)
LEARNERS = [
    ("mlp_r", "{class: sklearn.neural_network.MLPRegressor, params: {hidden_layer_sizes: [8], max_iter: 300, "
     "random_state: 0}}", "sklearn.neural_network._multilayer_perceptron.MLPRegressor", False),
    ("mlp_c", "{class: sklearn.neural_network.MLPClassifier, params: {hidden_layer_sizes: [8], max_iter: 300, "
     "random_state: 0}}", "sklearn.neural_network._multilayer_perceptron.MLPClassifier", True),
    ("svr", "{class: sklearn.pipeline.Pipeline, params: {steps: %s}}" % (SCALED % "{class: sklearn.svm.SVR, "
                                                                        "params: {C: 10.0}}"),
     "sklearn.pipeline.Pipeline", False),
    ("svc", "{class: sklearn.pipeline.Pipeline, params: {steps: %s}}" % (SCALED % "{class: sklearn.svm.SVC}"),
     "sklearn.pipeline.Pipeline", True),
    ("hgb", "{class: sklearn.ensemble.HistGradientBoostingRegressor, params: {max_iter: 20, random_state: 0}}",
     "sklearn.ensemble._hist_gradient_boosting.gradient_boosting.HistGradientBoostingRegressor", False),
    ("knn", "{class: sklearn.neighbors.KNeighborsRegressor, params: {n_neighbors: 3}}",
     "sklearn.neighbors._regression.KNeighborsRegressor", False),
    ("gpr", "{class: sklearn.gaussian_process.GaussianProcessRegressor, params: {normalize_y: true, kernel: "
     "{class: sklearn.gaussian_process.kernels.Sum, params: {k1: {class: sklearn.gaussian_process.kernels.RBF},"
     " k2: {class: sklearn.gaussian_process.kernels.WhiteKernel}}}}}",
     "sklearn.gaussian_process._gpr.GaussianProcessRegressor", False),
    ("gpr_default", "{class: sklearn.gaussian_process.GaussianProcessRegressor, params: {normalize_y: true}}",
     "sklearn.gaussian_process._gpr.GaussianProcessRegressor", False),
    ("forest", "{class: sklearn.ensemble.RandomForestRegressor, params: {n_estimators: 10, random_state: 0}}",
     "sklearn.ensemble._forest.RandomForestRegressor", False),
]

#: A plan that asks the learned function before it drives.
PLAN = """\
plans:
  go:
    params: [goal]
    body:
      - let: {eta: "%s"}
      - navigate: {goal: goal}
      - return: eta
"""


def _spec(specs: Path, name: str, learner: str, classifier: bool) -> Path:
    text = NAV_LEARNING.replace("name: nav_time", f"name: {name}").replace("function: nav_time(", f"function: {name}(").replace(
        "learner: {class: sklearn.tree.DecisionTreeRegressor, params: {random_state: 0, min_samples_leaf: 2}}",
        f"learner: {learner}").replace("programmed(start, goal)", "programmed_navigation_time(start, goal)")
    if classifier:  # will the robot be carrying something, from where it goes (two classes)
        text = (text.replace(f"function: {name}(start, goal, carrying)", f"function: {name}(start, goal)")
                .replace("features: [distance, turn, carrying]", "features: [distance, turn]")
                .replace("target: duration", "target: carrying")
                .replace('  fallback: "programmed_navigation_time(start, goal)"\n', '  fallback: "0"\n'))
    assert f"learner: {learner}" in text
    return write_yaml(specs / "learn" / f"{name}.yaml", text)


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> tuple[str, Path]:
    """A store with 60 toy navigations and the abstraction they need."""
    root = tmp_path_factory.mktemp("paper")
    write_yaml(root / "abstract" / "nav.yaml", NAV_ABSTRACTION)
    url = f"sqlite:///{root / 'roll.db'}"
    with open_store(url) as st:
        write_run(st, random_navs(60, seed=17, carrying_p=0.4))
    return url, root


@pytest.mark.parametrize(("name", "learner", "cls", "classifier"), LEARNERS, ids=[x[0] for x in LEARNERS])
def test_learner_trains_stores_loads_and_predicts_in_a_plan(store: tuple[str, Path], name: str, learner: str,
                                                           cls: str, classifier: bool) -> None:
    from roll_cli.plan import Interpreter, load_library
    from roll_cli.world.toy import ToyWorld

    url, root = store
    lp = _spec(root, name, learner, classifier)
    res = runner.invoke(app, ["learn", "--spec", str(lp), "--store", url, "--json", "--fit-budget", "120"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.output)
    assert out["training_rows"] == 60 and out["learner"] == learner.split(",")[0].removeprefix("{class: ").rstrip("}")
    with open_store(url) as st:
        problem, _ = problem_on_store(st, lp)
        version, model = model_for(st, problem)  # the stored blob, through the trusted loader
        assert version >= 1
        assert f"{type(model).__module__}.{type(model).__qualname__}" == cls
        world = ToyWorld()
        fns = learned_functions_on_store(st, [lp], world.functions())
        call = f"{name}(fluent('robot'), goal)" if classifier else f"{name}(fluent('robot'), goal, fluent('carrying'))"
        plan_file = write_yaml(root / f"plan_{name}.yaml", PLAN % call)
        lib = load_library(plan_file, primitives=world.primitives(), functions=tuple({**world.functions(), **fns}))
        goal = Pose(3.0, 4.0)
        done = Interpreter(lib, world, functions=fns).run("go", {"goal": goal}, seed=0)
    assert str(done.status) == "succeeded"
    # the plan's answer is the stored model's prediction for the task's features
    x = [[5.0, abs(math.atan2(4, 3))]] if classifier else [[5.0, abs(math.atan2(4, 3)), 0.0]]
    want = model.predict(x)[0]
    if classifier:
        assert done.result in (0, 1) and done.result == want
    else:
        assert done.result == pytest.approx(float(want))
        assert done.result != pytest.approx(5.0)  # not the programmed fallback (distance / speed)
        assert 0.0 < done.result < 60.0


def test_pipeline_params_construct_only_estimators_and_trusted_kernels(tmp_path: Path) -> None:
    from roll_cli.core.errors import SpecError
    from roll_cli.learning.models import make_learner

    est = make_learner("sklearn.pipeline.Pipeline", {"steps": [
        ["scale", {"class": "sklearn.preprocessing.StandardScaler"}],
        ["svr", {"class": "sklearn.svm.SVR", "params": {"C": 3.0}}]]})
    assert [name for name, _ in est.steps] == ["scale", "svr"] and est.steps[1][1].C == 3.0
    plain = make_learner("sklearn.neural_network.MLPRegressor", {"hidden_layer_sizes": [4, 2]})
    assert plain.hidden_layer_sizes == [4, 2]  # a list of plain values stays as written
    bad = [
        ("sklearn.pipeline.Pipeline", {"steps": [["x", {"class": "os.system"}]]}, "not allowed"),
        ("sklearn.pipeline.Pipeline", {"steps": [["x", {"class": "sklearn.utils.Bunch"}]]}, "neither"),
        ("sklearn.pipeline.Pipeline", {"steps": [["x", {"class": "sklearn.svm._classes.SVR"}]]}, "private"),
        ("sklearn.pipeline.Pipeline", {"steps": [["x", {"class": "sklearn.nope.Thing"}]]}, "no module"),
        ("sklearn.pipeline.Pipeline", {"steps": [["s", {"class": "sklearn.svm.SVR"}]], "memory": str(tmp_path)},
         "memory"),
        ("sklearn.gaussian_process.GaussianProcessRegressor",
         {"kernel": {"class": "sklearn.gaussian_process.kernels.RBF", "params": {"nope": 1}}}, "bad parameters"),
    ]
    for learner, params, why in bad:
        with pytest.raises(SpecError, match=why):
            make_learner(learner, params)
    assert not list(tmp_path.iterdir())  # no cache folder was made
    deep: dict = {"class": "sklearn.gaussian_process.kernels.RBF"}
    for _ in range(12):
        deep = {"class": "sklearn.gaussian_process.kernels.Exponentiation", "params": {"kernel": deep, "exponent": 2}}
    with pytest.raises(SpecError, match="deeper"):
        make_learner("sklearn.gaussian_process.GaussianProcessRegressor", {"kernel": deep})


@pytest.mark.parametrize("obj", ["{class: os.system}", "{class: sklearn.utils.Bunch}",
                                 "{class: sklearn.svm.SVR, params: {nope: 1}}"])
def test_bad_objects_in_params_are_refused_before_any_store(tmp_path: Path, obj: str) -> None:
    """``roll spec validate`` and ``roll learn`` refuse them with the params' line, exit 2,
    and ``roll learn`` creates no store."""
    write_yaml(tmp_path / "abstract" / "nav.yaml", NAV_ABSTRACTION)
    lp = _spec(tmp_path, "bad", "{class: sklearn.pipeline.Pipeline, params: {steps: [[x, " + obj + "]]}}", False)
    res = runner.invoke(app, ["spec", "validate", str(lp)])
    assert res.exit_code == 2 and f"{lp}:" in res.output, res.output
    db = tmp_path / "new.db"
    res = runner.invoke(app, ["learn", "--spec", str(lp), "--store", str(db)])
    assert res.exit_code == 2 and "Traceback" not in res.output, res.output
    assert not db.exists()
