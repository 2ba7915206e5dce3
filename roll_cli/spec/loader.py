"""Safe YAML loading that remembers where every value came from.

Mappings load as :class:`LineDict` and sequences as :class:`LineList`: plain ``dict`` and
``list`` subclasses that also carry the 1-based line of each key or item, so that schema
errors and unknown names can point at the exact line. Only ``yaml.SafeLoader`` is used:
tags that construct Python objects are refused.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from roll_cli.core.errors import SpecError

#: Refuse files larger than this (bytes): specs are small, a huge file is a mistake or an attack.
MAX_FILE_BYTES = 4 * 1024 * 1024
#: Refuse documents nested deeper than this.
MAX_DEPTH = 64


class LineDict(dict):
    """A dict that knows the line of each key (``lines``) and its own (``line``)."""

    __slots__ = ("line", "lines")

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.line: int | None = None
        self.lines: dict[Any, int] = {}


class LineList(list):
    """A list that knows the line of each item (``lines``) and its own (``line``)."""

    __slots__ = ("line", "lines")

    def __init__(self, *args: Any) -> None:
        super().__init__(*args)
        self.line: int | None = None
        self.lines: list[int] = []


class _Loader(yaml.SafeLoader):
    """SafeLoader that builds LineDict/LineList and checks depth."""


def _construct_mapping(loader: _Loader, node: yaml.MappingNode) -> LineDict:
    d = LineDict()
    d.line = node.start_mark.line + 1
    loader.flatten_mapping(node)
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node, deep=True)
        try:
            hash(key)
        except TypeError as exc:
            raise yaml.constructor.ConstructorError(
                None, None, "found an unhashable key", key_node.start_mark
            ) from exc
        if key in d:
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r}", key_node.start_mark
            )
        d[key] = loader.construct_object(value_node, deep=True)
        d.lines[key] = key_node.start_mark.line + 1
    return d


def _construct_sequence(loader: _Loader, node: yaml.SequenceNode) -> LineList:
    out = LineList(loader.construct_object(child, deep=True) for child in node.value)
    out.line = node.start_mark.line + 1
    out.lines = [child.start_mark.line + 1 for child in node.value]
    return out


_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)
_Loader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_SEQUENCE_TAG, _construct_sequence)


def _check_depth(node: yaml.Node, file: str, depth: int = 0) -> None:
    if depth > MAX_DEPTH:
        raise SpecError(f"document is nested deeper than {MAX_DEPTH} levels", file=file,
                        line=node.start_mark.line + 1)
    if isinstance(node, yaml.MappingNode):
        for k, v in node.value:
            _check_depth(k, file, depth + 1)
            _check_depth(v, file, depth + 1)
    elif isinstance(node, yaml.SequenceNode):
        for v in node.value:
            _check_depth(v, file, depth + 1)


def load_yaml_text(text: str, file: str = "<string>") -> Any:
    """Parse one YAML document safely, with line numbers.

    Raises:
        SpecError: malformed YAML, a tag that constructs objects, duplicate keys, too deep.
    """
    if len(text) > MAX_FILE_BYTES:
        raise SpecError(f"file is larger than {MAX_FILE_BYTES} bytes", file=file)
    try:
        loader = _Loader(text)
        try:
            node = loader.get_single_node()
            if node is None:
                raise SpecError("the file is empty", file=file, line=1)
            _check_depth(node, file)
            return loader.construct_document(node)
        finally:
            loader.dispose()
    except SpecError:
        raise
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = mark.line + 1 if mark else None
        problem = exc.problem or exc.context or "malformed YAML"
        if "could not determine a constructor" in str(exc):
            problem = f"YAML tags that construct objects are not allowed ({problem.split('tag')[-1].strip()})"
        raise SpecError(f"malformed YAML: {problem}", file=file, line=line) from None
    except yaml.YAMLError as exc:
        raise SpecError(f"malformed YAML: {exc}", file=file) from None
    except RecursionError:
        raise SpecError("document is nested too deeply", file=file) from None


def load_yaml(path: str | Path) -> Any:
    """Read and parse a YAML file safely (see :func:`load_yaml_text`)."""
    p = Path(path)
    try:
        size = p.stat().st_size
        if size > MAX_FILE_BYTES:
            raise SpecError(f"file is larger than {MAX_FILE_BYTES} bytes", file=str(path))
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise SpecError("no such file", file=str(path)) from None
    except IsADirectoryError:
        raise SpecError("is a directory, not a file", file=str(path)) from None
    except UnicodeDecodeError:
        raise SpecError("is not UTF-8 text", file=str(path)) from None
    return load_yaml_text(text, file=str(path))


def line_of(doc: Any, path: list[Any] | tuple[Any, ...]) -> int | None:
    """The line of the value at ``path`` (keys and indexes) inside a loaded document.

    Falls back to the nearest enclosing value whose line is known.
    """
    line = getattr(doc, "line", None)
    cur = doc
    for step in path:
        if isinstance(cur, LineDict) and step in cur:
            line = cur.lines.get(step, line)
            cur = cur[step]
        elif isinstance(cur, LineList) and isinstance(step, int) and 0 <= step < len(cur):
            line = cur.lines[step] if step < len(cur.lines) else line
            cur = cur[step]
        else:
            break
    return line
