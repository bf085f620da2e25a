"""A complete run description: model, initial state, scheme, time step, dump schedule, and the
host-side facts (lattice geometry, case name, configuration) that the traced model leaves out."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import jax.numpy as jnp

from jaxpd.checks import require, require_choice, require_positive, warn
from jaxpd.geometry import Lattice, Segment
from jaxpd.solve import AbstractScheme, CentralDifference, ImplicitNewmark, State

#: Most steps of one run: the step counter of the State is an int32.
MAX_STEPS = 2**31 - 1
#: The schemes by the name the CLI and the output use.
SCHEMES = {"explicit": CentralDifference(), "implicit": ImplicitNewmark()}


def scheme_name(scheme: AbstractScheme) -> str:
    """The name of a scheme: its key in :data:`SCHEMES` for the built-in ones, else its class name."""
    return {type(s): name for name, s in SCHEMES.items()}.get(type(scheme), type(scheme).__name__)


@dataclasses.dataclass
class Simulation:
    """What :func:`jaxpd.run` needs.

    - ``name``: case name; ``config``: JSON-serialisable description (written to the output).
    - ``model``: an :class:`~jaxpd.model.AbstractModel`; ``state``: the initial :class:`~jaxpd.solve.State`.
    - ``lattice``: the :class:`~jaxpd.geometry.Lattice` the model was built on (spacing, origin, thickness).
    - ``dt``: time step (s); ``n_steps``: steps to take; ``dump_every``: steps between dumps.
    - ``cracks``: pre-cracks whose growth is tracked (one tracked crack each).
    - ``scheme``: the :class:`~jaxpd.solve.AbstractScheme`.
    - ``mesh``: the device mesh the plate is split over (:func:`jaxpd.shard`), None on one device.
    - ``adapt``: the :class:`~jaxpd.adaptive.AdaptiveDivision` of an adaptive run (the runner
      calls its ``switch`` every ``switch_every`` steps), else None.

    A simulation made by :func:`jaxpd.problem.discretise` holds its problem in
    ``config["problem"]``, so that its run file can rebuild it (:func:`jaxpd.problem.simulation_of`).
    """

    name: str
    model: Any
    state: State
    lattice: Lattice
    dt: float
    n_steps: int
    dump_every: int
    cracks: tuple[Segment, ...] = ()
    config: dict = dataclasses.field(default_factory=dict)
    scheme: AbstractScheme = CentralDifference()
    mesh: Any = None
    adapt: Any = None

    @property
    def dtype(self) -> str:
        return str(self.model.dtype)


def require_simulation(name: str, value) -> None:
    """``value`` is a :class:`Simulation` (ValueError naming ``name`` and what was given)."""
    require(isinstance(value, Simulation), f"{name} must be a jaxpd Simulation (from a case function such as "
            f"jaxpd.branching, or jaxpd.discretise), got {type(value).__name__}")


def check_times(dt, t_end, dump_interval) -> None:
    """ValueError unless ``dt``, ``t_end`` and ``dump_interval`` (s) are numbers > 0 and ``t_end``
    is at most :data:`MAX_STEPS` steps of ``dt`` (cheap: the case functions call it before building)."""
    require_positive("dt", dt, "s")
    require_positive("t_end", t_end, "s")
    require_positive("dump_interval", dump_interval, "s")
    require(t_end / dt <= MAX_STEPS, f"t_end / dt must be at most {MAX_STEPS} steps (the int32 step counter), got "
            f"{t_end:.4g} s / {dt:.4g} s = {t_end / dt:.4g}: raise dt or lower t_end")


def _steps(dt: float, t_end: float, dump_interval: float) -> tuple[int, int]:
    """``(n_steps, dump_every)``: ``t_end`` and ``dump_interval`` in whole steps of ``dt``, with a
    :class:`~jaxpd.checks.JaxpdWarning` saying what is used when that changes them."""
    n_steps = max(1, round(t_end / dt))
    if not math.isclose(n_steps * dt, t_end, rel_tol=1e-9):
        warn(f"t_end = {t_end:.6g} s is not a whole number of steps of dt = {dt:.6g} s: running {n_steps} steps, "
             f"to t_end = {n_steps * dt:.6g} s")
    dump_every = round(dump_interval / dt)
    if dump_every > n_steps:
        warn(f"dump_interval = {dump_interval:.6g} s is longer than the run ({n_steps * dt:.6g} s): dumping at "
             "t = 0 and at the end only")
    elif dump_every < 1 or not math.isclose(dump_every * dt, dump_interval, rel_tol=1e-9):
        dump_every = max(1, dump_every)
        warn(f"dump_interval = {dump_interval:.6g} s is not a whole number of steps of dt = {dt:.6g} s: dumping "
             f"every {dump_every} steps ({dump_every * dt:.6g} s)")
    return n_steps, max(1, min(n_steps, dump_every))


def make_simulation(
    name, model, history, *, lattice: Lattice, dt, t_end, dump_interval, cracks=(), config=None, allow_unstable=False,
    scheme="explicit",
) -> Simulation:
    """Check the time parameters and assemble a :class:`Simulation`.

    ``lattice``: the lattice ``model`` was built on. ``dt`` (s) above the model's stable step is
    refused unless ``allow_unstable`` (the implicit scheme is unconditionally stable for linear
    problems, but the check is kept: accuracy and bond breaking need explicit-size steps);
    ``t_end`` and ``dump_interval`` (s) are rounded to whole steps (at most :data:`MAX_STEPS`),
    with a :class:`~jaxpd.checks.JaxpdWarning` when that changes them; ``scheme`` is
    ``"explicit"``, ``"implicit"`` (:data:`SCHEMES`) or an :class:`~jaxpd.solve.AbstractScheme`.
    """
    if not isinstance(scheme, AbstractScheme):
        require_choice("scheme", scheme, tuple(SCHEMES))
        scheme = SCHEMES[scheme]
    check_times(dt, t_end, dump_interval)
    require(tuple(lattice.shape) == tuple(model.region().shape),
            f"lattice shape {lattice.shape} does not match the model's {model.region().shape}")
    stable = model.stable_dt()
    require(
        allow_unstable or dt <= stable,
        f"dt must be <= the stable step {stable:.4g} s for this model, got {dt:.4g} s "
        "(pass allow_unstable=True / --allow-unstable to override)",
    )
    n_steps, dump_every = _steps(float(dt), float(t_end), float(dump_interval))
    state = scheme.init(model, history)
    cfg = dict(config or {})
    cfg.update(dt_s=dt, t_end_s=n_steps * dt, dump_every=dump_every, n_steps=n_steps, stable_dt_s=stable,
               dtype=str(jnp.dtype(model.dtype)), scheme=scheme_name(scheme))
    return Simulation(name=name, model=model, state=state, lattice=lattice, dt=float(dt), n_steps=n_steps,
                      dump_every=dump_every, cracks=tuple(cracks), config=cfg, scheme=scheme)
