"""Command-line options made from a manifest section, so that the schema stays the one place
where a setting is declared, given its default, documented and validated.

``add_section_options`` adds one ``--kebab-case`` flag per field of a section (help and default
from the field; booleans get ``--x/--no-x``; lists are comma-separated), every flag defaulting to
"not given". ``section_from_options`` builds the section from the flags that were given and lets
the schema validate it: a bad value is one ``InputError`` line naming the flag.
"""

from __future__ import annotations

import argparse
import types
import typing
from typing import Any, Literal, TypeVar

from pydantic import BaseModel, ValidationError

from pipeline.errors import InputError

M = TypeVar("M", bound=BaseModel)


def flag_of(name: str) -> str:
    return "--" + name.replace("_", "-")


def _unwrap_optional(ann: Any) -> Any:
    if typing.get_origin(ann) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(ann) if a is not type(None)]
        if len(args) == 1:
            return args[0]
    return ann


def _default_text(value: Any) -> str:
    if isinstance(value, list):
        return ",".join(f"{v:g}" if isinstance(v, float) else str(v) for v in value)
    return "none" if value is None else str(value)


def add_section_options(parser: argparse.ArgumentParser, section: type[BaseModel], *,
                        exclude: tuple[str, ...] = (),
                        defaults: dict[str, Any] | None = None) -> None:
    """One flag per field of ``section`` but ``exclude``; ``defaults`` overrides the default
    shown in the help where the command fills a field from elsewhere (e.g. a depth of None)."""
    for name, field in section.model_fields.items():
        if name in exclude:
            continue
        default = (defaults or {}).get(name, field.get_default(call_default_factory=True))
        text = (field.description or "").rstrip(".")
        kwargs: dict[str, Any] = {"dest": name, "default": None}
        ann = _unwrap_optional(field.annotation)
        if ann is bool:
            kwargs["action"] = argparse.BooleanOptionalAction
        elif typing.get_origin(ann) is Literal:
            kwargs["choices"] = typing.get_args(ann)
        elif typing.get_origin(ann) is list:
            kwargs["metavar"] = "A,B,..."
            kwargs["type"] = _comma_list
        elif ann in (int, float, str):
            kwargs["type"] = ann
        else:
            raise TypeError(f"{section.__name__}.{name}: no command-line form for {ann}")
        parser.add_argument(flag_of(name), help=f"{text} (default {_default_text(default)})"
                            .replace("%", "%%"), **kwargs)


def _comma_list(text: str) -> list[str]:
    return [x.strip() for x in text.split(",") if x.strip()]


def section_from_options(section: type[M], args: argparse.Namespace, *,
                         base: dict[str, Any] | None = None) -> M:
    """The section from ``base`` and the flags that were given, validated by the schema."""
    values = dict(base or {})
    given = {name: getattr(args, name) for name in section.model_fields
             if getattr(args, name, None) is not None}
    values.update(given)
    try:
        return section.model_validate(values)
    except ValidationError as e:
        err = e.errors()[0]
        msg = err.get("msg", "invalid").removeprefix("Value error, ")
        loc = err.get("loc", ())
        if not loc:
            raise InputError(msg) from None
        name = str(loc[0])
        value = given.get(name, values.get(name))
        shown = ",".join(map(str, value)) if isinstance(value, list) else value
        raise InputError(f"{flag_of(name)} = {shown!r}: {msg[0].lower() + msg[1:]}") from None
