"""Abstraction: raw experiences -> abstract experiences, a transformation of the automaton
(filter activations, combine and split child modes, join parent and child data, compute
features with the safe expression language). Pure: the stages read and write the store."""

from roll_cli.abstraction.engine import (
    PARENT_PREFIX,
    ROW_FUNCTIONS,
    Abstraction,
    AbstractRow,
    ApplyResult,
    InputConversion,
    check_abstraction,
    compile_chain,
)
from roll_cli.abstraction.rows import (
    META_COLUMNS,
    SourceRow,
    experience_columns,
    mode_of,
    row_from_experience,
    row_from_stored,
)
from roll_cli.abstraction.spec import (
    AbstractionSpec,
    AbstractSource,
    JoinTake,
    RawSource,
    Step,
    StepKind,
    canonical_hash,
    load_abstraction_spec,
    load_chain,
    parse_abstraction,
    resolve_ref,
)

__all__ = [
    "META_COLUMNS",
    "PARENT_PREFIX",
    "ROW_FUNCTIONS",
    "AbstractRow",
    "AbstractSource",
    "Abstraction",
    "AbstractionSpec",
    "ApplyResult",
    "InputConversion",
    "JoinTake",
    "RawSource",
    "SourceRow",
    "Step",
    "StepKind",
    "canonical_hash",
    "check_abstraction",
    "compile_chain",
    "experience_columns",
    "load_abstraction_spec",
    "load_chain",
    "mode_of",
    "parse_abstraction",
    "resolve_ref",
    "row_from_experience",
    "row_from_stored",
]
