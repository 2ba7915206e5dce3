"""Show an experience spec: a rich tree for the terminal and a Mermaid diagram for docs."""

from __future__ import annotations

from rich.markup import escape
from rich.tree import Tree

from .spec import AutomatonSpec, DatumSpec, ExperienceSpec


def _data_line(kind: str, data: tuple[DatumSpec, ...], rate: float | None = None) -> str:
    head = f"{kind} @ {rate:g} Hz" if rate is not None else kind
    items = "; ".join(f"{escape(d.name)} = {escape(d.source)}" for d in data)
    return f"[dim]{head}:[/] {items}"


def _add(tree: Tree, a: AutomatonSpec) -> None:
    label = f"[bold]{escape(a.name)}[/]  [cyan]{escape(a.invariant.describe())}[/]"
    if a.guard is not None:
        label += f"  [yellow]guard: {escape(a.guard.source)}[/]"
    node = tree.add(label)
    if a.begin:
        node.add(_data_line("begin", a.begin))
    if a.interval:
        node.add(_data_line("interval", a.interval, a.rate))
    if a.end:
        node.add(_data_line("end", a.end))
    for c in a.children:
        _add(node, c)


def render_tree(spec: ExperienceSpec) -> Tree:
    """The automaton hierarchy of ``spec`` as a rich tree: anchors, guards and data.

    Args:
        spec: A loaded experience spec.

    Returns:
        A :class:`rich.tree.Tree` to print with a rich console.
    """
    tree = Tree(f"[bold]{escape(spec.name)}[/]  [dim]{escape(spec.file)} sha256:{spec.content_hash[:12]}[/]")
    for a in spec.automata:
        _add(tree, a)
    return tree


def _mm(text: str) -> str:
    """Escape text for a quoted Mermaid label."""
    return (text.replace("&", "#amp;").replace('"', "#quot;").replace("<", "#lt;")
            .replace(">", "#gt;"))


def to_mermaid(spec: ExperienceSpec) -> str:
    """The automaton hierarchy as a Mermaid flowchart (one box per automaton with its
    anchor and data names; arrows from parent to children).

    Args:
        spec: A loaded experience spec.

    Returns:
        Mermaid source text, starting with ``flowchart TD``.
    """
    lines = ["flowchart TD"]
    ids: dict[str, str] = {}

    def walk(a: AutomatonSpec, parent_id: str | None) -> None:
        nid = f"a{len(ids)}"
        ids[a.path] = nid
        parts = [f"<b>{_mm(a.name)}</b>", _mm(a.invariant.describe())]
        if a.guard is not None:
            parts.append("guard: " + _mm(a.guard.source))
        for kind, data in (("begin", a.begin), ("interval", a.interval), ("end", a.end)):
            if data:
                head = f"{kind} @ {a.rate:g} Hz" if kind == "interval" else kind
                parts.append(f"{head}: " + ", ".join(_mm(d.name) for d in data))
        lines.append(f'  {nid}["{"<br/>".join(parts)}"]')
        if parent_id is not None:
            lines.append(f"  {parent_id} --> {nid}")
        for c in a.children:
            walk(c, nid)

    for root in spec.automata:
        walk(root, None)
    return "\n".join(lines) + "\n"
