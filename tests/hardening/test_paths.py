"""Input files and paths (issue 12, items 2, 3 and 6).

* References (``imports:``, ``collect:``, ``source: {abstraction:}``, ``experience:``,
  ``learned:``, ``urdf:``) resolve with symlinks followed and must stay inside the named
  file's directory, the working directory (when the named file is inside it) or roll's
  package; no error shows the content of a file the user did not name, and a value from
  a named file is shown on one short line.
* A YAML alias bomb is refused in linear time, before construction.
* Every path-taking option of every command, given a directory, a FIFO, ``/dev/zero``, a
  dangling symlink, a symlink loop or a missing path, exits 2 in under a second with no
  side effect (no new file, the store byte-identical).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import time
from pathlib import Path

import pytest
import typer
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from roll_cli.cli.app import app
from roll_cli.core.errors import SpecError
from roll_cli.spec.loader import load_yaml_text
from tests.hardening.helpers import ROOT, assert_user_error, counts, invoke, make_project

SECRET = "-----BEGIN OPENSSH PRIVATE KEY-----\nb3BlbnNzaC1rZXktdjEAAAAABG5vbmUAAAAEbm9uZQAAAAAAAAAB\n" \
         "-----END OPENSSH PRIVATE KEY-----\n"
SECRET_BITS = ("OPENSSH", "b3BlbnNz", "PRIVATE")
ENV = "AWS_SECRET_ACCESS_KEY=wJalrXUtnFEMIK7MDENGbPxRfiCYEXAMPLEKEY\nDB_PASSWORD=hunter2hunter2\n"
ENV_BITS = ("wJalrXUt", "hunter2", "AWS_SECRET")
FOREIGN_YAML = "db_password_of_prod: 1\napi_token_name: 2\n"  # a real YAML file: its key names are content
FOREIGN_BITS = ("db_password_of_prod", "api_token_name")


def _md5(p: Path) -> str:
    return hashlib.md5(p.read_bytes()).hexdigest() if p.exists() else ""  # noqa: S324 - a checksum


def _tree(root: Path) -> dict[str, str]:
    """Every entry under ``root`` with its kind and, for regular files, its md5."""
    out: dict[str, str] = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for n in dirnames + filenames:
            p = Path(dirpath) / n
            if p.is_symlink():
                out[str(p)] = "link:" + os.readlink(p)
            elif p.is_file():
                out[str(p)] = _md5(p)
            else:
                out[str(p)] = "other"
    return out


# -- item 2: references stay inside the allowed roots, content of others is never shown --


@pytest.fixture
def outside(tmp_path: Path) -> Path:
    """A directory beside the project holding secrets (a key, a .env, a foreign YAML)."""
    d = tmp_path / "elsewhere"
    d.mkdir()
    (d / "id_ed25519").write_text(SECRET)
    (d / ".env").write_text(ENV)
    (d / "config.yaml").write_text(FOREIGN_YAML)
    return d


def _place(project: Path, name: str, target: Path) -> None:
    link = project / name
    link.parent.mkdir(parents=True, exist_ok=True)
    link.symlink_to(target)


# (kind, the reference written into the spec for a file called REF, where the symlink REF lives)
REFERENCES = [
    ("plan-import", "plan"),
    ("abstraction-collect", "abstraction"),
    ("abstraction-source", "abstraction"),
    ("learning-experience", "learning"),
]
SECRETS = [("id_ed25519", SECRET_BITS), (".env", ENV_BITS), ("config.yaml", FOREIGN_BITS)]


def _edit(kind: str, p, ref: str) -> tuple[Path, list[str]]:  # type: ignore[no-untyped-def]
    """Make one spec of project ``p`` reference ``ref``; return it and its command."""
    if kind == "plan-import":
        p.plan.write_text(f"imports: [{ref}]\n" + p.plan.read_text())
        return p.plan, ["run", str(p.plan), "--world", "toy"]
    if kind == "abstraction-collect":
        p.abstraction.write_text(p.abstraction.read_text().replace("collect: ../nav.yaml", f"collect: {ref}"))
        return p.abstraction, ["abstract", "--spec", str(p.abstraction)]
    if kind == "abstraction-source":
        text = p.abstraction.read_text().replace("source: {experience: navigation, collect: ../nav.yaml}",
                                                 f"source: {{abstraction: {ref}}}")
        p.abstraction.write_text(text)
        return p.abstraction, ["abstract", "--spec", str(p.abstraction)]
    p.learning.write_text(p.learning.read_text().replace("experience: nav", f"experience: {ref}"))
    return p.learning, ["learn", "--spec", str(p.learning)]


@pytest.mark.timeout(120)
@pytest.mark.parametrize(("kind", "_where"), REFERENCES)
@pytest.mark.parametrize(("secret", "bits"), SECRETS)
def test_symlinked_reference_to_a_secret_is_refused(kind: str, _where: str, secret: str, bits: tuple[str, ...],
                                                     tmp_path: Path, outside: Path,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    """``imports: [key.yaml]`` where key.yaml is a symlink to a private key printed the key
    in the schema error; now: "import outside ROOT", exit 2, nothing of the file shown."""
    proj = tmp_path / "proj"
    proj.mkdir()
    p = make_project(proj)
    monkeypatch.chdir(proj)
    spec_dir = {"plan-import": proj, "abstraction-collect": p.abstraction.parent,
                "abstraction-source": p.abstraction.parent, "learning-experience": p.learning.parent}[kind]
    _place(spec_dir, "key.yaml", outside / secret)
    target, args = _edit(kind, p, "key.yaml")
    before = counts(p.db)
    out = invoke([*args, "--store", str(p.db)])
    msg = assert_user_error(out, target)
    assert "outside" in msg, msg
    for b in bits:
        assert b not in out.output, out.output
    assert counts(p.db) == before


@pytest.mark.timeout(120)
@pytest.mark.parametrize(("secret", "bits"), SECRETS)
def test_urdf_and_learned_references_stay_inside(secret: str, bits: tuple[str, ...], tmp_path: Path, outside: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    """``urdf:`` of a world and ``learned:`` of a behaviour spec follow the same rule."""
    proj = tmp_path / "proj"
    proj.mkdir()
    monkeypatch.chdir(proj)
    world = (ROOT / "data" / "worlds" / "kitchen.yaml").read_text().replace("urdf: ../robots/b21.urdf",
                                                                            "urdf: robot.urdf")
    (proj / "world.yaml").write_text(world)
    (proj / "robot.urdf").symlink_to(outside / secret)
    (proj / "model.yaml").write_text("behaviour-model:\n  automaton: navigation\n  learned: [key.yaml]\n")
    (proj / "key.yaml").symlink_to(outside / secret)
    for args, target in ((["spec", "validate", "world.yaml"], "world.yaml"),
                         (["world", "show", "--world", "world.yaml", "--out", "map.png"], "world.yaml"),
                         (["spec", "validate", "model.yaml"], "model.yaml")):
        out = invoke(args)
        msg = assert_user_error(out, target)
        assert "outside" in msg, msg
        for b in bits:
            assert b not in out.output, out.output
    assert not (proj / "map.png").exists()


@pytest.mark.timeout(120)
def test_content_of_a_referenced_file_is_never_shown(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A referenced file inside the project that is no spec (a key copied into the project,
    a .env, a YAML file of another program): the error names it and its line, and shows
    none of its values or keys."""
    monkeypatch.chdir(tmp_path)
    p = make_project(tmp_path)
    for name, text, bits in (("key.yaml", SECRET, SECRET_BITS), ("env.yaml", ENV, ENV_BITS),
                             ("other.yaml", FOREIGN_YAML + "plans: 3\n", FOREIGN_BITS),
                             ("bad.yaml", "plans:\n  main: {body: [{wait: 1}]}\n  x: &a [*a]\n", ("*a",)),
                             ("tab.yaml", "plans:\n\tsecret_value_here: 1\n", ("secret_value",))):
        (tmp_path / name).write_text(text)
        p.plan.write_text(f"imports: [{name}]\n" + PLAN_BODY)
        out = invoke(["run", str(p.plan), "--world", "toy", "--store", str(p.db)])
        msg = assert_user_error(out, tmp_path / name)
        for b in bits:
            assert b not in out.output, out.output
        assert any(f"{tmp_path / name}:{n}: " in msg for n in range(1, 5)), msg  # FILE:LINE
    # the same through an abstraction's collect spec
    (tmp_path / "specs" / "nav.yaml").write_text(ENV)
    out = invoke(["abstract", "--spec", str(p.abstraction), "--store", str(p.db)])
    assert_user_error(out, tmp_path / "specs" / "nav.yaml")
    for b in ENV_BITS:
        assert b not in out.output, out.output


PLAN_BODY = "plans:\n  main:\n    body:\n      - wait: 1\n"


def test_a_value_of_a_named_file_is_shown_on_one_short_line(tmp_path: Path) -> None:
    f = tmp_path / "plan.yaml"
    f.write_text("plans:\n  main:\n    body: " + repr("x" * 5000 + "\n" + "y" * 100) + "\n")
    out = invoke(["spec", "validate", str(f)])
    msg = assert_user_error(out, f)
    quoted = msg[msg.index("'"):].split(" is not", 1)[0]
    assert len(quoted) <= 60 and "…" in quoted, msg
    assert "y" * 20 not in msg and len(msg) < 400, msg


def test_shipped_specs_and_worlds_still_resolve_from_the_checkout(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.chdir(ROOT)
    out = invoke(["spec", "validate", "specs/abstract/navigation.yaml", "specs/learn/navigation_time.yaml",
                  "data/worlds/kitchen.yaml", "plans/set_table.yaml"])
    assert out.exit_code == 0, out.output


def test_allowed_roots_is_the_rule(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The named file's directory, its project by roll's layout, the package: never the cwd."""
    from roll_cli.spec.files import PACKAGE_DIR, allowed_roots

    (tmp_path / "a" / "b").mkdir(parents=True)
    named = tmp_path / "a" / "b" / "x.yaml"
    named.write_text("x: 1")
    monkeypatch.chdir(tmp_path / "a")
    assert allowed_roots(named) == ((tmp_path / "a" / "b").resolve(), PACKAGE_DIR)  # the cwd plays no part
    monkeypatch.chdir(ROOT)
    assert allowed_roots(named) == ((tmp_path / "a" / "b").resolve(), PACKAGE_DIR)
    link = tmp_path / "link.yaml"
    link.symlink_to(named)
    assert allowed_roots(link)[0] == (tmp_path / "a" / "b").resolve()  # the named file's symlinks followed
    proj = (tmp_path / "proj").resolve()
    layout = {proj / "plans", proj / "specs", proj / "worlds", proj / "robots", PACKAGE_DIR}
    spec = tmp_path / "proj" / "specs" / "learn" / "y.yaml"
    spec.parent.mkdir(parents=True)
    spec.write_text("x: 1")
    assert allowed_roots(spec)[0] == proj / "specs" and set(allowed_roots(spec)) == layout  # learn/ reaches specs/
    world = tmp_path / "proj" / "worlds" / "w.yaml"
    world.parent.mkdir(parents=True)
    world.write_text("x: 1")
    assert allowed_roots(world)[0] == proj / "worlds" and set(allowed_roots(world)) == layout
    assert not any(proj.is_relative_to(r) for r in allowed_roots(world))  # never the project folder itself
    loose = tmp_path / "abstract" / "z.yaml"  # spec folders without a specs/ above them reach their parent
    loose.parent.mkdir()
    loose.write_text("x: 1")
    assert allowed_roots(loose) == (tmp_path.resolve(), PACKAGE_DIR)


def test_a_plan_in_a_home_folder_cannot_reach_the_home_folder(tmp_path: Path) -> None:
    """``~/plans/p.yaml`` may import from ``~/plans`` or ``~/specs``, never ``~/.ssh``."""
    home = tmp_path / "home"
    (home / ".ssh").mkdir(parents=True)
    (home / ".ssh" / "id.yaml").write_text(f"key: {SECRET}\n")
    (home / "plans").mkdir()
    plan = home / "plans" / "p.yaml"
    plan.write_text("imports: [../.ssh/id.yaml]\n" + PLAN_BODY)
    msg = assert_user_error(invoke(["spec", "validate", str(plan)]), plan)
    assert "outside" in msg and "s3cr3t" not in msg


# -- item 3: alias bombs ------------------------------------------------------------------


def _bomb(width: int, depth: int, style: str) -> str:
    """A billion-laughs document: ``depth`` levels, each aliasing the one below ``width`` times."""
    lines = [f"l0: &l0 [{', '.join(['lol'] * width)}]"]
    for i in range(1, depth):
        if style == "flow":
            lines.append(f"l{i}: &l{i} [{', '.join([f'*l{i - 1}'] * width)}]")
        elif style == "block":
            lines.append(f"l{i}: &l{i}\n" + "\n".join(f"  - *l{i - 1}" for _ in range(width)))
        else:  # mappings
            lines.append(f"l{i}: &l{i} {{{', '.join(f'k{j}: *l{i - 1}' for j in range(width))}}}")
    return "\n".join(lines) + "\n"


#: The node budget (roll_cli.spec.loader.MAX_NODES).
MAX_NODES = 1_000_000
BOMB = _bomb(9, 9, "flow")  # about 420 bytes, 10^9 values after expansion


def test_the_bomb_of_the_issue_is_small() -> None:
    assert len(BOMB) < 500


@settings(max_examples=60, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck))
@given(width=st.integers(2, 12), depth=st.integers(2, 14), style=st.sampled_from(["flow", "block", "map"]),
       under=st.sampled_from(["plans", "automata", "abstraction", "learning-problem", "world", None]))
def test_alias_bombs_are_refused_in_linear_time(width: int, depth: int, style: str, under: str | None) -> None:
    """Random anchor/alias documents: refused (more than MAX_NODES values) or loaded, each in
    under 0.2 s, whatever their structure."""
    text = _bomb(width, depth, style)
    if under is not None:
        text = f"{under}:\n" + "".join(f"  {ln}\n" for ln in text.splitlines())
    expanded = sum(width ** i for i in range(depth + 1)) + width * depth
    t0 = time.perf_counter()
    try:
        load_yaml_text(text, file="bomb.yaml")
        refused = False
    except SpecError as exc:
        refused = True
        assert exc.file == "bomb.yaml" and exc.line is not None
    took = time.perf_counter() - t0
    assert took < 0.2, (took, width, depth, style)
    if expanded > 3 * MAX_NODES:
        assert refused


@pytest.mark.timeout(60)
def test_alias_bomb_through_every_yaml_input(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """``spec validate``, ``run``, ``collect``, ``abstract``, ``learn``, ``--world`` and
    ``--args``: exit 2, one line, quickly, nothing written."""
    monkeypatch.chdir(tmp_path)
    p = make_project(tmp_path)
    bomb = tmp_path / "bomb.yaml"
    bomb.write_text(BOMB)
    invoke(["spec", "validate", str(p.spec)])  # warm the imports
    flow_bomb = "{" + BOMB.strip().replace("\n", ", ") + "}"
    cases = [["spec", "validate", str(bomb)],
             ["run", str(bomb), "--world", "toy", "--store", str(p.db)],
             ["run", str(p.plan), "--world", "toy", "--store", str(p.db), "--args", flow_bomb],
             ["collect", "--spec", str(bomb), "--plan", str(p.plan), "--world", "toy", "--store", str(p.db)],
             ["abstract", "--spec", str(bomb), "--store", str(p.db)],
             ["learn", "--spec", str(bomb), "--store", str(p.db)],
             ["run", str(p.plan), "--world", str(bomb), "--store", str(p.db)]]
    for args in cases:
        t0 = time.perf_counter()
        out = invoke(args)
        took = time.perf_counter() - t0
        assert_user_error(out)
        assert "alias" in out.output, out.output
        assert took < 2.0, (args, took)
    assert not p.db.exists()


# -- item 6: every path-taking option, given a path of the wrong kind ---------------------

#: Every parameter of every command, classified: ``None`` for one that takes no path, else
#: the kinds of path it must refuse ("in": a file roll reads; "out": a file it writes;
#: "outdir": a directory it writes into; "store": the store).
PATH_PARAMS: dict[str, str] = {
    "run plan": "in", "run world": "in", "run learned": "in", "run store": "store",
    "collect spec": "in", "collect plan": "in", "collect world": "in", "collect learned": "in",
    "collect store": "store",
    "abstract spec": "in", "abstract store": "store",
    "learn spec": "in", "learn store": "store",
    "evaluate model": "in", "evaluate plan": "in", "evaluate world": "in", "evaluate store": "store",
    "agenda store": "store", "agenda out": "outdir",
    "spec validate files": "in", "spec validate learned": "in",
    "spec show file": "in",
    "world show out": "out", "world show world": "in", "world show store": "store",
    "experiment figure7 out": "outdir",
    "store init store": "store", "store upgrade store": "store", "store runs store": "store",
    "store show store": "store", "store stats store": "store", "store export store": "store",
    "store export out": "out", "store prune store": "store",
    "model spec": "in", "model out": "out", "model store": "store",
    "model simulate file": "in", "model simulate compare": "in", "model simulate world": "in",
    "model simulate spec": "in", "model simulate store": "store", "spec validate plan": "in", "spec validate world": "in",
    "experiment figure7 world": "in",
    "init directory": "outdir", "store campaigns store": "store",
    "report out": "outdir", "report store": "store", "report figure7": "in",
    "models list store": "store", "models show store": "store", "models pin store": "store",
    "models unpin store": "store",
}
#: Parameters that take no path (names of plans and automata, numbers, flags, text).
NOT_PATHS = {"plan_name", "args", "seed", "gui", "record_all", "trace", "json_out", "runs", "lock_wait",
             "fit_budget", "baseline", "min_count", "alpha", "correction", "force", "fmt", "run_id", "seeds",
             "iterations", "switch_at", "jobs", "artificial", "limit", "ref", "show_all", "automaton",
             "spec_hash", "older_than", "keep_last", "models_keep", "model_name", "drop_task_trees",
             "sampler", "chain", "sim_runs", "allow_training_runs", "all_fluents",
             "strict", "abstraction", "version", "executor", "ray_address", "resume"}
NAME_NOT_PATH = {"agenda plan", "model plan", "models list name", "models pin name", "models unpin name"}  # a plan's name (model: name or file, matched, never read)


def _commands() -> list[tuple[str, object]]:
    out = []

    def walk(c: object, prefix: list[str]) -> None:
        if hasattr(c, "commands"):
            for n, sub in c.commands.items():  # type: ignore[attr-defined]
                walk(sub, [*prefix, n])
            if prefix and getattr(c, "callback", None):
                out.append((" ".join(prefix), c))
        else:
            out.append((" ".join(prefix), c))

    walk(typer.main.get_command(app), [])
    return out


def test_every_parameter_is_classified() -> None:
    """A new option taking a path must be added to PATH_PARAMS (and so be tested below)."""
    seen = set()
    for name, cmd in _commands():
        for prm in cmd.params:  # type: ignore[attr-defined]
            key = f"{name} {prm.name}"
            assert key in PATH_PARAMS or prm.name in NOT_PATHS or key in NAME_NOT_PATH, f"unclassified: {key}"
            seen.add(key)
    assert set(PATH_PARAMS) <= seen, set(PATH_PARAMS) - seen


KINDS_IN = ["directory", "fifo", "dev-zero", "dangling-symlink", "symlink-loop", "missing", "unreadable"]
KINDS_OUT = ["directory", "fifo", "dev-zero"]
KINDS_STORE = ["directory", "fifo", "dev-zero"]


def _bad_path(kind: str, d: Path) -> Path:
    p = d / f"bad-{kind}.yaml"
    if kind == "directory":
        p.mkdir()
    elif kind == "fifo":
        os.mkfifo(p)
    elif kind == "dev-zero":
        p.symlink_to("/dev/zero")
    elif kind == "dangling-symlink":
        p.symlink_to(d / "no-such-target.yaml")
    elif kind == "symlink-loop":
        p.symlink_to(d / f"bad-{kind}.yaml")
    elif kind == "unreadable":
        if os.geteuid() == 0:
            pytest.skip("tests run as root, and root reads a file of mode 000 (CAP_DAC_OVERRIDE); "
                        "test_unreadable_file_as_another_user covers it in a process without root")
        p.write_text(PLAN_BODY)
        p.chmod(0)
    return p


_BASE: dict[str, Path] = {}


def _fixture_project(root: Path) -> dict[str, Path]:
    """A trained toy project: store with runs, abstract rows and a model; a model JSON."""
    if "root" not in _BASE:
        import tempfile

        base = Path(tempfile.mkdtemp(prefix="roll-paths-"))
        p = make_project(base)
        cwd = Path.cwd()
        os.chdir(base)
        try:
            for args in (["collect", "--spec", str(p.spec), "--plan", str(p.plan), "--world", "toy", "--runs", "3",
                          "--store", str(p.db)],
                         ["learn", "--spec", str(p.learning), "--store", str(p.db)],
                         ["model", "--automaton", "navigation", "--store", str(p.db), "--out",
                          str(base / "model.json")]):
                out = invoke(args)
                assert out.exit_code == 0, out.output
        finally:
            os.chdir(cwd)
        (base / "world.yaml").write_text((ROOT / "data" / "worlds" / "kitchen.yaml").read_text()
                                         .replace("urdf: ../robots/b21.urdf", f"urdf: {ROOT / 'data/robots/b21.urdf'}"))
        _BASE["root"] = base
    base = _BASE["root"]
    for f in base.rglob("*"):
        if f.is_file() and not f.name.startswith("roll.db-"):
            dst = root / f.relative_to(base)
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy(f, dst)
    return {"plan": root / "plan.yaml", "spec": root / "specs" / "nav.yaml",
            "abstraction": root / "specs" / "abstract" / "nav.yaml", "learning": root / "specs" / "learn" / "nav.yaml",
            "db": root / "roll.db", "model": root / "model.json", "world": root / "world.yaml", "root": root}


def _base_args(command: str, f: dict[str, Path]) -> dict[str, list[str]]:
    """A valid command line per command, as option -> values (positional: key '')."""
    db = str(f["db"])
    toy = ["toy"]
    return {
        "run": {"": [str(f["plan"])], "--world": toy, "--store": [db]},
        "collect": {"--spec": [str(f["spec"])], "--plan": [str(f["plan"])], "--world": toy, "--store": [db]},
        "abstract": {"--spec": [str(f["abstraction"])], "--store": [db]},
        "learn": {"--spec": [str(f["learning"])], "--store": [db]},
        "evaluate": {"--model": [str(f["learning"])], "--plan": [str(f["plan"])], "--world": toy, "--store": [db]},
        "agenda": {"--store": [db], "--out": [str(f["root"] / "agenda-out")]},
        "spec validate": {"": [str(f["spec"])]},
        "spec show": {"": [str(f["spec"])]},
        "world show": {"--out": [str(f["root"] / "map.png")], "--world": [str(f["world"])]},
        "experiment figure7": {"--out": [str(f["root"] / "fig")], "--iterations": ["1"], "--seeds": ["1"]},
        "store init": {"--store": [db]}, "store upgrade": {"--store": [db]}, "store runs": {"--store": [db]},
        "store show": {"": ["1"], "--store": [db]}, "store stats": {"--store": [db]},
        "store export": {"-a": ["navigation"], "--store": [db], "--out": [str(f["root"] / "out.csv")]},
        "store prune": {"--keep-last": ["1000"], "--store": [db]}, "store campaigns": {"--store": [db]},
        "model": {"--automaton": ["navigation"], "--store": [db], "--out": [str(f["root"] / "m2.json")]},
        "model simulate": {"": [str(f["model"])], "--runs": ["10"]},
        "init": {"": [str(f["root"] / "proj")]},
        "report": {"--store": [db], "--out": [str(f["root"] / "rep")]},
        "models list": {"--store": [db]}, "models show": {"": ["navigation_time"], "--store": [db]},
        "models pin": {"": ["navigation_time", "1"], "--store": [db]}, "models unpin": {"": ["navigation_time"], "--store": [db]},
    }[command]


def _option(command: str, param: str) -> str:
    for name, cmd in _commands():
        if name == command:
            for prm in cmd.params:  # type: ignore[attr-defined]
                if prm.name == param:
                    opts = [o for o in prm.opts if o.startswith("--")]
                    return opts[0] if opts else ""
    raise AssertionError((command, param))


#: Known failures left for their owners (strict: a fix turns them into XPASS, and the
#: mark must then go). None at the moment.
_KNOWN: dict[tuple[str, str], str] = {}


def _cases() -> list[object]:
    out: list[object] = []
    for key, role in PATH_PARAMS.items():
        command, param = key.rsplit(" ", 1)
        kinds = {"in": KINDS_IN, "out": KINDS_OUT, "outdir": ["fifo", "dev-zero"], "store": KINDS_STORE}[role]
        for k in kinds:
            why = _KNOWN.get((key, k)) or (_KNOWN.get(("store", k)) if role == "store" else None)
            marks = [pytest.mark.xfail(reason=why, strict=True), pytest.mark.timeout(5)] if why else []
            out.append(pytest.param(command, param, k, marks=marks))
    return out


@pytest.mark.timeout(120)
@pytest.mark.parametrize(("command", "param", "kind"), _cases())
def test_every_path_option_refuses_a_path_of_the_wrong_kind(command: str, param: str, kind: str, tmp_path: Path,
                                                           monkeypatch: pytest.MonkeyPatch) -> None:
    f = _fixture_project(tmp_path)
    monkeypatch.chdir(tmp_path)
    opt = _option(command, param)
    args = _base_args(command, f)
    if command == "model simulate" and param in ("compare", "world", "spec", "store"):
        args.update({"--compare": [str(f["plan"])], "--world": ["toy"], "--spec": [str(f["spec"])],
                     "--store": [str(f["db"])], "--runs": ["1"], "--simulations": ["100"]})
    if command == "spec validate" and param == "learned":
        args[""] = [str(f["plan"])]
    if command == "world show" and param == "store":
        args["--run"] = ["1"]  # without --run, world show reads no store
    bad = _bad_path(kind, tmp_path)
    args[opt] = [str(bad)]
    argv = command.split()
    for o, vals in args.items():
        for v in vals:
            argv += [o, v] if o else [v]
    before_tree = _tree(tmp_path)
    md5 = _md5(f["db"])
    t0 = time.perf_counter()
    out = invoke(argv)
    took = time.perf_counter() - t0
    assert out.exit_code == 2, (argv, out.output)
    assert_user_error(out)
    assert took < 1.0, (argv, took)
    assert _md5(f["db"]) == md5, "the store changed"
    assert _tree(tmp_path) == before_tree, "a file was created, changed or removed"


def test_unreadable_file_as_another_user(tmp_path: Path) -> None:
    """A spec the process may not read: exit 2, one line (run without root via setpriv)."""
    import subprocess
    import sys

    setpriv = shutil.which("setpriv")
    if os.geteuid() != 0 or setpriv is None:
        pytest.skip("needs root and setpriv to drop privileges")
    d = tmp_path / "u"
    d.mkdir()
    d.chmod(0o755)
    tmp_path.chmod(0o755)
    f = d / "plan.yaml"
    f.write_text(PLAN_BODY)
    f.chmod(0)
    res = subprocess.run([setpriv, "--reuid=65534", "--regid=65534", "--clear-groups", sys.executable, "-m",
                          "roll_cli.cli.app", "spec", "validate", str(f)], capture_output=True, text=True, timeout=60,
                         cwd=ROOT, env={**os.environ, "HOME": str(d)}, check=False)
    assert res.returncode == 2, (res.returncode, res.stdout, res.stderr)
    lines = [ln for ln in (res.stdout + res.stderr).splitlines() if ln.startswith("error:")]
    assert len(lines) == 1 and str(f) in lines[0] and "permission denied" in lines[0].lower(), res.stderr


# -- fuzzing: symlinks among generated files ------------------------------------------------

SECRET = "-----BEGIN OPENSSH PRIVATE KEY----- s3cr3t-material"


@pytest.mark.timeout(300)
@settings(max_examples=30, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(st.data())
def test_symlinks_among_generated_plan_files(tmp_path_factory: pytest.TempPathFactory, data: st.DataObject) -> None:
    """A tree of plan files importing each other, some through symlinks: to each other, to
    themselves (loops), to a directory, to a secret outside the project, or dangling.
    ``spec validate`` and ``run`` of the root either succeed or exit 2 with one line, in
    under a second each, never showing a byte of the secret."""
    root = tmp_path_factory.mktemp("links")
    proj = root / "proj"
    proj.mkdir()
    (root / "secret.yaml").write_text(f"key: {SECRET}\n")
    n = data.draw(st.integers(2, 5), label="files")
    names = [f"p{i}.yaml" for i in range(n)]
    for i, name in enumerate(names):
        imports = data.draw(st.lists(st.sampled_from([*names, "link0.yaml", "link1.yaml", "secret.yaml",
                                                      "../secret.yaml"]), max_size=3, unique=True),
                            label=f"imports of {name}")
        body = (f"imports: [{', '.join(imports)}]\n" if imports else "") + (
            f"plans:\n  main{i}:\n    body:\n      - wait: 1\n")
        (proj / name).write_text(body)
    for j in range(2):
        target = data.draw(st.sampled_from(["p0.yaml", f"link{1 - j}.yaml", f"link{j}.yaml", "../secret.yaml",
                                            "nowhere.yaml", "."]), label=f"link{j}")
        (proj / f"link{j}.yaml").symlink_to(target)
    if data.draw(st.booleans(), label="secret linked in"):
        (proj / "secret.yaml").symlink_to(root / "secret.yaml")
    for args in (["spec", "validate", str(proj / "p0.yaml")],
                 ["run", str(proj / "p0.yaml"), "--world", "toy", "--plan-name", "main0", "--store",
                  str(root / "s.db"), "--no-trace"]):
        t0 = time.perf_counter()
        out = invoke(args)
        took = time.perf_counter() - t0
        assert out.exit_code in (0, 2), (args, out.output)
        if out.exit_code == 2:
            assert_user_error(out)
        assert "s3cr3t" not in out.output and "BEGIN" not in out.output, out.output
        assert took < (1.0 if out.exit_code == 2 else 20.0), (args, took)  # a refusal is quick
        if out.exit_code == 2:
            break  # what validate refuses, run refuses too (checked by test_validate_equals_collect)
