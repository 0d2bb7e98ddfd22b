"""``railsweep run STUDY --set KEY=VALUE``: a study file's values changed on the command line.

Each ``KEY=VALUE`` is read as one line of TOML, ``KEY = VALUE``: the key a dotted TOML key
(``monte_carlo.realisations``, ``model.dt``, ``axes."track.pad_stiffness"``), the value a TOML
value (``40``, ``5e-5``, ``[160, 200]``, ``"linear"``, ``{ quantile = 0.95 }``); a value that is
not TOML is taken as a string, so ``model.contact=linear`` works unquoted. The values replace
those of the study file's table (tables on the way are made when missing) **before** the study
is validated, so a bad value is refused in the parser's own words, naming the field, and a
changed definition is checked against an existing store as if the file said it (more
realisations grow the store; another change is refused).

Standard library only (the CLI imports it before anything heavy).
"""

from __future__ import annotations

import json
import tomllib


class OverrideError(ValueError):
    """A ``--set`` argument that is not ``KEY=VALUE`` (one line, names the argument)."""


def apply(raw: dict, overrides) -> list:
    """Set each ``KEY=VALUE`` of ``overrides`` in the study table ``raw`` (in place), in
    order; returns [(dotted key, old value or None, new value)]."""
    changes = []
    for text in overrides or ():
        path, value = split(text)
        node = raw
        for depth, name in enumerate(path[:-1]):
            child = node.setdefault(name, {})
            if not isinstance(child, dict):
                where = ".".join(path[:depth + 1])
                raise OverrideError(f"--set {text!r}: {where} is a {type(child).__name__} in "
                                    f"the study file, not a table")
            node = child
        old = node.get(path[-1])
        node[path[-1]] = value
        changes.append((dotted(path), old, value))
    return changes


def dotted(path) -> str:
    """A key path as a dotted TOML key (a name with a dot quoted)."""
    return ".".join(json.dumps(name) if "." in name or not name else name for name in path)


def split(text: str) -> tuple[tuple, object]:
    """(key path, value) of ``KEY=VALUE``: the key's path as TOML reads the dotted key alone,
    the value as TOML reads it (or the text as a string)."""
    key, sep, value = text.partition("=")
    key, value = key.strip(), value.strip()
    if not sep or not key:
        raise OverrideError(f"--set {text!r}: expected KEY=VALUE, e.g. "
                            f"monte_carlo.realisations=40")
    if "\n" in text or "\r" in text:
        raise OverrideError(f"--set {text!r}: one line expected")
    try:
        probe = tomllib.loads(f"{key} = 0")
    except tomllib.TOMLDecodeError:
        raise OverrideError(f"--set {text!r}: {key!r} is not a dotted key (e.g. model.dt or "
                            f"axes.\"track.pad_stiffness\")") from None
    path = []
    node = probe
    while isinstance(node, dict):
        (name,) = node
        path.append(name)
        node = node[name]
    try:
        parsed = tomllib.loads(f"v = {value}")["v"]
    except tomllib.TOMLDecodeError:
        parsed = value   # not a TOML value: the text as a string
    return tuple(path), parsed


def words(value) -> str:
    """A value as TOML would write it (for the line that says what --set changed)."""
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list):
        return "[" + ", ".join(words(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {words(v)}" for k, v in value.items()) + " }"
    return repr(value) if isinstance(value, float) else str(value)
