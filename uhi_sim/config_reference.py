"""The configuration reference: every key of a run configuration as a Markdown table.

The table is rendered from the pydantic models of :mod:`uhi_sim.config` (their fields, types,
defaults, ranges and ``description=`` strings), so the README's copy cannot drift from the code:
``tests/test_docs.py`` fails when the README's block between the markers differs from
:func:`reference_markdown`.

    python -m uhi_sim.config_reference              # print the table
    python -m uhi_sim.config_reference --write README.md   # replace the README's block
"""

from __future__ import annotations

import re
import sys
import types
import typing
from pathlib import Path
from typing import Any, Literal

import annotated_types as at
import pandas as pd
from pydantic import BaseModel
from pydantic_core import PydanticUndefined

from uhi_sim.config import _INTERNAL, RunConfig

BEGIN = "<!-- BEGIN config reference -->"
END = "<!-- END config reference -->"

_SCALARS = {str: "text", int: "int", float: "float", bool: "bool", Path: "path",
            pd.Timestamp: "date/time", pd.Timedelta: "duration"}


def _strip_none(ann: Any) -> tuple[Any, bool]:
    """The annotation without ``None`` (and without ``Annotated``'s metadata), and whether ``None`` was allowed."""
    if typing.get_origin(ann) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(ann) if a is not type(None)]
        if len(args) < len(typing.get_args(ann)):
            return _strip_none(args[0] if len(args) == 1 else typing.Union[tuple(args)])[0], True
    if typing.get_origin(ann) is typing.Annotated:
        return _strip_none(typing.get_args(ann)[0])
    return ann, False


def _model(ann: Any) -> type[BaseModel] | None:
    return ann if isinstance(ann, type) and issubclass(ann, BaseModel) else None


def _type_text(ann: Any) -> str:
    """A reader's name for a field type: 'float', 'list of path', 'one of a, b'."""
    ann, _ = _strip_none(ann)
    origin = typing.get_origin(ann)
    if origin is Literal:
        return "one of " + ", ".join(f"`{v}`" for v in typing.get_args(ann))
    if origin in (list, tuple):
        item = typing.get_args(ann)[0]
        if typing.get_origin(item) is Literal:
            return "list, each " + _type_text(item)
        if _model(item) is not None:
            return "list of mappings"
        return "list of " + {"path": "paths"}.get(_type_text(item), _type_text(item))
    if origin is dict:
        key, value = typing.get_args(ann)
        return f"mapping {_type_text(key)} → {_type_text(value)}"
    if _model(ann) is not None:
        return "mapping"
    return _SCALARS.get(ann, getattr(ann, "__name__", str(ann)))


def _number(v: float) -> str:
    """1000, 0.03, 2e9 (not 2e+09)."""
    return f"{v:g}".replace("e+0", "e").replace("e+", "e")


def _range_text(metadata: list[Any]) -> str:
    """The field's limits (pydantic's ge/gt/le/lt/min_length) as text: '0..10', '> 0', '(0, 90)'."""
    lo = hi = None
    lo_open = hi_open = False
    parts = []
    for m in metadata:
        if isinstance(m, at.Ge):
            lo = m.ge
        elif isinstance(m, at.Gt):
            lo, lo_open = m.gt, True
        elif isinstance(m, at.Le):
            hi = m.le
        elif isinstance(m, at.Lt):
            hi, hi_open = m.lt, True
        elif isinstance(m, at.MinLen) and m.min_length:
            parts.append(f"at least {m.min_length}")
    if lo is not None and hi is not None:
        if lo_open or hi_open:
            parts.insert(0, f"{'(' if lo_open else '['}{_number(lo)}, {_number(hi)}{')' if hi_open else ']'}")
        else:
            parts.insert(0, f"{_number(lo)}..{_number(hi)}")
    elif lo is not None:
        parts.insert(0, f"{'>' if lo_open else '>='} {_number(lo)}")
    elif hi is not None:
        parts.insert(0, f"{'<' if hi_open else '<='} {_number(hi)}")
    return ", ".join(parts)


def _default_text(field: Any) -> str:
    if field.default is PydanticUndefined and field.default_factory is None:
        return "required"
    value = field.default_factory() if field.default_factory is not None else field.default
    if value is None:
        return "none"
    if isinstance(value, BaseModel):
        return "see its keys"
    if isinstance(value, bool):
        return "`true`" if value else "`false`"
    if isinstance(value, (list, tuple)):
        return "`[" + ", ".join(str(v) for v in value) + "]`" if value else "`[]`"
    if isinstance(value, dict):
        return "`{}`" if not value else f"`{value}`"
    if isinstance(value, float):
        return f"`{_number(value)}`"
    return f"`{value}`"


def _cell(text: str) -> str:
    """One table cell: one line, pipes escaped, '<name>' kept from being read as an HTML tag."""
    return re.sub(r"<(?=[A-Za-z/!])", "&lt;", " ".join(text.split()).replace("|", "\\|"))


def _sections() -> dict[type[BaseModel], str]:
    """The models that are top-level sections of a run configuration, by key (``render``, ...)."""
    out = {}
    for name, field in RunConfig.model_fields.items():
        sub = _model(_strip_none(field.annotation)[0])
        if sub is not None:
            out[sub] = name
    return out


def fields(model: type[BaseModel] = RunConfig, prefix: str = "") -> list[tuple[str, str, str, str]]:
    """Every configuration key under ``model``: (key, type, default, description), depth first.

    A field whose type is a model (a section such as ``render``, or ``configurations[]``, a list of
    them) gets its own row and then its keys, prefixed by its name. A model that is also a top-level
    section (``configurations[].transmissivity`` and ``transmissivity``) has its keys listed there only.
    """
    sections = _sections()
    rows = []
    for name, field in model.model_fields.items():
        if model is RunConfig and name in _INTERNAL:
            continue
        key = f"{prefix}{name}"
        ann, _ = _strip_none(field.annotation)
        inner = typing.get_args(ann)[0] if typing.get_origin(ann) is list else None
        sub = _model(ann) or _model(inner)
        if field.description is None:
            raise ValueError(f"config field {key!r} ({model.__name__}.{name}) has no description")
        description = field.description
        elsewhere = sections.get(sub) if sub is not None and prefix else None
        if elsewhere is not None:
            description += f" (the keys of `{elsewhere}`)"
        limits = _range_text(field.metadata)
        kind = _type_text(field.annotation) + (f", {limits}" if limits else "")
        rows.append((key, kind, _default_text(field), description))
        if sub is not None and elsewhere is None:
            rows.extend(fields(sub, f"{key}[]." if inner is not None else f"{key}."))
    return rows


def reference_markdown() -> str:
    """The configuration reference: one Markdown table row per key (no markers)."""
    lines = ["| key | type | default | meaning |", "|---|---|---|---|"]
    for key, kind, default, description in fields():
        lines.append(f"| `{key}` | {_cell(kind)} | {_cell(default)} | {_cell(description)} |")
    return "\n".join(lines) + "\n"


def block(text: str) -> str | None:
    """The part of ``text`` between the reference's markers (None when a marker is missing)."""
    start, end = text.find(BEGIN), text.find(END)
    if start < 0 or end < start:
        return None
    return text[start + len(BEGIN):end].strip("\n") + "\n"


def replace_block(text: str) -> str:
    """``text`` with the block between the markers replaced by the current reference."""
    start, end = text.find(BEGIN), text.find(END)
    if start < 0 or end < start:
        raise ValueError(f"the markers {BEGIN!r} and {END!r} are not both there, in that order")
    return text[:start + len(BEGIN)] + "\n" + reference_markdown() + text[end:]


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if not args:
        sys.stdout.write(reference_markdown())
        return 0
    if len(args) == 2 and args[0] == "--write":
        path = Path(args[1])
        path.write_text(replace_block(path.read_text(encoding="utf-8")), encoding="utf-8", newline="\n")
        return 0
    print("usage: python -m uhi_sim.config_reference [--write README.md]", file=sys.stderr)
    return 0 if args and args[0] in ("-h", "--help") else 2


if __name__ == "__main__":
    raise SystemExit(main())
