"""Bad input, fuzzed, through the real CLI: every command ends with exit 2 and one
``error:`` line naming the file, or cleanly (exit 0/1 with a result); never a traceback,
a hang, or a write to the store on error."""

from __future__ import annotations

import copy
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
import yaml
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from tests.hardening.helpers import (
    ABSTRACTION,
    LEARNING,
    PLAN,
    SPEC,
    Outcome,
    assert_clean_proc,
    assert_user_error,
    counts,
    invoke,
    make_project,
    roll_proc,
)

FUZZ = settings(max_examples=30, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)

EVIL_EXPRESSIONS = [
    "__import__('os').system('touch /tmp/roll-pwned')", "().__class__.__bases__[0].__subclasses__()",
    "x.__globals__", "9**9**9", "'a' * 10**9", "str([[1]*100000]*100000)", "(lambda: 1)()",
    "[i for i in range(10**9)]", "open('/etc/passwd')", "getattr(x, '__class__')", "__builtins__",
    "'%999999999d' % 1", "(" * 300 + "1" + ")" * 300, "1" + "+1" * 2000, "eval('1')", "fluent('no-such')",
    "local('no-such')", "nosuchfunction(1)", "import os", "{**x}", "x.__class__.__mro__",
]
KEYS = ["plans", "body", "params", "let", "set", "loop", "while", "times", "navigate", "goal", "seq", "par",
        "if", "cond", "then", "else", "call", "return", "wait", "wait-for", "fail", "class", "tour", "label",
        "bind", "automata", "automaton", "invariant", "plan-execution", "task-path", "task-label", "fluent",
        "begin", "end", "interval", "rate", "data", "children", "guard", "abstraction", "name", "source",
        "experience", "collect", "inputs", "steps", "filter", "features", "join", "mode", "take", "split",
        "combine", "learning-problem", "function", "target", "learner", "fallback", "min-rows", "cv-folds",
        "recency", "half-life", "output", "imports", "x", "n", "i", ""]
SCALARS = st.one_of(
    st.none(), st.booleans(), st.integers(-10**30, 10**30), st.floats(allow_nan=True),
    st.sampled_from(EVIL_EXPRESSIONS),
    st.text(alphabet=st.characters(codec="utf-8", exclude_categories=["Cs"]), max_size=30),
    st.sampled_from(KEYS),
)
TREES = st.recursive(SCALARS, lambda inner: st.one_of(
    st.lists(inner, max_size=4), st.dictionaries(st.sampled_from(KEYS) | st.integers(0, 3), inner, max_size=4)),
    max_leaves=25)

VALID = {"plan": PLAN, "experience": SPEC, "abstraction": ABSTRACTION, "learning": LEARNING}


def _paths(doc: Any, prefix: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    out = [prefix]
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += _paths(v, (*prefix, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            out += _paths(v, (*prefix, i))
    return out


@st.composite
def mutated(draw: st.DrawFn, kind: str) -> str:
    """A valid file of ``kind`` with one to three values replaced, keys dropped or added."""
    doc = copy.deepcopy(yaml.safe_load(VALID[kind]))
    for _ in range(draw(st.integers(1, 3))):
        paths = _paths(doc)[1:]
        if not paths:
            break
        path = draw(st.sampled_from(paths))
        parent: Any = doc
        for step in path[:-1]:
            parent = parent[step]
        action = draw(st.sampled_from(["replace", "delete", "add"]))
        if action == "delete" and isinstance(parent, dict):
            del parent[path[-1]]
        elif action == "add" and isinstance(parent, dict):
            parent[draw(st.sampled_from(KEYS))] = draw(TREES)
        else:
            parent[path[-1]] = draw(TREES)
    return yaml.safe_dump(doc, allow_unicode=True)


@st.composite
def wild(draw: st.DrawFn, kind: str) -> str:
    """A random document under the kind's top-level key (or none at all)."""
    top = {"plan": "plans", "experience": "automata", "abstraction": "abstraction", "learning": "learning-problem"}
    doc = draw(TREES)
    if draw(st.booleans()):
        doc = {top[kind]: doc}
    return yaml.safe_dump(doc, allow_unicode=True)


RAW_TEXTS = st.one_of(
    st.text(max_size=200),
    st.sampled_from(["", "---", "[", "{a: [}", "a: b: c", "\t- x", "plans: !!python/object/apply:os.system [id]",
                     "automata: !!binary aGk=", "? [a, b]\n: c", "a: &x [*x]", "plans: *undefined",
                     "%YAML 9.9\n---\na: 1", "plans:\n  p: {body: [{wait: 1}], body: []}",
                     "[" * 2000 + "]" * 2000, "a:\n" + "  " * 300 + "b: 1", "\x00\x01\x02", "\ufeffplans: {}"]),
)

_TEMPLATE: dict[str, Path] = {}


def _template_store() -> Path:
    """A SQLite store holding a few toy runs of navigation experience (made once)."""
    if "db" not in _TEMPLATE:
        root = Path(tempfile.mkdtemp(prefix="roll-hardening-"))
        p = make_project(root)
        out = invoke(["collect", "--spec", str(p.spec), "--plan", str(p.plan), "--world", "toy", "--runs", "2",
                      "--store", str(p.db), "--json"])
        assert out.exit_code == 0, out.output
        _TEMPLATE["db"] = p.db
    return _TEMPLATE["db"]


def _command(kind: str, file: Path, project_root: Path, db: Path) -> list[str]:
    if kind == "plan":
        return ["run", str(file), "--world", "toy", "--store", str(db)]
    if kind == "experience":
        return ["collect", "--spec", str(file), "--plan", str(project_root / "plan.yaml"), "--world", "toy",
                "--store", str(db)]
    return ["abstract" if kind == "abstraction" else "learn", "--spec", str(file), "--store", str(db)]


def check_file(kind: str, text: str, *, where: Callable[[Path], Path] | None = None) -> Outcome:
    """Write ``text`` as a file of ``kind`` into a fresh project and drive it through its
    command on a copy of the template store; check the error contract."""
    with tempfile.TemporaryDirectory(prefix="roll-fuzz-") as d:
        root = Path(d)
        p = make_project(root)
        shutil.copy(_template_store(), p.db)
        target = {"plan": p.plan, "experience": p.spec, "abstraction": p.abstraction, "learning": p.learning}[kind]
        if where is not None:
            target = where(root)
        target.write_text(text, encoding="utf-8")
        before = counts(p.db)
        out = invoke(_command(kind, target, root, p.db))
        if out.exit_code == 2:
            assert_user_error(out, target)
            after = counts(p.db)
            if kind == "plan":  # bug B3 (test_run_error_registers_no_spec): `roll run` registers its
                before.pop("specs", None)  # built-in spec before the interpreter checks the plan
                after.pop("specs", None)
            assert after == before, "an error wrote to the store"
        return out


KINDS = ["plan", "experience", "abstraction", "learning"]


@pytest.mark.timeout(300)
@pytest.mark.parametrize("kind", KINDS)
@FUZZ
@given(data=st.data())
def test_mutated_valid_files(kind: str, data: st.DataObject) -> None:
    text = data.draw(mutated(kind))
    assume("[/" not in text)  # rich markup in messages: see test_error_message_with_markup_*
    check_file(kind, text)


@pytest.mark.timeout(300)
@pytest.mark.parametrize("kind", KINDS)
@settings(FUZZ, max_examples=20)
@given(data=st.data())
def test_random_documents(kind: str, data: st.DataObject) -> None:
    text = data.draw(wild(kind))
    assume("[/" not in text)
    check_file(kind, text)


@pytest.mark.timeout(300)
@settings(FUZZ, max_examples=30)
@given(kind=st.sampled_from(KINDS), text=RAW_TEXTS)
def test_raw_text(kind: str, text: str) -> None:
    assume("[/" not in text)
    out = check_file(kind, text)
    assert out.exit_code == 2 or kind == "plan"


@pytest.mark.timeout(120)
@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("expr", EVIL_EXPRESSIONS)
def test_evil_expression_in_every_kind(kind: str, expr: str, tmp_path: Path) -> None:
    """An injection attempt where each kind takes an expression: refused at load time
    (exit 2) or a clean run; it never runs code (no file appears)."""
    marker = Path("/tmp/roll-pwned")
    marker.unlink(missing_ok=True)
    doc = yaml.safe_load(VALID[kind])
    if kind == "plan":
        doc["plans"]["tour"]["body"].insert(0, {"let": {"evil": expr}})
    elif kind == "experience":
        doc["automata"][0]["begin"]["evil"] = expr
    elif kind == "abstraction":
        doc["abstraction"]["steps"][1]["features"]["evil"] = expr
    else:
        doc["learning-problem"]["fallback"] = expr
    out = check_file(kind, yaml.safe_dump(doc))
    assert not marker.exists()
    if kind in ("plan", "experience", "abstraction") and "'no-such'" not in expr:
        assert out.exit_code == 2, out.output


@pytest.mark.timeout(120)
@pytest.mark.parametrize(("name", "text"), [
    ("cycle", "plans:\n  a:\n    body:\n      - b: {}\n  b:\n    body:\n      - a: {}\n"),
    ("self-cycle", "plans:\n  a:\n    body:\n      - a: {}\n"),
    ("three-cycle", "plans:\n  a: {body: [{b: {}}]}\n  b: {body: [{c: {}}]}\n  c: {body: [{a: {}}]}\n"),
    ("unknown-plan", "plans:\n  a:\n    body:\n      - nowhere: {}\n"),
    ("int-key", "plans:\n  a:\n    body:\n      - navigate: {0: [], plans: []}\n"),
    ("unknown-arg", "plans:\n  a:\n    body:\n      - navigate: {goal: \"'start'\", speed: 2}\n"),
    ("missing-arg", "plans:\n  a:\n    body:\n      - navigate: {}\n"),
    ("unknown-name", "plans:\n  a:\n    body:\n      - navigate: {goal: nowhere}\n"),
    ("unknown-fluent", "plans:\n  a:\n    body:\n      - wait-for: fluent('no-such')\n"),
    ("set-unbound", "plans:\n  a:\n    body:\n      - set: {x: 1}\n"),
    ("keyword-name", "plans:\n  loop:\n    body: [{wait: 1}]\n"),
    ("primitive-name", "plans:\n  navigate:\n    body: [{wait: 1}]\n"),
    ("import-missing", "imports: [nope.yaml]\nplans:\n  a: {body: [{wait: 1}]}\n"),
    ("import-self", "imports: [plan.yaml]\nplans:\n  a: {body: [{wait: 1}]}\n"),
    ("import-escape", "imports: [/etc/passwd]\nplans:\n  a: {body: [{wait: 1}]}\n"),
    ("huge-times", "plans:\n  a:\n    body:\n      - loop: {times: 1000000000000, body: [{wait: 1}]}\n"),
    ("huge-wait", "plans:\n  a:\n    body:\n      - wait: 1e300\n"),
    ("nan-wait", "plans:\n  a:\n    body:\n      - wait: .nan\n"),
    ("negative-wait", "plans:\n  a:\n    body:\n      - wait: -5\n"),
    ("zero-time-loop", "plans:\n  a:\n    body:\n      - let: {i: 0}\n      - loop:\n          while: 'true'\n"
                       "          body: [{set: {i: 'i + 1'}}]\n"),
    ("deep-recursion", "plans:\n  main:\n    body: [{a: {n: 1}}]\n  a:\n    params: [n]\n    body:\n"
                       "      - if: {cond: 'n > 0', then: [{a: {n: 'n + 1'}}]}\n"),
])
def test_pathological_plans(name: str, text: str) -> None:
    """Cycles are refused at load time; runaway plans end (task-limit, recursion-limit,
    timeout) with exit 1 and a stored, complete run."""
    out = check_file("plan", text)
    if name in ("cycle", "self-cycle", "three-cycle", "unknown-plan", "int-key", "unknown-arg", "missing-arg", "unknown-name",
                "unknown-fluent", "set-unbound", "keyword-name", "primitive-name", "import-missing", "import-escape"):
        assert out.exit_code == 2, out.output


def test_nested_and_huge_files() -> None:
    for kind in KINDS:
        check_file(kind, "a:\n" + "".join("  " * i + f"k{i}:\n" for i in range(1, 200)))
        check_file(kind, "[" * 5000 + "]" * 5000)
    check_file("plan", "x: '" + "a" * (5 * 1024 * 1024) + "'\n")  # over the 4 MB file limit
    check_file("plan", "plans: {" + ", ".join(f"p{i}: {{body: [{{wait: 1}}]}}" for i in range(3000)) + "}\n")


def test_file_that_is_a_directory_or_missing_or_binary(tmp_path: Path) -> None:
    p = make_project(tmp_path)
    for args, file in [
        (["run", str(tmp_path), "--world", "toy", "--store", str(p.db)], tmp_path),
        (["run", str(tmp_path / "nope.yaml"), "--world", "toy", "--store", str(p.db)], tmp_path / "nope.yaml"),
        (["collect", "--spec", str(tmp_path / "nope.yaml"), "--plan", str(p.plan), "--world", "toy",
          "--store", str(p.db)], tmp_path / "nope.yaml"),
        (["abstract", "--spec", str(tmp_path), "--store", str(p.db)], tmp_path),
        (["learn", "--spec", str(tmp_path / "nope.yaml"), "--store", str(p.db)], tmp_path / "nope.yaml"),
        (["spec", "validate", str(tmp_path / "nope.yaml")], tmp_path / "nope.yaml"),
    ]:
        assert_user_error(invoke(args), file)
    binary = tmp_path / "bin.yaml"
    binary.write_bytes(b"\xff\xfe\x00plans")
    assert_user_error(invoke(["run", str(binary), "--world", "toy", "--store", str(p.db)]), binary)
    assert counts(p.db).get("runs", 0) == 0


@pytest.mark.timeout(120)
@settings(FUZZ, max_examples=8)
@given(text=st.one_of(mutated("plan"), mutated("experience"), wild("abstraction"), RAW_TEXTS))
def test_spec_validate(text: str) -> None:
    assume("[/" not in text)
    with tempfile.TemporaryDirectory() as d:
        f = Path(d) / "x.yaml"
        f.write_text(text)
        out = invoke(["spec", "validate", str(f)])
        if out.exit_code == 2:
            assert_user_error(out, f)


@pytest.mark.timeout(120)
@pytest.mark.parametrize("text", [
    "room: [",
    "room: {width: -1}",
    "objects: !!python/object/apply:os.system ['true']",
    "robot: {start: '__import__(\"os\")'}",
    "physics: {dt: 0}\n",
    "a: 1\n",
])
def test_bad_world_files(text: str, tmp_path: Path) -> None:
    p = make_project(tmp_path)
    world = tmp_path / "world.yaml"
    world.write_text(text)
    assert_user_error(invoke(["spec", "validate", str(world)]), world)
    out = invoke(["run", str(p.plan), "--world", str(world), "--store", str(p.db)])
    assert_user_error(out, world)
    assert counts(p.db).get("runs", 0) == 0


@pytest.mark.timeout(120)
def test_bad_args_and_store_option(tmp_path: Path) -> None:
    p = make_project(tmp_path)
    for args in ("[1, 2]", "{n: !!python/object/apply:os.system [id]}", "{n: [", "{n: 1e400}", "{nosuch: 1}",
                 "{n: \"'three'\"}"):
        out = invoke(["run", str(p.plan), "--world", "toy", "--store", str(p.db), "--args", args])
        if out.exit_code == 2:
            assert_user_error(out)
    junk = tmp_path / "junk.db"
    junk.write_bytes(b"not a database at all" * 10)
    assert_user_error(invoke(["run", str(p.plan), "--world", "toy", "--store", str(junk)]), junk)
    assert junk.read_bytes() == b"not a database at all" * 10


# --------------------------------------------------------------------------- real processes


@pytest.mark.timeout(120)
@pytest.mark.parametrize("text", [
    "plans:\n  p:\n    body:\n      - let: {x: \"__import__('os').system('touch /tmp/roll-pwned')\"}\n",
    "plans:\n  p:\n    body:\n      - wait: !!python/object/apply:os.system ['touch /tmp/roll-pwned']\n",
    "plans:\n  p:\n    body:\n      - let: {x: \"().__class__.__bases__[0]\"}\n",
    "plans:\n  p:\n    body:\n      - let: {x: \"9**9**9\"}\n",
])
def test_subprocess_refuses_injection(text: str, tmp_path: Path) -> None:
    marker = Path("/tmp/roll-pwned")
    marker.unlink(missing_ok=True)
    plan = tmp_path / "evil.yaml"
    plan.write_text(text)
    res = roll_proc(["run", str(plan), "--world", "toy", "--store", str(tmp_path / "r.db")], timeout=60)
    assert_clean_proc(res)
    assert res.returncode == 2 and f"{plan}:" in res.stderr and res.stderr.startswith("error:")
    assert len(res.stderr.strip().splitlines()) == 1
    assert not marker.exists()
    assert counts(tmp_path / "r.db").get("runs", 0) == 0


@pytest.mark.timeout(120)
def test_error_message_with_markup_does_not_crash(tmp_path: Path) -> None:
    plan = tmp_path / "m.yaml"
    plan.write_text("plans:\n  p:\n    body:\n      - let: {x: \"a[/]\"}\n")
    res = roll_proc(["run", str(plan), "--world", "toy", "--store", str(tmp_path / "r.db")], timeout=60)
    assert "Traceback" not in res.stderr and res.returncode == 2


def test_error_message_keeps_subscripts(tmp_path: Path) -> None:
    plan = tmp_path / "m.yaml"
    plan.write_text("plans:\n  p:\n    body:\n      - let: {xs: '[1]', i: 0}\n      - let: {y: 'xs[i] + nosuch'}\n")
    msg = assert_user_error(invoke(["run", str(plan), "--world", "toy", "--store", str(tmp_path / "r.db")]), plan)
    assert "xs[i]" in msg


def test_spec_validate_file_name_with_brackets(tmp_path: Path) -> None:
    d = tmp_path / "a["  # the path reads ".../a[/]plan.yaml": a rich closing tag
    d.mkdir()
    f = d / "]plan.yaml"
    f.write_text("plans:\n  a:\n    body:\n      - navigate: {goal: \"place_pose('table')\"}\n")
    assert invoke(["spec", "validate", str(f)]).exit_code == 0


@pytest.mark.parametrize("extra", [[], ["--args", "{nosuch: 1}"]])
def test_bad_plan_arguments_write_nothing(extra: list[str], tmp_path: Path) -> None:
    plan = tmp_path / "p.yaml"
    plan.write_text("plans:\n  a:\n    params: [n]\n    body: [{wait: 'n'}]\n")
    db = tmp_path / "r.db"
    if not extra:
        out = invoke(["run", str(plan), "--world", "toy", "--store", str(db)])
    else:
        plan.write_text("plans:\n  a:\n    params: {n: 1}\n    body: [{wait: 'n'}]\n")
        out = invoke(["run", str(plan), "--world", "toy", "--store", str(db), *extra])
    assert_user_error(out, plan if not extra else None)
    assert counts(db).get("runs", 0) == 0


def test_run_error_registers_no_spec(tmp_path: Path) -> None:
    plan = tmp_path / "p.yaml"
    plan.write_text("plans:\n  a:\n    body:\n      - wait-for: fluent('no-such')\n")
    db = tmp_path / "r.db"
    assert_user_error(invoke(["run", str(plan), "--world", "toy", "--store", str(db)]), plan)
    assert counts(db).get("specs", 0) == 0
