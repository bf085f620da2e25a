"""Problem files: TOML (read with the standard library's ``tomllib``, written here) or JSON."""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

from jaxpd.checks import require
from jaxpd.io.output import check_output, write_replacing
from jaxpd.problem.spec import Problem


def read_problem(path) -> Problem:
    """The checked :class:`~jaxpd.problem.Problem` of a ``.toml`` or ``.json`` file; ValueError
    naming the file (unreadable, malformed) or the bad key."""
    path = Path(path)
    require(path.is_file(), f"problem file {path} does not exist")
    try:
        text = path.read_text(encoding="utf-8")
        spec = json.loads(text) if path.suffix == ".json" else tomllib.loads(text)
    except (UnicodeDecodeError, tomllib.TOMLDecodeError, json.JSONDecodeError) as err:
        raise ValueError(f"problem file {path} is not valid {'JSON' if path.suffix == '.json' else 'TOML'}: "
                         f"{err}") from None
    try:
        return Problem.from_dict(spec)
    except ValueError as err:
        raise ValueError(f"problem file {path}: {err}") from None


def _value(value) -> str:
    """A TOML value: floats written with ``repr`` (they read back exactly), inline tables and arrays."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ("nan" if math.isnan(value) else
                                                         ("inf" if value > 0 else "-inf"))
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)  # a TOML basic string
    if isinstance(value, dict):
        return "{" + ", ".join(f"{_key(k)} = {_value(v)}" for k, v in value.items()) + "}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {type(value).__name__} to TOML")


def _key(key: str) -> str:
    return key if key.replace("_", "").replace("-", "").isalnum() else json.dumps(key)


def to_toml(problem: Problem) -> str:
    """The problem as a TOML document; ``tomllib.loads`` of it gives ``problem.spec`` back exactly."""
    spec = {k: v for k, v in problem.to_dict().items() if v is not None}
    lines = ["# jaxpd problem (SI units: m, s, Pa, kg/m³, J/m²); the layout is in jaxpd/problem/spec.py", ""]
    tables = {k: v for k, v in spec.items() if isinstance(v, dict) and k != "sets"}
    arrays = {k: v for k, v in spec.items() if k in ("cracks", "loads")}
    for key, value in spec.items():
        if key not in tables and key not in arrays and key != "sets":
            lines.append(f"{key} = {_value(value)}")
    for key, table in tables.items():
        lines += ["", f"[{key}]"] + [f"{_key(k)} = {_value(v)}" for k, v in table.items() if v is not None]
    lines += ["", "[sets]"] + [f"{_key(k)} = {_value(v)}" for k, v in spec.get("sets", {}).items()]
    for key, items in arrays.items():
        for item in items:
            lines += ["", f"[[{key}]]"] + [f"{_key(k)} = {_value(v)}" for k, v in item.items()]
    return "\n".join(lines) + "\n"


def write_problem(problem: Problem, path, *, overwrite: bool = False) -> Path:
    """Write ``problem`` to ``path`` (``.toml``, or ``.json``); an existing file is refused unless
    ``overwrite`` (ValueError)."""
    path = Path(path)
    check_output(path, overwrite=overwrite, inputs=[], what="problem file")
    text = json.dumps(problem.to_dict(), indent=2) if path.suffix == ".json" else to_toml(problem)
    write_replacing(path, lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))
    return path
