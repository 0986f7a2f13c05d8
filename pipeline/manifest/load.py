"""Load and validate a manifest before any work starts.

Every failure becomes one InputError line naming the file, the field path, the value and what was
expected, e.g. ``manifests/x.yaml: hierarchy.tile_size = -3: expected an integer >= 1``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml
from pydantic import BaseModel, ValidationError

from pipeline.errors import InputError
from pipeline.manifest.schema import Manifest


class _StrictLoader(yaml.SafeLoader):
    """A SafeLoader that refuses duplicate keys instead of keeping the last one silently."""


def _mapping_no_duplicates(loader: _StrictLoader, node: yaml.MappingNode) -> dict[Any, Any]:
    seen: set[Any] = set()
    for key_node, _ in node.value:
        key = loader.construct_object(key_node)
        if key in seen:
            line = key_node.start_mark.line + 1
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r} (line {line})", key_node.start_mark
            )
        seen.add(key)
    return loader.construct_mapping(node)


_StrictLoader.add_constructor(
    yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _mapping_no_duplicates
)


def _field_names(model: type[BaseModel], loc: tuple[Any, ...]) -> list[str]:
    """The keys allowed at the parent of ``loc`` (for 'unknown key' messages)."""
    for part in loc[:-1]:
        field = model.model_fields.get(str(part))
        ann = getattr(field, "annotation", None)
        if not (isinstance(ann, type) and issubclass(ann, BaseModel)):
            return []
        model = ann
    return list(model.model_fields)


def _describe(err: dict[str, Any]) -> str:
    loc = tuple(err.get("loc", ()))
    path = ".".join(str(p) for p in loc) or "(top level)"
    kind = err.get("type", "")
    if kind == "extra_forbidden":
        allowed = _field_names(Manifest, loc)
        hint = f" (expected one of: {', '.join(allowed)})" if allowed else ""
        return f"{path}: unknown key{hint}"
    if kind == "missing":
        return f"{path}: missing required field"
    msg = err.get("msg", "invalid").removeprefix("Value error, ")
    value = err.get("input")
    if not loc:  # a check across sections: the message names the fields
        return msg
    if isinstance(value, dict):
        return f"{path}: {msg}"
    return f"{path} = {value!r}: {msg[0].lower() + msg[1:] if msg else msg}"


def parse_manifest(data: Any, source: str = "<manifest>") -> Manifest:
    """Validate already-parsed YAML data; raise InputError naming ``source`` on failure."""
    if not isinstance(data, dict):
        raise InputError(f"{source}: expected a mapping of sections at the top level, got "
                         f"{type(data).__name__}")
    try:
        return Manifest.model_validate(data)
    except ValidationError as e:
        errors = e.errors()
        more = f" (and {len(errors) - 1} more problem(s))" if len(errors) > 1 else ""
        raise InputError(f"{source}: {_describe(errors[0])}{more}") from None


def load_manifest(path: str | Path) -> Manifest:
    """Read, parse and validate a manifest file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(f"{p}: manifest file not found") from None
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"{p}: cannot read manifest: {e}") from None
    try:
        data = yaml.load(text, Loader=_StrictLoader)  # noqa: S506 - SafeLoader subclass
    except yaml.YAMLError as e:
        mark = getattr(e, "problem_mark", None)
        where = f":{mark.line + 1}:{mark.column + 1}" if mark is not None else ""
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise InputError(f"{p}{where}: YAML syntax error: {problem}") from None
    manifest = parse_manifest(data, str(p))
    manifest._source_dir = p.resolve().parent
    return manifest
