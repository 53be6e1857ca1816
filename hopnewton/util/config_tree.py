"""Config trees (nested dataclasses and dicts, e.g. ``{"env": EnvConfig, "ppo": dict}``): ``key=value`` overrides and
the JSON round trip of a run's ``config.json``.

Override keys are dotted paths rooted at ``env`` or ``ppo``: ``env.reward.w_phase=0``,
``env.vx_cmd_range=(0.5,1.5)``, ``ppo.algorithm.learning_rate=3e-4``. Values are Python literals;
a value of the wrong type, or an unknown key, raises :class:`OverrideError` naming it. ``tasks.load`` applies them.

A saved config is read back over the current defaults (:func:`from_jsonable`): a field renamed since (a dataclass's
``RENAMED_FIELDS``) is read under its new name, with a one-line note on stderr the first time it is seen; a field
added since takes the value that trained before it existed (``ADDED_FIELDS``).
"""

from __future__ import annotations

import ast
import dataclasses
import sys
from pathlib import Path
from typing import Any


class OverrideError(ValueError):
    pass


class _NonFinite(ast.NodeTransformer):
    """``inf`` and ``nan`` as the floats they name, so that such a value reaches the config's range checks."""

    def visit_Name(self, node: ast.Name) -> ast.AST:
        if node.id in ("inf", "nan"):
            return ast.copy_location(ast.Constant(float(node.id)), node)
        return node


def _parse_value(text: str) -> Any:
    try:
        return ast.literal_eval(_NonFinite().visit(ast.parse(text.strip(), mode="eval")))
    except (ValueError, SyntaxError, TypeError):
        return text  # a bare string, e.g. ppo.algorithm.schedule=fixed


def _coerce(key: str, old: Any, new: Any) -> Any:
    """``new`` converted to the type of ``old``, or OverrideError."""
    int_from_bool = isinstance(old, int) and not isinstance(old, bool) and isinstance(new, bool)
    if old is None or isinstance(new, type(old)) and not int_from_bool:
        return new
    if isinstance(old, bool):
        raise OverrideError(f"override {key}: expected true/false (True/False), got {new!r}")
    if isinstance(old, float) and isinstance(new, int) and not isinstance(new, bool):
        return float(new)
    if isinstance(old, Path) and isinstance(new, str):
        return Path(new)
    if isinstance(old, tuple) and isinstance(new, list | tuple) and len(new) == len(old):
        return tuple(_coerce(f"{key}[{i}]", o, v) for i, (o, v) in enumerate(zip(old, new, strict=True)))
    if isinstance(old, list) and isinstance(new, list | tuple):
        return list(new)
    raise OverrideError(f"override {key}: expected {type(old).__name__}, got {type(new).__name__} {new!r}")


def apply_override(root: dict[str, Any], assignment: str) -> None:
    """Apply one ``dotted.key=value`` to ``root`` = {"env": EnvConfig, "ppo": dict} in place."""
    if "=" not in assignment:
        raise OverrideError(f"bad override '{assignment}': expected key=value")
    key, text = assignment.split("=", 1)
    key = key.strip()
    parts = key.split(".")
    if parts[0] not in root or len(parts) < 2:
        raise OverrideError(f"unknown override key '{key}': keys start with {' or '.join(root)}.")
    root[parts[0]] = _set(root[parts[0]], parts[1:], _parse_value(text), key)


def _set(node: Any, path: list[str], value: Any, key: str) -> Any:
    """``node`` with ``path`` set to ``value``; frozen dataclasses are rebuilt (and re-validated)."""
    part, rest = path[0], path[1:]
    if dataclasses.is_dataclass(node):
        names = [f.name for f in dataclasses.fields(node)]
        if part not in names:
            renamed = getattr(node, "RENAMED_FIELDS", {})
            if part in renamed:
                raise OverrideError(f"override key '{key}': '{part}' is now called '{renamed[part]}'")
            raise OverrideError(f"unknown override key '{key}': '{part}' is not one of {', '.join(names)}")
        old = getattr(node, part)
        new = _set(old, rest, value, key) if rest else _coerce(key, old, value)
        try:
            return dataclasses.replace(node, **{part: new})
        except (ValueError, TypeError) as exc:
            raise OverrideError(f"override {key}: {exc}") from None
    if isinstance(node, dict):
        if part not in node:
            raise OverrideError(f"unknown override key '{key}': '{part}' is not one of {', '.join(node)}")
        node[part] = _set(node[part], rest, value, key) if rest else _coerce(key, node[part], value)
        return node
    raise OverrideError(f"unknown override key '{key}': '{part}' is below a plain value")


def to_jsonable(obj: Any) -> Any:
    """Dataclasses / dicts / tuples / paths as plain JSON values."""
    if dataclasses.is_dataclass(obj):
        return {f.name: to_jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    return obj


def with_current_names(default: Any, value: Any) -> Any:
    """The JSON ``value`` of a config saved as ``default``'s type, with renamed fields under their current names
    (a dataclass's ``RENAMED_FIELDS``) and fields added since at the value that trained before they existed (its
    ``ADDED_FIELDS``); nothing else changes."""
    if not (dataclasses.is_dataclass(default) and isinstance(value, dict)):
        return value
    sub = {f.name: getattr(default, f.name) for f in dataclasses.fields(default)}
    return {k: with_current_names(sub[k], v) if k in sub else v for k, v in _current_keys(default, value).items()}


_NOTED: set[tuple[str, str]] = set()
"""(class name, old field name) of the renames already noted in this process: each is noted once."""


def _current_keys(default: Any, value: dict) -> dict:
    """One level of ``with_current_names``: the dataclass ``default``'s renamed and added fields in ``value``."""
    renamed = getattr(default, "RENAMED_FIELDS", {})
    for old in sorted(renamed.keys() & value.keys()):
        _note_rename(type(default).__name__, old, renamed[old])
    added = {k: to_jsonable(v) for k, v in getattr(default, "ADDED_FIELDS", {}).items()}
    return {**added, **{renamed.get(k, k): v for k, v in value.items()}}  # added: the value that trained then


def _note_rename(cls: str, old: str, new: str) -> None:
    if (cls, old) not in _NOTED:
        _NOTED.add((cls, old))
        print(f"note: saved config field {cls}.{old} is now {cls}.{new}; loaded under the new name", file=sys.stderr)


def from_jsonable(default: Any, value: Any) -> Any:
    """Rebuild ``default``'s type (nested dataclasses, tuples, paths) from the JSON ``value`` (``to_jsonable``)."""
    if dataclasses.is_dataclass(default) and isinstance(value, dict):
        value = _current_keys(default, value)  # a config saved before a field was renamed or added
        kwargs = {}
        for f in dataclasses.fields(default):
            if f.name in value:
                kwargs[f.name] = from_jsonable(getattr(default, f.name), value[f.name])
        return dataclasses.replace(default, **kwargs)
    if isinstance(default, tuple) and isinstance(value, list):
        return tuple(value)
    if isinstance(default, Path) and isinstance(value, str):
        return Path(value)
    return value
