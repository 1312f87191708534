"""A configuration as a commented TOML file: every key with its meaning, unit and range.

``maglev-spd defaults vehicle --comments`` prints this: a ``vehicle.toml`` (or
``line.toml``) a user can edit in place, where each key is preceded by its field
description (which carries the unit), the values it allows and its default. The text is
generated from the validated models in :mod:`maglev_spd.config`, so it cannot drift from
what the loader accepts; read back, it gives the same configuration (tested).

Examples
--------
>>> from maglev_spd.config import VehicleConfig
>>> text = commented_toml_text(VehicleConfig())
>>> print(text.split("[longstator]")[1].strip().split("\\n\\n")[0])
# Tooth-slot period τ of the long stator [mm]. (>= 10.0, <= 500.0; default 86.0)
tooth_slot_period_mm = 86.0
>>> import tomllib
>>> tomllib.loads(text) == VehicleConfig().model_dump(mode="json", exclude_none=True)
True
"""

from __future__ import annotations

import textwrap
import typing
from typing import Any

import tomli_w
from pydantic import BaseModel

__all__ = ["allowed_range", "commented_toml_text"]

#: width of the comment lines [characters]
WIDTH = 88


def allowed_range(info: Any) -> str:
    """The range a field's validators allow, e.g. ``> 0.0, <= 30.0`` (empty if none).

    Examples
    --------
    >>> from maglev_spd.config import LongStatorSensorConfig
    >>> allowed_range(LongStatorSensorConfig.model_fields["tooth_slot_period_mm"])
    '>= 10.0, <= 500.0'
    """
    parts = []
    for m in info.metadata:
        for attr, sym in (("ge", ">="), ("gt", ">"), ("le", "<="), ("lt", "<")):
            v = getattr(m, attr, None)
            if v is not None:
                parts.append(f"{sym} {v}")
    return ", ".join(parts)


def _comment(text: str) -> list[str]:
    return textwrap.wrap(text, WIDTH - 2, initial_indent="# ", subsequent_indent="# ") or []


def _submodel(annotation: Any) -> type[BaseModel] | None:
    return (
        annotation if isinstance(annotation, type) and issubclass(annotation, BaseModel) else None
    )


def _list_submodel(annotation: Any) -> type[BaseModel] | None:
    args = typing.get_args(annotation)
    return _submodel(args[0]) if args else None


def _keys(model: type[BaseModel], values: dict[str, Any]) -> tuple[list[str], list[str]]:
    """The commented ``key = value`` lines of ``model``'s scalar fields, and the names of
    its fields that are tables of their own (written after the keys, as TOML wants)."""
    lines: list[str] = []
    tables: list[str] = []
    for name, info in model.model_fields.items():
        if name not in values:  # an unset optional key: described, left commented out
            lines += ["", *_comment(info.description or ""), f"# {name} = (unset)"]
            continue
        if _submodel(info.annotation) is not None or (
            _list_submodel(info.annotation) is not None and isinstance(values[name], list)
        ):
            tables.append(name)
            continue
        allowed = allowed_range(info)
        default = "required" if info.is_required() else f"default {info.default!r}"
        meta = f"({allowed}; {default})" if allowed else f"({default})"
        lines += ["", *_comment(f"{info.description or ''} {meta}".strip())]
        lines.append(tomli_w.dumps({name: values[name]}).rstrip("\n"))
    return lines, tables


def _section(model: type[BaseModel], values: dict[str, Any], path: str) -> list[str]:
    """``[path]`` with its commented keys, then its sub-tables."""
    lines, tables = _keys(model, values)
    out = [f"[{path}]", *lines] if path else lines
    for name in tables:
        info = model.model_fields[name]
        sub_path = f"{path}.{name}" if path else name
        sub = _submodel(info.annotation)
        if sub is not None:
            out += ["", "", *_comment(info.description or sub.__doc__ or "")]
            out += _section(sub, values[name], sub_path)
            continue
        item = _list_submodel(info.annotation)
        assert item is not None
        doc = (info.description or item.__doc__ or "").strip().split("\n\n")[0]
        out += ["", "", *_comment(" ".join(doc.split())), f"# (one [[{sub_path}]] per entry)"]
        for entry in values[name]:
            lines, _ = _keys(item, entry)
            out += ["", f"[[{sub_path}]]", *lines]
    return out


def commented_toml_text(config: BaseModel) -> str:
    """``config`` as TOML, each key preceded by its description, range and default.

    ``None`` values are written as commented-out keys (``# key = (unset)``), so the text
    reads back as the same configuration.
    """
    values = config.model_dump(mode="json", exclude_none=True)
    title = (type(config).__doc__ or type(config).__name__).strip().split("\n")[0]
    lines = [*_comment(title), *_section(type(config), values, "")]
    text = "\n".join(lines).lstrip("\n") + "\n"
    return text.replace("\n\n\n\n", "\n\n\n")
