"""YAML loading with line numbers, the shipped JSON Schemas, and validation."""

from roll_cli.spec.loader import LineDict, LineList, line_of, load_yaml, load_yaml_text
from roll_cli.spec.schemas import SCHEMA_KINDS, detect_kind, load_schema, validate

__all__ = [
    "SCHEMA_KINDS",
    "LineDict",
    "LineList",
    "detect_kind",
    "line_of",
    "load_schema",
    "load_yaml",
    "load_yaml_text",
    "validate",
]
