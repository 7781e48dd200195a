"""Frozen dataclass configs <-> plain dicts, and the differences between two of them.

Checkpoints store configs as dicts (no pickled classes), and loading compares a stored config
with the requested one field by field, so the refusal can say exactly what differs.
"""

from __future__ import annotations

import dataclasses
import typing


def to_dict(cfg) -> dict:
    out = {}
    for f in dataclasses.fields(cfg):
        v = getattr(cfg, f.name)
        out[f.name] = to_dict(v) if dataclasses.is_dataclass(v) else (list(v) if isinstance(v, tuple) else v)
    return out


def from_dict(cls, data: dict):
    """Rebuild ``cls`` from ``to_dict`` output; unknown keys are refused, missing ones default."""
    if not isinstance(data, dict):
        raise ValueError(f"{cls.__name__} config must be a dict, got {type(data).__name__}")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - names)
    if unknown:
        raise ValueError(f"{cls.__name__} has no fields {unknown}")
    kwargs = {}
    for name, v in data.items():
        t = hints.get(name)
        if dataclasses.is_dataclass(t) and isinstance(v, dict):
            kwargs[name] = from_dict(t, v)
        elif isinstance(v, list):
            kwargs[name] = tuple(v)
        else:
            kwargs[name] = v
    return cls(**kwargs)


def differences(stored: dict, given: dict, prefix: str = "") -> list[str]:
    """Lines ``key: stored X, given Y`` for every leaf that differs."""
    out = []
    for k in sorted(set(stored) | set(given)):
        a, b = stored.get(k, "<absent>"), given.get(k, "<absent>")
        if isinstance(a, dict) and isinstance(b, dict):
            out += differences(a, b, f"{prefix}{k}.")
        elif a != b:
            out.append(f"{prefix}{k}: stored {a!r}, given {b!r}")
    return out


def split_assignments(text: str) -> list[str]:
    """``a=1,b=[2,3]`` -> ``["a=1", "b=[2,3]"]``: commas split assignments, but not those
    inside a JSON list or object."""
    out, depth, start = [], 0, 0
    for i, ch in enumerate(text):
        depth += ch in "[{"
        depth -= ch in "]}"
        if ch == "," and depth == 0:
            out.append(text[start:i])
            start = i + 1
    out.append(text[start:])
    return [a for a in out if a]


def with_overrides(cfg, assignments: list[str]):
    """``cfg`` with dotted ``field.sub=value`` assignments applied (``prior.selection=horizon``);
    a value is read as JSON where it parses (numbers, true, false, lists) and as text otherwise.
    ValueError names an assignment that is malformed or names no field."""
    import json

    data = to_dict(cfg)
    for text in assignments:
        key, sep, raw = text.partition("=")
        if not sep or not key:
            raise ValueError(f"--set takes FIELD=VALUE, e.g. prior.selection=horizon, got {text!r}")
        node, parts = data, key.split(".")
        for part in parts[:-1]:
            if not isinstance(node.get(part), dict):
                raise ValueError(f"--set: {type(cfg).__name__} has no section {key!r}")
            node = node[part]
        if parts[-1] not in node or isinstance(node[parts[-1]], dict):
            raise ValueError(f"--set: {type(cfg).__name__} has no field {key!r}")
        try:
            node[parts[-1]] = json.loads(raw)
        except json.JSONDecodeError:
            node[parts[-1]] = raw
    return from_dict(type(cfg), data)
