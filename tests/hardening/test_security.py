"""Security: models that are not skops or hold untrusted types are refused (store, CLI,
learned functions); YAML tags that construct objects are refused in every kind of file;
nothing in a spec reads files or runs code."""

from __future__ import annotations

import io
import json
import pickle
import shutil
import zipfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
import skops.io as sio
import sqlalchemy as sa
from sklearn.tree import DecisionTreeRegressor

from roll_cli.core.errors import RollError, StoreError
from roll_cli.learning import load_model
from roll_cli.learning.models import ModelRefused
from roll_cli.store import open_store
from tests.hardening.helpers import Project, assert_user_error, counts, invoke, make_project, rewrite_schema

MARKER = Path("/tmp/roll-pwned")


@pytest.fixture(autouse=True)
def _no_marker() -> Iterator[None]:
    MARKER.unlink(missing_ok=True)
    yield
    assert not MARKER.exists(), "a spec or model ran code"


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> Project:
    """A toy project with collected experience and one trained model (version 1)."""
    p = make_project(tmp_path_factory.mktemp("trained"))
    for args in (["collect", "--spec", str(p.spec), "--plan", str(p.plan), "--world", "toy", "--runs", "2",
                  "--store", str(p.db)], ["learn", "--spec", str(p.learning), "--store", str(p.db)]):
        out = invoke(args)
        assert out.exit_code == 0, out.output
    return p


def _method_node() -> dict[str, Any]:
    """A skops MethodNode (a bound ``fit`` of an estimator), renumbered to fit anywhere."""
    node = json.loads(zipfile.ZipFile(io.BytesIO(sio.dumps([DecisionTreeRegressor().fit]))).read("schema.json"))
    stack: list[Any] = [node]
    while stack:
        o = stack.pop()
        if isinstance(o, dict):
            if "__id__" in o:
                o["__id__"] += 10**9
            stack.extend(o.values())
        elif isinstance(o, list):
            stack.extend(o)
    return node["content"][0]


class _Evil:
    def __reduce__(self) -> tuple[Any, ...]:
        import os

        return (os.system, (f"touch {MARKER}",))


def _untrusted_blobs(good: bytes) -> dict[str, bytes]:
    import os
    import subprocess

    def swap_class(s: dict[str, Any]) -> None:
        s["__module__"], s["__class__"] = "subprocess", "Popen"

    def add_function(s: dict[str, Any]) -> None:
        s["content"]["content"]["evil"] = {"__class__": "function", "__module__": "builtins",
                                           "__loader__": "FunctionNode", "__id__": 10**9 + 7,
                                           "content": {"module_path": "posix", "function": "system"}}

    def add_method(s: dict[str, Any]) -> None:
        s["content"]["content"]["evil"] = _method_node()

    return {
        "pickle": pickle.dumps(_Evil()),
        "random bytes": b"\x00\x01garbage" * 100,
        "zip without schema": _zip({"x.txt": b"hi"}),
        "skops of os.system": sio.dumps({"f": os.system}),
        "skops of subprocess.Popen": sio.dumps([subprocess.Popen]),
        "skops of eval": sio.dumps([eval]),
        "model class swapped to Popen": rewrite_schema(good, swap_class),
        "model with a function node": rewrite_schema(good, add_function),
        "model with a method node": rewrite_schema(good, add_method),
        "a different estimator": sio.dumps(__import__("sklearn.linear_model").linear_model.LinearRegression()),
    }


def _zip(files: dict[str, bytes]) -> bytes:
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w") as z:
        for k, v in files.items():
            z.writestr(k, v)
    return out.getvalue()


def test_load_model_refuses_untrusted_blobs(trained: Project) -> None:
    with open_store(str(trained.db)) as store:
        good = store.latest_model("nav_time").blob  # type: ignore[union-attr]
    assert isinstance(load_model(good, DecisionTreeRegressor), DecisionTreeRegressor)
    for name, blob in _untrusted_blobs(good).items():
        with pytest.raises(ModelRefused):
            load_model(blob, DecisionTreeRegressor)
        assert not MARKER.exists(), name


def test_store_refuses_non_skops_blobs(trained: Project, tmp_path: Path) -> None:
    db = tmp_path / "roll.db"
    shutil.copy(trained.db, db)
    before = counts(db)
    with open_store(str(db)) as store:
        for blob in (pickle.dumps(_Evil()), b"garbage"):
            with pytest.raises(StoreError):
                store.save_model("nav_time", "h" * 64, blob, {}, [], {})
    assert counts(db) == before


@pytest.mark.timeout(180)
@pytest.mark.parametrize("tamper", ["model with a method node", "model class swapped to Popen", "pickle",
                                    "skops of os.system", "a different estimator"])
def test_tampered_model_row_is_refused_by_evaluate_and_plans(tamper: str, trained: Project, tmp_path: Path) -> None:
    """The newest model row is tampered with (a skops archive through save_model, or any
    bytes written into the row at rest): `roll evaluate` exits 2 naming the refusal, and a
    plan calling the learned function gets a `no-model` failure (or its fallback), never
    the tampered model."""
    p = make_project(tmp_path)
    shutil.copy(trained.db, p.db)
    with open_store(str(p.db)) as store:
        good = store.latest_model("nav_time")
        assert good is not None
        blob = _untrusted_blobs(good.blob)[tamper]
        if blob[:2] == b"PK":
            version = store.save_model("nav_time", good.spec_hash, blob, good.metrics, good.trained_on, good.meta)
        else:  # the store refuses it; tamper with the row at rest
            version = good.version
            with store.engine.begin() as c:
                c.execute(sa.text("update models set blob = :b where name = 'nav_time' and version = :v"),
                          {"b": blob, "v": version})
    out = invoke(["evaluate", "--model", str(p.learning), "--plan", str(p.plan), "--world", "toy",
                  "--store", str(p.db)])
    msg = assert_user_error(out)
    assert any(w in msg for w in ("refused", "untrusted", "not a skops", "expected a")), msg
    plan = tmp_path / "uses.yaml"
    plan.write_text("plans:\n  p:\n    body:\n      - let: {eta: \"nav_time(fluent('robot'), 'counter', false)\"}\n"
                    "      - return: eta\n")
    out = invoke(["run", str(plan), "--world", "toy", "--store", str(p.db), "--learned", str(p.learning), "--json"])
    assert out.exit_code in (0, 1), out.output
    assert "no-model" in out.output or '"status": "succeeded"' in out.output


TAGS = [
    f"!!python/object/apply:os.system ['touch {MARKER}']",
    f"!!python/object/new:subprocess.Popen [['touch', '{MARKER}']]",
    "!!python/name:os.system",
    "!!python/module:os",
    "!!python/object:collections.OrderedDict {}",
    "!!binary aGVsbG8=",
    "!!set {a, b}",
    "!<tag:yaml.org,2002:python/object/apply:os.system> ['id']",
]


@pytest.mark.timeout(180)
@pytest.mark.parametrize("tag", TAGS)
@pytest.mark.parametrize("kind", ["plan", "experience", "abstraction", "learning", "world", "args"])
def test_yaml_tags_are_refused_everywhere(kind: str, tag: str, tmp_path: Path) -> None:
    p = make_project(tmp_path)
    if kind == "args":
        out = invoke(["run", str(p.plan), "--world", "toy", "--store", str(p.db), "--args", f"{{n: {tag}}}"])
        if "python/" in tag:  # !!binary and !!set construct plain values: the run fails cleanly
            assert_user_error(out, "--args")
            assert counts(p.db).get("runs", 0) == 0
        return
    target, args = {
        "plan": (p.plan, ["run", str(p.plan), "--world", "toy", "--store", str(p.db)]),
        "experience": (p.spec, ["collect", "--spec", str(p.spec), "--plan", str(p.plan), "--world", "toy",
                                "--store", str(p.db)]),
        "abstraction": (p.abstraction, ["abstract", "--spec", str(p.abstraction), "--store", str(p.db)]),
        "learning": (p.learning, ["learn", "--spec", str(p.learning), "--store", str(p.db)]),
        "world": (tmp_path / "world.yaml", ["run", str(p.plan), "--world", str(tmp_path / "world.yaml"),
                                            "--store", str(p.db)]),
    }[kind]
    text = target.read_text() if target.exists() else "room: {width: 5, depth: 5}\n"
    first, _, rest = text.partition("\n")
    target.write_text(f"{first}\nevil: {tag}\n{rest}" if kind != "world" else f"objects: {tag}\n")
    out = invoke(args)
    assert_user_error(out, target)
    assert counts(p.db).get("runs", 0) == 0
    assert_user_error(invoke(["spec", "validate", str(target)]), target)


LEARNERS = ["os.system", "subprocess.Popen", "builtins.eval", "__import__", "sklearn", "sklearn.", "sklearn..x",
            "sklearn.utils._testing.TempMemmap", "sklearn._config.set_config", "sklearn.utils.Bunch",
            "sklearn.tree.os", "sklearn.externals.os.system", "sklearn.utils.fixes.os",
            "sklearn.tree.DecisionTreeRegressor; import os", "sklearn.tree.__builtins__",
            "sklearn.preprocessing.FunctionTransformer"]


@pytest.mark.timeout(180)
@pytest.mark.parametrize("learner", LEARNERS)
def test_learner_class_cannot_name_arbitrary_code(learner: str, trained: Project, tmp_path: Path) -> None:
    p = make_project(tmp_path)
    shutil.copy(trained.db, p.db)
    before = counts(p.db)
    params = "{func: os.system}" if "FunctionTransformer" in learner else "{}"
    p.learning.write_text(p.learning.read_text().replace(
        "learner: {class: sklearn.tree.DecisionTreeRegressor, params: {min_samples_leaf: 2}}",
        f"learner: {{class: '{learner}', params: {params}}}"))
    assert_user_error(invoke(["learn", "--spec", str(p.learning), "--store", str(p.db)]), p.learning)
    assert counts(p.db) == before
    assert_user_error(invoke(["spec", "validate", str(p.learning)]), p.learning)


@pytest.mark.parametrize(("kind", "edit"), [
    ("plan", lambda t: "imports: [/etc/passwd]\n" + t),
    ("plan", lambda t: "imports: ['../../../../../../etc/passwd']\n" + t),
    ("plan", lambda t: "imports: ['/dev/zero']\n" + t),
    ("abstraction", lambda t: t.replace("collect: ../nav.yaml", "collect: /etc/passwd")),
    ("abstraction", lambda t: t.replace("collect: ../nav.yaml", "collect: /dev/zero")),
    ("abstraction", lambda t: t.replace("{experience: navigation, collect: ../nav.yaml}",
                                        "{abstraction: /etc/passwd}")),
    ("learning", lambda t: t.replace("experience: nav", "experience: /etc/passwd")),
    ("learning", lambda t: t.replace("experience: nav", "experience: ../../../../../../etc/passwd")),
    ("experience", lambda t: t.replace('fluent("carrying")', "open('/etc/passwd')")),
    ("experience", lambda t: t.replace('fluent("carrying")', "__builtins__")),
    ("experience", lambda t: t.replace('fluent("carrying")', "getattr(local('goal'), '__class__')")),
])
def test_specs_cannot_read_files(kind: str, edit: Callable[[str], str], trained: Project, tmp_path: Path) -> None:
    """A spec naming a system file is refused without the file's contents appearing in
    the message (they were never read)."""
    p = make_project(tmp_path)
    shutil.copy(trained.db, p.db)
    target = {"plan": p.plan, "abstraction": p.abstraction, "learning": p.learning, "experience": p.spec}[kind]
    target.write_text(edit(target.read_text()))
    args = {"plan": ["run", str(p.plan), "--world", "toy"],
            "abstraction": ["abstract", "--spec", str(p.abstraction)],
            "learning": ["learn", "--spec", str(p.learning)],
            "experience": ["collect", "--spec", str(p.spec), "--plan", str(p.plan), "--world", "toy"]}[kind]
    before = counts(p.db)
    out = invoke([*args, "--store", str(p.db)])
    assert_user_error(out, target)
    assert "root:" not in out.output and "/bin/" not in out.output
    assert counts(p.db) == before


def test_load_model_refuses_non_bytes() -> None:
    for v in (None, "PK...", 42, [1]):
        with pytest.raises(RollError):
            load_model(v, DecisionTreeRegressor)  # type: ignore[arg-type]
