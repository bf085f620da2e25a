"""A problem: a host-side, JSON/TOML-serialisable description of a 2D dynamic fracture run,
independent of its discretisation (:func:`~jaxpd.problem.discretise` makes a model of it).

The layout (every length in m, time in s, stress in Pa; `[...]` optional, with its default)::

    name = "my_plate"
    body = [{add = SHAPE}, {subtract = SHAPE}, ...]   # in order; SHAPE as in jaxpd.problem.shapes
    [allow_disconnected = false]                      # refuse a body that falls apart into pieces
    [material]   preset = "duran50" | E, nu, rho, G_c, thickness (override or all given), [s_c]
    [discretisation]  dx, horizon, [partial_volume = "full"]
    [time]       dt, t_end, dump_interval, [scheme = "explicit"], [allow_unstable = false]
    [[cracks]]   points = [[x, y], ...] (a polyline; its last point is the tip that is tracked),
                 [tracked = true]
    [sets.NAME]  one of: box = [xmin, ymin, xmax, ymax] | circle = [x, y, r] | polygon = [[x, y], ...]
                 | edge = "left"|"right"|"bottom"|"top" (the outermost node row/column)
                 | near_edges = {sides = [...], distance = d} | crack_band = {crack = k, width = w,
                 side = "both"|"left"|"right" (seen along the crack)}
    [[loads]]    kind = "traction" (set; value: Pa, a number = normal tension on an edge set, or [tx, ty])
                 | "pressure" (crack = k; value: Pa, pushing both faces apart)
                 | "body_force" (set; value = [bx, by] N/m³) | "velocity" (set; value = [vx, vy] m/s,
                 "free" for a free component); [amplitude = {kind = "constant"} | {kind = "ramp",
                 time = t} (0 to 1 over t, then 1) | {kind = "table", times = [...], values = [...]}]
    [no_fail = ["NAME", ...]]                         # point sets whose bonds never break
    [model]      [kind = "pd" | "xfem" | "coupled" | "adaptive"], [pd_region = "NAME" or SHAPE],
                 [dtype = "float32" (the material constants and load values must lie in its range)],
                 [adaptive = {margin, wake, tube (m), pd_capacity, switch_every,
                 element_capacity, lattice_stiffness}] (see :class:`jaxpd.adaptive.AdaptiveOptions`)
    [references] published numbers to compare with (jaxpd.cases.references)

:meth:`Problem.from_dict` checks every key and value and fills the defaults; an unknown key, a
missing one or a bad value is a ValueError naming it.
"""

from __future__ import annotations

import copy
import dataclasses
import math

import numpy as np

from jaxpd.checks import require, require_choice
from jaxpd.materials import PRESETS
from jaxpd.adaptive.division import AdaptiveOptions
from jaxpd.problem.shapes import check_shape, is_number

MODEL_KINDS = ("pd", "xfem", "coupled", "adaptive")
LOAD_KINDS = ("traction", "pressure", "body_force", "velocity")
SET_KINDS = ("box", "circle", "polygon", "edge", "near_edges", "crack_band")
SIDES = ("left", "right", "bottom", "top")
MATERIAL_FIELDS = ("E", "nu", "rho", "G_c", "thickness")
#: The SI units of the material constants (s_c: dimensionless) and of each load kind's value.
MATERIAL_UNITS = {"E": "Pa", "rho": "kg/m^3", "G_c": "J/m^2", "thickness": "m", "s_c": ""}
LOAD_UNITS = {"traction": "Pa", "pressure": "Pa", "body_force": "N/m^3", "velocity": "m/s"}
_TOP = ("name", "body", "allow_disconnected", "material", "discretisation", "time", "cracks", "sets", "loads",
        "no_fail", "model", "references")
_DEFAULTS = {
    "allow_disconnected": False, "material": {"preset": "duran50"}, "cracks": [], "sets": {}, "loads": [],
    "no_fail": [], "model": {}, "references": {},
}
_SECTIONS = {
    "material": ("preset",) + MATERIAL_FIELDS + ("s_c",),
    "discretisation": ("dx", "horizon", "partial_volume"),
    "time": ("dt", "t_end", "dump_interval", "scheme", "allow_unstable"),
    "model": ("kind", "pd_region", "dtype", "adaptive"),
}
_SECTION_DEFAULTS = {
    "discretisation": {"partial_volume": "full"},
    "time": {"scheme": "explicit", "allow_unstable": False},
    "model": {"kind": "pd", "pd_region": None, "dtype": "float32"},
}
_REQUIRED = {"discretisation": ("dx", "horizon"), "time": ("dt", "t_end", "dump_interval")}


def _keys(key: str, value: dict, allowed) -> None:
    require(isinstance(value, dict), f"{key} must be a table (dict), got {value!r}")
    unknown = [k for k in value if k not in allowed]
    require(not unknown, f"{key}.{unknown[0] if unknown else ''} is not a known key; allowed: {', '.join(allowed)}"
            if key else f"{unknown[0] if unknown else ''} is not a known problem key; allowed: {', '.join(allowed)}")


def _number(key: str, value, *, positive=False, nonnegative=False) -> float:
    ok = is_number(value) and (not positive or value > 0) and (not nonnegative or value >= 0)
    need = "a number > 0" if positive else "a number >= 0" if nonnegative else "a finite number"
    require(ok, f"{key} must be {need}, got {value!r}")
    return float(value)


def require_in_dtype(key: str, value: float, dtype: str, unit: str, *, nonzero: bool = False) -> None:
    """``value`` does not overflow the run's float ``dtype`` (a number finite in float64 may be inf
    in float32), nor underflow it to 0 when ``nonzero``: ValueError naming ``key`` and the range."""
    info = np.finfo(dtype)
    low, high = float(info.tiny) if nonzero else 0.0, float(info.max)  # Python floats: compared in float64
    size = f"{low:.2g} to {high:.2g}" if nonzero else f"at most {high:.2g}"
    require(low <= abs(value) <= high,
            f"{key} must lie in the range of {dtype} (magnitude {size}{' ' + unit if unit else ''}), got {value:.3g}")


def _amount(key: str, value, dtype: str, unit: str) -> None:
    """``value`` is a number > 0 that the run holds in ``dtype`` (``unit``: its SI unit)."""
    _number(key, value, positive=True)
    require_in_dtype(key, value, dtype, unit, nonzero=True)


def _crack_index(key: str, value, n_cracks: int) -> None:
    require(isinstance(value, int) and not isinstance(value, bool) and 0 <= value < n_cracks,
            f"{key} must be a crack index in [0, {n_cracks - 1}], got {value!r}")


def _require_plain(key: str, value) -> None:
    """``value`` is plain JSON data (tables with string keys, lists, strings, numbers, booleans),
    so the problem can be written as a file: a TOML date or a Python object is refused naming ``key``."""
    if isinstance(value, dict):
        for k, v in value.items():
            require(isinstance(k, str), f"{key or 'the problem'} must have string keys, got {k!r}")
            _require_plain(f"{key}.{k}" if key else k, v)
    elif isinstance(value, (list, tuple)):
        for j, v in enumerate(value):
            _require_plain(f"{key}[{j}]", v)
    else:
        require(value is None or isinstance(value, (str, int, float)), f"{key} must be a string, number, "
                f"boolean, table or list, got {value!r} ({type(value).__name__})")


def _vector(key: str, value, allow_free=False) -> list:
    ok = isinstance(value, (list, tuple)) and len(value) == 2
    ok = ok and all((allow_free and v == "free") or is_number(v) for v in value)
    free = ' or "free"' if allow_free else ""
    require(ok, f"{key} must be [x, y] numbers{free}, got {value!r}")
    return list(value)


def _check_amplitude(key: str, amp: dict) -> None:
    require(isinstance(amp, dict) and amp.get("kind") in ("constant", "ramp", "table"),
            f"{key}.kind must be one of 'constant', 'ramp', 'table', got {amp!r}")
    kind = amp["kind"]
    _keys(key, amp, {"constant": ("kind",), "ramp": ("kind", "time"), "table": ("kind", "times", "values")}[kind])
    if kind == "ramp":
        _number(f"{key}.time", amp.get("time"), positive=True)
    if kind == "table":
        times, values = amp.get("times"), amp.get("values")
        require(isinstance(times, list) and isinstance(values, list) and len(times) == len(values) >= 2,
                f"{key}.times and .values must be lists of one length >= 2, got {times!r}, {values!r}")
        for k, (t, v) in enumerate(zip(times, values)):
            _number(f"{key}.times[{k}]", t, nonnegative=True)
            _number(f"{key}.values[{k}]", v)
        require(all(b > a for a, b in zip(times, times[1:])), f"{key}.times must increase, got {times!r}")


def _check_set(key: str, spec: dict, n_cracks: int) -> None:
    require(isinstance(spec, dict) and len(spec) == 1 and next(iter(spec)) in SET_KINDS,
            f"{key} must have exactly one of the keys {', '.join(SET_KINDS)}, got {spec!r}")
    kind, value = next(iter(spec.items()))
    if kind in ("box", "circle", "polygon"):
        check_shape(key, {"rectangle" if kind == "box" else kind: value}, kind)
    elif kind == "edge":
        require_choice(f"{key}.edge", value, SIDES)
    elif kind == "near_edges":
        _keys(f"{key}.near_edges", value, ("sides", "distance"))
        sides = value.get("sides")
        require(isinstance(sides, list) and sides and all(s in SIDES for s in sides),
                f"{key}.near_edges.sides must be a list of {', '.join(SIDES)}, got {sides!r}")
        _number(f"{key}.near_edges.distance", value.get("distance"), nonnegative=True)
    else:
        _keys(f"{key}.crack_band", value, ("crack", "width", "side"))
        _crack_index(f"{key}.crack_band.crack", value.get("crack"), n_cracks)
        _number(f"{key}.crack_band.width", value.get("width"), positive=True)
        require_choice(f"{key}.crack_band.side", value.get("side", "both"), ("both", "left", "right"))


def _check_load(key: str, load: dict, sets: dict, n_cracks: int, dtype: str) -> dict:
    require(isinstance(load, dict), f"{key} must be a table, got {load!r}")
    kind = load.get("kind")
    require_choice(f"{key}.kind", kind, LOAD_KINDS)
    target = "crack" if kind == "pressure" else "set"
    _keys(key, load, ("kind", target, "value", "amplitude"))
    out = dict(load)
    value = load.get("value")
    if kind == "pressure":
        _crack_index(f"{key}.crack", load.get("crack"), n_cracks)
        _number(f"{key}.value", value)
    else:
        name = load.get("set")
        require(isinstance(name, str) and name in sets, f"{key}.set must name a point set of [sets] "
                f"({', '.join(sets) or 'none defined'}), got {name!r}")
        if kind == "traction" and not isinstance(value, (list, tuple)):
            require("edge" in sets[name], f"{key}.value: a number (normal tension) needs an edge set; give [tx, ty] "
                    f"Pa for the set {name!r}")
            _number(f"{key}.value", value)
        else:
            out["value"] = _vector(f"{key}.value", value, allow_free=kind == "velocity")
    for v in out["value"] if isinstance(out["value"], list) else [out["value"]]:
        if v != "free":
            require_in_dtype(f"{key}.value", v, dtype, LOAD_UNITS[kind])
    out.setdefault("amplitude", {"kind": "constant"})
    _check_amplitude(f"{key}.amplitude", out["amplitude"])
    return out


def _check_material(spec: dict, dtype: str) -> None:
    _keys("material", spec, _SECTIONS["material"])
    preset = spec.get("preset")
    if preset is None:
        missing = [f for f in MATERIAL_FIELDS if f not in spec]
        require(not missing, f"material.{missing[0] if missing else ''} is needed without a preset "
                f"(or set material.preset to one of {', '.join(PRESETS)})")
    else:
        require_choice("material.preset", preset, tuple(PRESETS))
    for f, unit in MATERIAL_UNITS.items():
        if f in spec:
            _amount(f"material.{f}", spec[f], dtype, unit)
    if "nu" in spec:
        _number("material.nu", spec["nu"])
        require(-1 < spec["nu"] < 0.5, f"material.nu must be in (-1, 0.5), got {spec['nu']!r}")


@dataclasses.dataclass(frozen=True)
class Problem:
    """A checked problem description (module docstring); build one with :meth:`from_dict` or
    :func:`~jaxpd.problem.read_problem`. ``spec`` is its plain, JSON-ready dict, defaults filled."""

    spec: dict

    @classmethod
    def from_dict(cls, spec: dict) -> "Problem":
        """Check ``spec`` (ValueError naming the first bad key) and fill in the defaults."""
        require(isinstance(spec, dict), f"a problem must be a table (dict), got {type(spec).__name__}")
        spec = copy.deepcopy(spec)
        _keys("", spec, _TOP)
        for key in ("name", "body", "discretisation", "time"):
            require(key in spec, f"problem key {key!r} is missing")
        require(isinstance(spec["name"], str) and spec["name"], f"name must be a non-empty string, got {spec['name']!r}")
        for key, default in _DEFAULTS.items():
            spec.setdefault(key, copy.deepcopy(default))
        require(isinstance(spec["allow_disconnected"], bool),
                f"allow_disconnected must be true or false, got {spec['allow_disconnected']!r}")
        for section, allowed in _SECTIONS.items():
            if section != "material":
                _keys(section, spec[section], allowed)
                spec[section] = {**_SECTION_DEFAULTS[section], **spec[section]}
        for section, required in _REQUIRED.items():
            for key in required:
                require(key in spec[section], f"{section}.{key} is missing")
        m = spec["model"]
        require_choice("model.dtype", m["dtype"], ("float32", "float64"))
        _check_material(spec["material"], m["dtype"])
        cls._check_body(spec["body"])
        d = spec["discretisation"]
        _amount("discretisation.dx", d["dx"], m["dtype"], "m")
        _amount("discretisation.horizon", d["horizon"], m["dtype"], "m")
        require(d["horizon"] >= d["dx"], f"discretisation.horizon must be >= dx = {d['dx']} m, got {d['horizon']}")
        require_choice("discretisation.partial_volume", d["partial_volume"], ("full", "linear", "exact"))
        t = spec["time"]
        _amount("time.dt", t["dt"], m["dtype"], "s")  # the step is a device number; the others stay on the host
        for key in ("t_end", "dump_interval"):
            _number(f"time.{key}", t[key], positive=True)
        require_choice("time.scheme", t["scheme"], ("explicit", "implicit"))
        require(isinstance(t["allow_unstable"], bool), f"time.allow_unstable must be true or false, "
                f"got {t['allow_unstable']!r}")
        require(isinstance(spec["cracks"], list), f"cracks must be a list of tables, got {spec['cracks']!r}")
        for k, crack in enumerate(spec["cracks"]):
            key = f"cracks[{k}]"
            _keys(key, crack, ("points", "tracked"))
            pts = crack.get("points")
            require(isinstance(pts, list) and len(pts) >= 2, f"{key}.points must be a list of >= 2 [x, y] points (m)")
            for j, p in enumerate(pts):
                _vector(f"{key}.points[{j}]", p)
            require(all(math.dist(a, b) > 1e-9 * d["dx"] for a, b in zip(pts, pts[1:])),
                    f"{key}.points must not repeat a point (consecutive points more than 1e-9 dx apart)")
            crack.setdefault("tracked", True)
            require(isinstance(crack["tracked"], bool), f"{key}.tracked must be true or false")
        n_cracks = len(spec["cracks"])
        require(isinstance(spec["sets"], dict), f"sets must be a table of named point sets, got {spec['sets']!r}")
        for name, s in spec["sets"].items():
            _check_set(f"sets.{name}", s, n_cracks)
        require(isinstance(spec["loads"], list), f"loads must be a list of tables, got {spec['loads']!r}")
        spec["loads"] = [_check_load(f"loads[{k}]", load, spec["sets"], n_cracks, m["dtype"])
                         for k, load in enumerate(spec["loads"])]
        require(isinstance(spec["no_fail"], list)
                and all(isinstance(n, str) and n in spec["sets"] for n in spec["no_fail"]),
                f"no_fail must be a list of point-set names of [sets] ({', '.join(spec['sets']) or 'none'}), "
                f"got {spec['no_fail']!r}")
        require_choice("model.kind", m["kind"], MODEL_KINDS)
        region = m["pd_region"]
        if isinstance(region, str):
            require(region in spec["sets"], f"model.pd_region must name a point set of [sets] or be a shape, "
                    f"got {region!r}")
        elif region is not None:
            check_shape("model.pd_region", region)
        require(m["kind"] != "coupled" or region is not None, "model.pd_region is needed for model.kind = 'coupled'")
        if "adaptive" in m:
            gone = [k for k in ("windows", "window") if isinstance(m["adaptive"], dict) and k in m["adaptive"]]
            require(not gone, f"model.adaptive.{gone[0] if gone else ''} is gone: the PD nodes are held in slots, "
                    "size them with model.adaptive.pd_capacity (PD nodes)")
            _keys("model.adaptive", m["adaptive"], tuple(f.name for f in dataclasses.fields(AdaptiveOptions)))
            try:
                AdaptiveOptions(**m["adaptive"])
            except ValueError as err:  # its messages start with the option's name
                raise ValueError(f"model.adaptive.{err}") from None
        require(isinstance(spec["references"], dict), "references must be a table")
        _require_plain("", spec)
        return cls(spec)

    @staticmethod
    def _check_body(body) -> None:
        require(isinstance(body, list) and body, "body must be a non-empty list of {add = SHAPE} / {subtract = SHAPE}")
        for k, part in enumerate(body):
            key = f"body[{k}]"
            require(isinstance(part, dict) and len(part) == 1 and next(iter(part)) in ("add", "subtract"),
                    f"{key} must be {{add = SHAPE}} or {{subtract = SHAPE}}, got {part!r}")
            require(k > 0 or "add" in part, "body[0] must be {add = SHAPE}: the body starts from a shape")
            check_shape(f"{key}.{next(iter(part))}", next(iter(part.values())))

    def to_dict(self) -> dict:
        """A deep copy of the checked description (JSON-ready)."""
        return copy.deepcopy(self.spec)

    def replace(self, **sections) -> "Problem":
        """A checked copy with top-level keys replaced, or merged for tables given as dicts with
        ``merge=True`` semantics: ``problem.replace(time={"t_end": 2e-6})`` keeps the other time keys."""
        spec = self.to_dict()
        for key, value in sections.items():
            if isinstance(value, dict) and isinstance(spec.get(key), dict) and key in _SECTIONS:
                spec[key] = {**spec[key], **value}
            else:
                spec[key] = value
        return Problem.from_dict(spec)

    @property
    def name(self) -> str:
        return self.spec["name"]
