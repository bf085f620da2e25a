"""A problem on its lattice (host side, numpy): the body's nodes, the cracks, the point sets and
the nodal loads, checked against each other before any model is built."""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy import ndimage

from jaxpd.checks import require
from jaxpd.geometry import Lattice, Segment
from jaxpd.materials import PRESETS, Material, micromodulus
from jaxpd.pd.model import traction_load
from jaxpd.problem.memory import require_fits
from jaxpd.problem.shapes import bounds, contains
from jaxpd.problem.spec import MATERIAL_FIELDS, Problem, require_in_dtype


@dataclasses.dataclass(frozen=True)
class Layout:
    """A problem laid out on its lattice.

    - ``lattice``; ``material``; ``body``: ``(ny, nx)`` bool, the nodes of the body.
    - ``cracks``: every crack as its segments; ``tracked``: the last segment of each tracked crack
      (its end is the tip that the observables follow).
    - ``sets``: name -> ``(ny, nx)`` bool, each within the body and not empty.
    - ``load``: ``(2, ny, nx)`` nodal forces (N) of the constant loads; ``timed_loads``: list of
      ``(pattern (2, ny, nx) N, amplitude spec)``.
    - ``velocity_mask``, ``velocity``: ``(2, ny, nx)`` prescribed dofs and their constant velocity
      (m/s); ``timed_velocities``: list of ``(pattern m/s, amplitude spec)``.
    - ``no_fail``: ``(ny, nx)`` bool or None; ``pd_nodes``: ``(ny, nx)`` bool or None (the PD region).
    """

    lattice: Lattice
    material: Material
    body: np.ndarray
    cracks: tuple[tuple[Segment, ...], ...]
    tracked: tuple[Segment, ...]
    sets: dict
    load: np.ndarray
    timed_loads: list
    velocity_mask: np.ndarray
    velocity: np.ndarray
    timed_velocities: list
    no_fail: np.ndarray | None
    pd_nodes: np.ndarray | None


def material_of(spec: dict) -> Material:
    """The :class:`~jaxpd.materials.Material` of a problem's ``material`` table (preset and overrides)."""
    given = {k: float(spec[k]) for k in MATERIAL_FIELDS if k in spec}
    if "preset" not in spec:
        return Material(**given)
    base = PRESETS[spec["preset"]]()
    return base.replace(**given) if given else base


def _extent(problem: Problem) -> tuple[float, float, float, float]:
    """``(x0, y0, length, height)`` (m): the bounding box of the body's added shapes."""
    boxes = np.array([bounds(part["add"]) for part in problem.spec["body"] if "add" in part])
    x0, y0 = boxes[:, 0].min(), boxes[:, 1].min()
    return x0, y0, boxes[:, 2].max() - x0, boxes[:, 3].max() - y0


def _lattice(problem: Problem, thickness: float) -> Lattice:
    """The lattice covering the bounding box of the body's added shapes, from its lower-left corner."""
    dx = float(problem.spec["discretisation"]["dx"])
    x0, y0, length, height = _extent(problem)
    if x0 == 0.0 and y0 == 0.0:
        try:  # the paper's plates: exactly Lattice.rectangle
            return Lattice.rectangle(length, height, dx, thickness)
        except ValueError:
            pass
    nx, ny = (max(1, int(np.ceil(v / dx - 1e-9))) for v in (length, height))
    return Lattice(nx=nx, ny=ny, dx=dx, thickness=thickness, origin=(float(x0), float(y0)))


def _misfit(problem: Problem, lattice: Lattice) -> str:
    """Why an edge set may select no node: "" when the lattice ends on the body's bounding box;
    else dx does not divide its size, and the lattice's outermost node rows/columns overhang it."""
    _, _, length, height = _extent(problem)
    if max(lattice.length - length, lattice.height - height) < 1e-6 * lattice.dx:
        return ""
    return (f": discretisation.dx = {lattice.dx:g} m must divide the body's size {length:g} x {height:g} m, or the "
            "lattice's outermost node rows and columns, which edge sets select, lie outside the body")


def _require_model_in_dtype(problem: Problem, lattice: Lattice, material: Material) -> None:
    """The products of the material and the lattice that a model holds in the run's dtype neither
    overflow nor underflow it: the nodal mass ρV and the bond stiffness c0 V² β, whose factors the
    micromodulus c0 and V² are cast apart (V = Δx² h, the nodal volume). ValueError naming the keys."""
    dtype, horizon = problem.spec["model"]["dtype"], float(problem.spec["discretisation"]["horizon"])
    volume = lattice.volume
    with np.errstate(over="ignore", under="ignore"):
        c0 = float(micromodulus(material, horizon))
    for what, value, unit in (
        ("the nodal mass rho dx^2 h of material.rho, material.thickness and discretisation.dx",
         float(material.rho) * volume, "kg"),
        ("the micromodulus 9E/(pi h delta^3) of material.E, material.thickness and discretisation.horizon", c0, "N/m^6"),
        ("the squared nodal volume (dx^2 h)^2 of material.thickness and discretisation.dx", volume * volume, "m^6"),
        ("the bond stiffness c0 (dx^2 h)^2 of material.E, material.thickness, discretisation.dx and horizon",
         c0 * volume * volume, "N"),
    ):
        require_in_dtype(what, value, dtype, unit, nonzero=True)


def _body(problem: Problem, lattice: Lattice) -> np.ndarray:
    x, y = lattice.coordinates()
    tol = 1e-9 * lattice.dx
    body = np.zeros(lattice.shape, bool)
    for part in problem.spec["body"]:
        (op, shape), = part.items()
        inside = contains(shape, x, y, tol)
        body = body | inside if op == "add" else body & ~inside
    require(body.any(), "body holds no lattice node: check its shapes and discretisation.dx")
    if not problem.spec["allow_disconnected"]:
        _, pieces = ndimage.label(body, structure=np.ones((3, 3)))
        require(pieces == 1, f"body falls apart into {pieces} pieces at dx = {lattice.dx:g} m (a hole or "
                "subtracted shape cuts it): set allow_disconnected = true if that is meant")
    return body


def _cracks(problem: Problem, lattice: Lattice, body: np.ndarray):
    cracks, tracked = [], []
    points = lattice.points()[body.ravel()]
    for k, crack in enumerate(problem.spec["cracks"]):
        pts = [tuple(float(v) for v in p) for p in crack["points"]]
        segments = tuple(Segment(a, b) for a, b in zip(pts, pts[1:]))
        for s in segments:
            try:
                s.check_inside(lattice)
            except ValueError as err:
                raise ValueError(f"cracks[{k}]: {err}") from None
        near = min(_distance(s, points).min() for s in segments)
        require(near <= lattice.dx, f"cracks[{k}] lies outside the body (no body node within dx = {lattice.dx:g} m)")
        cracks.append(segments)
        if crack["tracked"]:
            tracked.append(segments[-1])
    return tuple(cracks), tuple(tracked)


def _distance(segment: Segment, points: np.ndarray) -> np.ndarray:
    a, b = np.asarray(segment.start), np.asarray(segment.end)
    t = np.clip((points - a) @ (b - a) / np.dot(b - a, b - a), 0.0, 1.0)
    return np.linalg.norm(points - (a + t[:, None] * (b - a)), axis=1)


def _side(segment: Segment, x: np.ndarray, y: np.ndarray):
    """``(along, offset)`` of points relative to ``segment``: position along it (0..1 on it) and
    the signed distance to its line (m, > 0 on its left seen from start to end)."""
    a, b = np.asarray(segment.start), np.asarray(segment.end)
    d = b - a
    length = np.hypot(*d)
    along = ((x - a[0]) * d[0] + (y - a[1]) * d[1]) / length**2
    offset = (d[0] * (y - a[1]) - d[1] * (x - a[0])) / length
    return along, offset


def _point_set(name: str, spec: dict, lattice: Lattice, body: np.ndarray, cracks, misfit: str) -> np.ndarray:
    """The nodes of the point set ``name``; ``misfit``: what to add when an edge set selects none (:func:`_misfit`)."""
    (kind, value), = spec.items()
    x, y = lattice.coordinates()
    tol = 1e-9 * lattice.dx
    if kind in ("box", "circle", "polygon"):
        mask = contains({"rectangle" if kind == "box" else kind: value}, x, y, tol)
    elif kind == "edge":
        mask = lattice.edge(value)
    elif kind == "near_edges":
        mask = lattice.near_edges(float(value["distance"]), tuple(value["sides"]))
    else:
        mask = np.zeros(lattice.shape, bool)
        side = value.get("side", "both")
        for segment in cracks[value["crack"]]:
            along, offset = _side(segment, x, y)
            band = (along >= 0) & (along <= 1) & (np.abs(offset) <= float(value["width"]) + tol)
            if side != "both":
                band &= (offset > 0) if side == "left" else (offset < 0)
            mask |= band
    mask &= body
    require(mask.any(), f"sets.{name} selects no node of the body{misfit if kind in ('edge', 'near_edges') else ''}")
    return mask


def _pressure(lattice: Lattice, body: np.ndarray, segments, pressure: float) -> np.ndarray:
    """Nodal forces (N) of a pressure (Pa) on both faces of a crack: on each face of each segment,
    the nodes of the first row (|offset| < Δx) share p·L·h equally, pushed away from the crack."""
    x, y = lattice.coordinates()
    force = np.zeros((2,) + lattice.shape)
    for segment in segments:
        along, offset = _side(segment, x, y)
        d = np.asarray(segment.end) - np.asarray(segment.start)
        length = float(np.hypot(*d))
        normal = np.array([-d[1], d[0]]) / length  # towards the left face
        for sign in (1.0, -1.0):
            face = body & (along >= 0) & (along <= 1) & (sign * offset > 0) & (sign * offset < lattice.dx)
            require(face.any(), "a crack face under pressure has no body node beside it")
            share = pressure * length * lattice.thickness / face.sum()
            for c in range(2):
                force[c][face] += sign * normal[c] * share
    return force


def _loads(problem: Problem, lattice: Lattice, body, sets, cracks):
    shape = (2,) + lattice.shape
    load, timed_loads = np.zeros(shape), []
    mask, velocity, timed_velocities = np.zeros(shape, bool), np.zeros(shape), []
    for spec in problem.spec["loads"]:
        kind, value, amplitude = spec["kind"], spec["value"], spec["amplitude"]
        constant = amplitude["kind"] == "constant"
        if kind == "velocity":
            nodes = sets[spec["set"]]
            pattern = np.zeros(shape)
            for c, v in enumerate(value):
                if v != "free":
                    mask[c] |= nodes
                    pattern[c][nodes] = float(v)
            if constant:
                velocity = np.where(pattern != 0, pattern, velocity)
            else:
                timed_velocities.append((pattern, amplitude))
            continue
        if kind == "pressure":
            pattern = _pressure(lattice, body, cracks[spec["crack"]], float(value))
        elif kind == "traction" and not isinstance(value, list):
            side = problem.spec["sets"][spec["set"]]["edge"]
            pattern = traction_load(lattice, side, float(value)) * sets[spec["set"]][None]
        else:
            scale = lattice.dx * lattice.thickness if kind == "traction" else lattice.volume
            pattern = np.zeros(shape)
            for c in range(2):
                pattern[c][sets[spec["set"]]] = float(value[c]) * scale
        if constant:
            load = load + pattern
        else:
            timed_loads.append((pattern, amplitude))
    return load, timed_loads, mask, velocity, timed_velocities


def _pd_nodes(problem: Problem, lattice: Lattice, body, sets):
    region = problem.spec["model"]["pd_region"]
    if region is None:
        return None
    if isinstance(region, str):
        return sets[region]
    x, y = lattice.coordinates()
    nodes = contains(region, x, y, 1e-9 * lattice.dx) & body
    require(nodes.any(), "model.pd_region holds no node of the body")
    return nodes


def layout(problem: Problem) -> Layout:
    """Lay ``problem`` out on its lattice, refusing (ValueError, naming the key) what does not fit:
    a material and dx whose model overflows its dtype, a body without nodes or in several pieces, a
    crack outside the body, an empty point set."""
    material = material_of(problem.spec["material"])
    lattice = _lattice(problem, float(material.thickness))
    require_fits(lattice, float(problem.spec["discretisation"]["horizon"]))
    _require_model_in_dtype(problem, lattice, material)
    body = _body(problem, lattice)
    cracks, tracked = _cracks(problem, lattice, body)
    misfit = _misfit(problem, lattice)
    sets = {name: _point_set(name, spec, lattice, body, cracks, misfit) for name, spec in problem.spec["sets"].items()}
    load, timed_loads, mask, velocity, timed_velocities = _loads(problem, lattice, body, sets, cracks)
    no_fail = None
    for name in problem.spec["no_fail"]:
        no_fail = sets[name] if no_fail is None else no_fail | sets[name]
    return Layout(lattice=lattice, material=material, body=body, cracks=cracks, tracked=tracked, sets=sets, load=load,
                  timed_loads=timed_loads, velocity_mask=mask, velocity=velocity, timed_velocities=timed_velocities,
                  no_fail=no_fail, pd_nodes=_pd_nodes(problem, lattice, body, sets))
