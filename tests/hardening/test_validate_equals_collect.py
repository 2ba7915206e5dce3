"""`roll spec validate` runs the check `roll collect` runs (issue 12, item 12): every
experience-spec mistake that collect refuses before its first run, validate refuses with
the same message, given the same plan and world (`--plan`, `--world`); the mistakes that
need no plan are refused without one too. Before, `local("no_such_variable")` passed
validate and was refused by collect."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.hardening.helpers import assert_user_error, invoke, make_project

# Each mistake replaces the `begin:` data of the toy project's navigation automaton (or
# its anchor); `needs_plan`: only knowable with the plan (locals of a plan's task).
HEAD = "automata:\n  - automaton: navigation\n    invariant: {plan-execution: navigate}\n"
TOUR = "automata:\n  - automaton: touring\n    invariant: {plan-execution: tour}\n"
END = "    end:\n      outcome: status()\n"

MISTAKES: list[tuple[str, str, bool]] = [
    ("unknown local of a primitive", HEAD + "    begin:\n      x: local(\"no_such_variable\")\n" + END, False),
    ("unknown local of a plan", TOUR + "    begin:\n      x: local(\"no_such_variable\")\n" + END, True),
    ("unknown enclosing automaton", HEAD + "    begin:\n      x: local(\"goal\", \"nowhere\")\n" + END, False),
    ("unknown fluent", HEAD + "    begin:\n      x: fluent(\"no_such_fluent\")\n" + END, False),
    ("unknown function", HEAD + "    begin:\n      x: no_such_function(1)\n" + END, False),
    ("bare name", HEAD + "    begin:\n      x: robot\n" + END, False),
    ("syntax error", HEAD + "    begin:\n      x: \"pose((\"\n" + END, False),
    ("end-only source in begin", HEAD + "    begin:\n      x: status()\n" + END, False),
    ("parent in a root automaton", HEAD + "    begin:\n      x: parent(\"start\")\n" + END, False),
    ("unknown begin datum", HEAD + "    begin:\n      x: 1\n    end:\n      y: begin(\"nope\")\n", False),
    ("schema violation", HEAD + "    begin:\n      x: 1\n    colour: red\n", False),
]


def _project(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, text: str) -> tuple[Path, Path, Path]:
    p = make_project(tmp_path)
    monkeypatch.chdir(p.root)  # a user works in their project
    p.spec.write_text(text)
    return p.spec, p.plan, p.db


@pytest.mark.parametrize(("name", "text", "needs_plan"), MISTAKES, ids=[m[0] for m in MISTAKES])
def test_validate_refuses_what_collect_refuses_with_the_same_message(name: str, text: str, needs_plan: bool,
                                                                     tmp_path: Path,
                                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    spec, plan, db = _project(tmp_path, monkeypatch, text)
    collected = assert_user_error(invoke(["collect", "--spec", str(spec), "--plan", str(plan), "--world", "toy",
                                          "--store", str(db)]), spec)
    assert not db.exists(), "collect refused the spec but left a store"
    validated = assert_user_error(invoke(["spec", "validate", str(spec), "--plan", str(plan), "--world", "toy"]),
                                  spec)
    assert validated == collected, (name, collected, validated)
    without_plan = invoke(["spec", "validate", str(spec), "--world", "toy"])
    if needs_plan:
        assert without_plan.exit_code == 0, without_plan.output  # unknowable without the plan: not guessed
    else:
        assert assert_user_error(without_plan, spec) == collected, (name, collected, without_plan.output)


def test_the_issue_reproduction_fails_validate_in_the_default_kitchen(tmp_path: Path,
                                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    """`local("no_such_variable")` of a `navigate` task, validated as in the issue (no
    options): refused with collect's message (`navigate`'s locals are its parameters)."""
    spec, _plan, _db = _project(tmp_path, monkeypatch, MISTAKES[0][1])
    msg = assert_user_error(invoke(["spec", "validate", str(spec)]), f"{spec}:5:")
    assert "unknown local 'no_such_variable' of 'navigate' (known: goal)" in msg, msg


def test_a_good_spec_passes_both(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    p = make_project(tmp_path)
    monkeypatch.chdir(p.root)
    assert invoke(["spec", "validate", str(p.spec), "--plan", str(p.plan), "--world", "toy"]).exit_code == 0
    assert invoke(["spec", "validate", str(p.spec)]).exit_code == 0
    out = invoke(["collect", "--spec", str(p.spec), "--plan", str(p.plan), "--world", "toy", "--store", str(p.db)])
    assert out.exit_code == 0, out.output
