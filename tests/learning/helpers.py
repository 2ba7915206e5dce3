"""Build learning problems for tests from the factories' abstraction and spec texts."""

from __future__ import annotations

from pathlib import Path

from roll_cli.abstraction import Abstraction, SourceRow, compile_chain, load_chain, row_from_experience
from roll_cli.learning import LearningProblem, load_learning_spec, make_problem
from tests.abstraction.factories import NAV_ABSTRACTION, NAV_LEARNING, write_yaml


def nav_problem(tmp_path: Path, learning_text: str = NAV_LEARNING) -> tuple[LearningProblem, Abstraction]:
    """The test navigation problem compiled without a store."""
    write_yaml(tmp_path / "abstract" / "nav.yaml", NAV_ABSTRACTION)
    lp = write_yaml(tmp_path / "learn" / "nav_time.yaml", learning_text)
    spec = load_learning_spec(lp)
    a = compile_chain(load_chain(tmp_path / "abstract" / "nav.yaml"), "raw1")
    conv = a.conversion(spec.params, spec.features, file=spec.file)
    return make_problem(spec, conv, a.name, a.content_hash, a.lineage, a.code_hash), a


def rows_of(exps) -> list[SourceRow]:
    """Source rows of root experiences."""
    return [row_from_experience(e, id=e.key, run_id=1, plan="p") for e in exps]


def training_rows(a: Abstraction, exps):
    """(source id, features, collected_at) rows as the learn stage hands them to train()."""
    return [(r.source_id, dict(r.features), r.collected_at) for r in a.apply(rows_of(exps)).rows]
