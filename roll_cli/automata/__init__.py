"""Experience automata: hierarchical hybrid automata anchored in the plan and the world.

Specs (YAML) are loaded into frozen :class:`ExperienceSpec` trees; an
:class:`AutomataListener` runs them beside a plan (it is a
:class:`~roll_cli.plan.listener.PlanListener`) and yields
:class:`~roll_cli.core.records.Experience` records. See ``docs/automata.md``.
"""

from roll_cli.automata.render import render_tree, to_mermaid
from roll_cli.automata.runtime import AutomataListener, AutomatonError, snapshot
from roll_cli.automata.spec import (
    DEFAULT_RATE,
    SOURCE_FUNCTIONS,
    AutomatonSpec,
    DatumSpec,
    ExperienceSpec,
    Invariant,
    PlanSites,
    compile_task_path,
    load_experience_spec,
    load_experience_text,
    plan_sites,
)

__all__ = [
    "DEFAULT_RATE",
    "SOURCE_FUNCTIONS",
    "AutomataListener",
    "AutomatonError",
    "AutomatonSpec",
    "DatumSpec",
    "ExperienceSpec",
    "Invariant",
    "PlanSites",
    "compile_task_path",
    "load_experience_spec",
    "load_experience_text",
    "plan_sites",
    "render_tree",
    "to_mermaid",
    "snapshot",
]
