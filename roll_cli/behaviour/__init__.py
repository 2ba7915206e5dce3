"""Behaviour models and the learning agenda (beyond the paper's experiments).

* :mod:`~roll_cli.behaviour.model`: learn a probabilistic hierarchical hybrid automaton
  (PHHA) from stored experience trees; Mermaid and DOT renderings.
* :mod:`~roll_cli.behaviour.simulate`: Monte Carlo sampling of a PHHA and its
  calibration against real runs.
* :mod:`~roll_cli.behaviour.agenda`: tasks that fail or take longer in one context,
  with statistical tests, and experience spec skeletons anchored to that context.
* :mod:`~roll_cli.behaviour.spec`: the ``behaviour-model:`` spec of conditional tables.

Pure logic: the stages (``roll_cli.stages.model``, ``roll_cli.stages.agenda``) open the
store and hand data in. See docs/behaviour.md.
"""

from roll_cli.behaviour.agenda import (
    Agenda,
    Finding,
    TaskObs,
    analyse,
    anchor_pattern,
    glob_match,
    observations,
)
from roll_cli.behaviour.model import (
    END,
    FORMAT,
    START,
    Activation,
    activations_from_experiences,
    check_model,
    learn_phha,
    outcome_category,
    to_dot,
    to_mermaid,
)
from roll_cli.behaviour.simulate import calibration, simulate
from roll_cli.behaviour.spec import (
    BehaviourSpec,
    Condition,
    compile_condition,
    learned_specs_of,
    load_behaviour_spec,
)

__all__ = [
    "END",
    "FORMAT",
    "START",
    "Activation",
    "Agenda",
    "BehaviourSpec",
    "Condition",
    "Finding",
    "TaskObs",
    "activations_from_experiences",
    "analyse",
    "anchor_pattern",
    "calibration",
    "check_model",
    "compile_condition",
    "glob_match",
    "learn_phha",
    "learned_specs_of",
    "load_behaviour_spec",
    "observations",
    "outcome_category",
    "simulate",
    "to_dot",
    "to_mermaid",
]
