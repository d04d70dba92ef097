"""What Foxglove's JSON-schema loader accepts, re-stated from its rules (``parseJsonSchema`` of
``packages/mcap-support`` in foxglove/studio and lichtblick-suite/lichtblick): a topic whose
schema breaks one of them is skipped by the app ("Error in topic"), so none of ours may.

The rules, for an object schema (the root and every nested object):
- ``"type": "object"`` with a ``properties`` mapping;
- every property is either a ``oneOf`` whose alternatives all have a number ``const`` (an enum),
  or has ``type`` one of boolean, string (``contentEncoding`` absent or "base64"), number,
  integer, object (recursively), array;
- an array's ``items`` has ``type`` boolean, string (no ``contentEncoding``), number, integer or
  object (recursively): never an array (an array of arrays), never null or a list of types.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

_SCALARS = ("boolean", "number", "integer")


def problems(schema: Any, path: str = "") -> list[str]:
    """The rules ``schema`` breaks (empty: Foxglove loads it), each naming the key path."""
    where = path or "<root>"
    if not isinstance(schema, Mapping) or schema.get("type") != "object":
        return [f"{where}: expected \"type\": \"object\", got {_type(schema)!r}"]
    props = schema.get("properties")
    if not isinstance(props, Mapping):
        return [f"{where}: an object needs a properties mapping"]
    out: list[str] = []
    for name, field in props.items():
        key = f"{path}.{name}" if path else name
        if not isinstance(field, Mapping):
            out.append(f"{key}: a property schema must be an object")
            continue
        if isinstance(field.get("oneOf"), list):
            if not all(isinstance(a, Mapping) and isinstance(a.get("const"), (int, float))
                       and not isinstance(a.get("const"), bool) for a in field["oneOf"]):
                out.append(f"{key}: oneOf alternatives must have number values")
            continue
        kind = field.get("type")
        if kind in _SCALARS:
            continue
        if kind == "string":
            if field.get("contentEncoding") not in (None, "base64"):
                out.append(f"{key}: unsupported contentEncoding {field['contentEncoding']!r}")
        elif kind == "object":
            out += problems(field, key)
        elif kind == "array":
            item = field.get("items")
            item_kind = _type(item)
            if item_kind in _SCALARS:
                continue
            if item_kind == "string":
                if item.get("contentEncoding") is not None:
                    out.append(f"{key}: unsupported contentEncoding for array item")
            elif item_kind == "object":
                out += problems(item, key)
            else:
                out.append(f"{key}: unsupported type {item_kind!r} for array item")
        else:
            out.append(f"{key}: unsupported type {kind!r}")
    return out


def _type(schema: Any) -> Any:
    return schema.get("type") if isinstance(schema, Mapping) else None


def log_problems(path) -> dict[str, list[str]]:
    """Per JSON topic of the MCAP log at ``path``, the rules its schema breaks (only topics with
    problems); also every channel of a JSON schema must use the json message encoding."""
    import json

    from mcap.reader import make_reader

    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    out: dict[str, list[str]] = {}
    for channel in summary.channels.values():
        schema = summary.schemas.get(channel.schema_id)
        if schema is None or schema.encoding != "jsonschema":
            continue
        found = problems(json.loads(schema.data))
        if channel.message_encoding != "json":
            found.append(f"message encoding {channel.message_encoding!r}, not json")
        if found:
            out[channel.topic] = found
    return out


def mismatches(message: Any, schema: Mapping[str, Any], path: str = "") -> list[str]:
    """Where a decoded JSON ``message`` does not have the shape of its (loadable) ``schema``:
    a missing or extra key, or a value of another type."""
    where = path or "<root>"
    kind = schema.get("type")
    if kind == "object":
        if not isinstance(message, dict):
            return [f"{where}: expected an object"]
        props = schema["properties"]
        out = [f"{where}: keys {sorted(message)} != {sorted(props)}"] if set(message) != set(
            props) else []
        for key in set(message) & set(props):
            out += mismatches(message[key], props[key], f"{path}.{key}" if path else key)
        return out
    if kind == "array":
        if not isinstance(message, list):
            return [f"{where}: expected an array"]
        return [m for k, item in enumerate(message)
                for m in mismatches(item, schema["items"], f"{where}[{k}]")]
    ok = {"boolean": lambda v: isinstance(v, bool),
          "integer": lambda v: isinstance(v, int) and not isinstance(v, bool),
          "number": lambda v: isinstance(v, (int, float)) and not isinstance(v, bool),
          "string": lambda v: isinstance(v, str)}.get(kind, lambda v: True)
    return [] if ok(message) else [f"{where}: {message!r} is not a(n) {kind}"]
