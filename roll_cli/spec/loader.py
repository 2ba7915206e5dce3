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
from roll_cli.spec.files import read_text, redact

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


#: Refuse documents whose aliases would expand to more nodes than this (a "billion laughs").
MAX_NODES = 1_000_000


def _check_shape(root: yaml.Node, file: str) -> None:
    """Refuse a document nested deeper than :data:`MAX_DEPTH` or whose aliases expand to
    more than :data:`MAX_NODES` nodes, in time linear in the document as written.

    An alias is the node it names, shared: a walk of the expansion would visit a node once
    per alias to it (exponentially often in a billion-laughs document), so both the
    height and the expanded size are computed once per distinct node (by ``id``), in
    post-order, without recursion.
    """
    if not isinstance(root, yaml.CollectionNode):
        return
    memo: dict[int, tuple[int, int]] = {}  # id(node) -> (height, expanded size)
    open_: set[int] = set()  # nodes whose children are being measured: the current node's ancestors
    stack: list[yaml.Node] = [root]
    while stack:
        node = stack[-1]
        if id(node) in memo:
            stack.pop()
            continue
        kids = node.value if isinstance(node, yaml.SequenceNode) else [n for kv in node.value for n in kv]
        pending = [c for c in kids if isinstance(c, yaml.CollectionNode) and id(c) not in memo]
        if pending:  # a node is scanned at most twice: before and after its children
            if any(id(c) in open_ for c in pending):
                raise SpecError("an alias refers to a value that contains it (a recursive alias)", file=file,
                                line=node.start_mark.line + 1)
            open_.add(id(node))
            stack.extend(pending)
            continue
        stack.pop()
        open_.discard(id(node))
        h, n = 1, 1
        for c in kids:
            if isinstance(c, yaml.CollectionNode):
                ch, cn = memo[id(c)]
                h = max(h, ch + 1)
                n += cn
            else:
                h = max(h, 2)
                n += 1
        if h > MAX_DEPTH + 1:
            raise SpecError(f"document is nested deeper than {MAX_DEPTH} levels", file=file,
                            line=node.start_mark.line + 1)
        if n > MAX_NODES:
            raise SpecError(f"document expands to more than {MAX_NODES:,} values through its aliases "
                            "(a YAML alias bomb?)", file=file, line=node.start_mark.line + 1)
        memo[id(node)] = (h, n)


def load_yaml_text(text: str, file: str = "<string>", *, named: bool = True) -> Any:
    """Parse one YAML document safely, with line numbers.

    Args:
        text: The document.
        file: Its file name, for errors.
        named: ``False`` for a file the user did not name (a referenced file): error
            messages then show no value from it (:func:`roll_cli.spec.files.redact`).

    Raises:
        SpecError: malformed YAML, a tag that constructs objects, duplicate keys, too deep,
            too many values after alias expansion.
    """
    try:
        return _load_text(text, file)
    except SpecError as exc:
        if not named:
            exc.message = redact(exc.message)
        raise


def _load_text(text: str, file: str) -> Any:
    if len(text) > MAX_FILE_BYTES:
        raise SpecError(f"file is larger than {MAX_FILE_BYTES} bytes", file=file)
    try:
        loader = _Loader(text)
        try:
            node = loader.get_single_node()
            if node is None:
                raise SpecError("the file is empty", file=file, line=1)
            _check_shape(node, file)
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
        raise SpecError(f"malformed YAML: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}",
                        file=file) from None
    except RecursionError:
        raise SpecError("document is nested too deeply", file=file) from None


def load_yaml(path: str | Path, *, named: bool = True, what: str = "file", ref_file: str | None = None,
              ref_line: int | None = None) -> Any:
    """Read and parse a YAML file safely (see :func:`load_yaml_text` and :func:`read_yaml`)."""
    return read_yaml(path, named=named, what=what, ref_file=ref_file, ref_line=ref_line)[0]


def read_yaml(path: str | Path, *, named: bool = True, what: str = "file", ref_file: str | None = None,
              ref_line: int | None = None) -> tuple[Any, str]:
    """Read and parse a YAML file safely; return the document and the text it was parsed from.

    The file must be a regular file (symlinks followed; a directory, FIFO or device is
    refused before it is opened: :func:`roll_cli.spec.files.read_text`).

    Args:
        path: The file.
        named: ``False`` for a file the user did not name (see :func:`load_yaml_text`).
        what, ref_file, ref_line: For a referenced file, what it is and where it is
            referenced: errors about its kind or size then name that place.
    """
    text = read_text(path, limit=MAX_FILE_BYTES, what=what, file=ref_file, line=ref_line)
    return load_yaml_text(text, file=str(path), named=named), text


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
