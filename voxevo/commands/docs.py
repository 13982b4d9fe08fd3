"""Registers `voxevo docs`: reference pages generated from the code, so they cannot drift from it.

`voxevo docs config > docs/config-reference.md` writes the run-config reference from the pydantic
models of evolution/config.py: each field's meaning (its `description=`, the unit in [brackets]),
type, default and limits (the Field metadata). tests/test_cli_commands.py checks that the committed
page equals the generated one.
"""

from __future__ import annotations

import argparse
import re
import sys
import types
import typing
from typing import Any

COMMAND = "voxevo docs config > docs/config-reference.md"
_UNIT = re.compile(r"\s*\[([^\]]+)\]")


def add_commands(subparsers: argparse._SubParsersAction) -> None:
    """Add `docs` to the `voxevo` parser."""
    p = subparsers.add_parser("docs", help="print a reference generated from the code (config)",
                              description="Print a reference page generated from the code: `config`, every "
                              f"run-config field with its meaning, unit, default and limits ({COMMAND}).")
    p.add_argument("page", choices=("config",), help="which page")
    p.set_defaults(func=_docs)


def _docs(args: argparse.Namespace) -> int:
    sys.stdout.write(config_reference())
    return 0


def split_unit(description: str | None) -> tuple[str, str]:
    """("meaning", "unit") from a description that names its unit in [brackets]; unit "" when none."""
    text = description or ""
    match = _UNIT.search(text)
    if match is None:
        return text, ""
    return (text[:match.start()] + text[match.end():]).strip(), match.group(1)


def type_text(annotation: Any) -> str:
    """A short, readable type: "int", "number", "one of: a, b", "list of: a, b", "... or none"."""
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin is typing.Annotated:
        return type_text(args[0])
    if origin in (typing.Union, types.UnionType):
        inner = [a for a in args if a is not type(None)]
        text = " or ".join(type_text(a) for a in inner)
        return text + " or none" if len(inner) < len(args) else text
    if origin is typing.Literal:
        return "one of: " + ", ".join(f"`{a}`" for a in args)
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            item = type_text(args[0])
            return "list of " + (item.removeprefix("one of: ") if item.startswith("one of") else item)
        return f"list of {len(args)} " + ("numbers" if all(a is float for a in args) else "values")
    names = {int: "integer", float: "number", bool: "true/false", str: "text"}
    if annotation in names:
        return names[annotation]
    return getattr(annotation, "__name__", str(annotation))


def limits_text(field: Any) -> str:
    """The field's bounds from its metadata (annotated_types Gt, Ge, Lt, Le, MinLen, MaxLen)."""
    bounds: dict[str, Any] = {}
    metadata = list(field.metadata)
    for member in typing.get_args(field.annotation):  # `PositiveInt | None`: the bounds sit in the union
        if typing.get_origin(member) is typing.Annotated:
            metadata += list(getattr(member, "__metadata__", ()))
    for item in metadata:
        for attr in ("gt", "ge", "lt", "le", "min_length", "max_length"):
            value = getattr(item, attr, None)
            if value is not None:
                bounds[attr] = value
    parts = []
    lows = [(bounds[k], op) for k, op in (("gt", ">"), ("ge", ">=")) if k in bounds]
    highs = [(bounds[k], op) for k, op in (("lt", "<"), ("le", "<=")) if k in bounds]
    # the tighter bound, when both the type (PositiveFloat) and the Field set one
    low = tuple(reversed(max(lows))) if lows else None
    high = tuple(reversed(min(highs))) if highs else None
    if low and high:
        parts.append(f"{_num(low[1])} {'<' if low[0] == '>' else '<='} x {high[0]} {_num(high[1])}")
    elif low or high:
        op, value = low or high
        parts.append(f"{op} {_num(value)}")
    if "min_length" in bounds or "max_length" in bounds:
        parts.append(f"{bounds.get('min_length', 0)} to {bounds.get('max_length', 'any')} items"
                     if "min_length" in bounds else f"at most {bounds['max_length']} characters")
    return "; ".join(parts) or "-"


def _num(value: Any) -> str:
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, int):
        if value == 2**63 - 1:
            return "2^63 - 1"
        return f"{value:,}".replace(",", "_") if abs(value) >= 100_000 else str(value)
    if isinstance(value, float):
        text = f"{value:g}"  # 1e+06 -> 1e6, 1e-05 -> 1e-5
        return re.sub(r"e([+-])0*(\d)", lambda m: "e" + m.group(1).replace("+", "") + m.group(2), text)
    return str(value)


def default_text(field: Any) -> str:
    """The default as YAML would spell it; "required" when there is none."""
    from pydantic import BaseModel
    from pydantic_core import PydanticUndefined

    value = field.default
    if value is PydanticUndefined:
        return "required"
    if isinstance(value, BaseModel):
        return "see below"
    if value is None:
        return "none"
    if isinstance(value, tuple):
        return "[" + ", ".join(_num(v) for v in value) + "]"
    return f"`{_num(value)}`"


def _model_of(annotation: Any) -> type | None:
    from pydantic import BaseModel

    return annotation if isinstance(annotation, type) and issubclass(annotation, BaseModel) else None


def _table(model: type, prefix: str) -> list[str]:
    rows = ["| field | meaning | unit | type | default | limits |", "| --- | --- | --- | --- | --- | --- |"]
    for name, field in model.model_fields.items():
        meaning, unit = split_unit(field.description)
        nested = _model_of(field.annotation)
        kind = f"section ([`{prefix}{name}`](#{(prefix + name).replace('.', '')}))" if nested else \
            type_text(field.annotation)
        rows.append(f"| `{prefix}{name}` | {meaning} | {unit or '-'} | {kind} | {default_text(field)} | "
                    f"{limits_text(field)} |")
    return rows


def _first_line(doc: str | None) -> str:
    return " ".join((doc or "").strip().split("\n\n")[0].split())


def config_reference() -> str:
    """The run-config reference page (Markdown), from evolution.config's models."""
    from evolution.config import MaterialConfig, PaletteConfig, RunConfig, RunLimits

    lines = [
        "# Run-config reference",
        "",
        f"Generated from the pydantic models in `evolution/config.py` by `{COMMAND}`;",
        "`tests/test_cli_commands.py` fails when this page and the models disagree. A run config is a YAML",
        "mapping with these keys; every key may be left out (its default applies) and unknown keys are",
        "refused. A value outside its limits is refused with the field's dotted path",
        "(`task.sim_time: Input should be greater than 0`).",
        "",
        "Rules between fields: `task.settle_time` < `task.sim_time`; `objectives` starts with `fitness`",
        "and names each objective once; `afpo` needs `age` among the objectives; `fragility` is an",
        "objective exactly when `fragility_selection` is `objective`.",
        "",
        f"## The run\n\n{_first_line(RunConfig.__doc__)}\n",
    ]
    lines += _table(RunConfig, "")
    sections: list[tuple[str, type]] = []
    for name, field in RunConfig.model_fields.items():
        nested = _model_of(field.annotation)
        if nested is not None:
            sections.append((name, nested))
    for name, model in sections:
        lines += ["", f"## {name}", "", _first_line(model.__doc__), ""]
        if model is PaletteConfig:
            lines += _palette(PaletteConfig())
            continue
        lines += _table(model, f"{name}.")
    lines += ["", "## palette.soft, palette.stiff, palette.muscle_pos, palette.muscle_neg", "",
              _first_line(MaterialConfig.__doc__) + " Each material takes these keys; the defaults below "
              "are a material's own, the palette's four differ in name, stiffness, CTE and colour "
              "(above).", ""]
    lines += _table(MaterialConfig, "palette.<material>.")
    lines += ["", "## What a run may cost (RunLimits)", "",
              _first_line(RunLimits.__doc__) + " These are not config keys but the service's settings.", ""]
    lines += _table(RunLimits, "")
    return "\n".join(lines) + "\n"


def _palette(palette: Any) -> list[str]:
    """The palette's four materials and their defaults."""
    fields = type(palette.soft).model_fields
    unit = {k: split_unit(fields[k].description)[1] for k in ("youngs_modulus", "cte")}
    rows = [f"| field | meaning | name | youngs_modulus ({unit['youngs_modulus']}) | cte ({unit['cte']}) "
            "| color |",
            "| --- | --- | --- | --- | --- | --- |"]
    for name, field in type(palette).model_fields.items():
        m = getattr(palette, name)
        rows.append(f"| `palette.{name}` | {split_unit(field.description)[0]} | `{m.name}` | "
                    f"{_num(m.youngs_modulus)} | {_num(m.cte)} | [{', '.join(_num(c) for c in m.color)}] |")
    return rows
