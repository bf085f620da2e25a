"""A complete run specification: model, initial state, time step and dump schedule."""

from __future__ import annotations

import dataclasses
from typing import Any

import jax.numpy as jnp

from jaxpd.checks import require, require_choice, require_positive
from jaxpd.geometry import Segment
from jaxpd.integrate import State, initial_state


@dataclasses.dataclass
class Simulation:
    """What :func:`jaxpd.run` needs.

    - ``name``: case name; ``config``: JSON-serialisable description (written to the output).
    - ``model``: a :class:`~jaxpd.model.Model`; ``state``: the initial :class:`~jaxpd.integrate.State`.
    - ``dt``: time step (s); ``n_steps``: steps to take; ``dump_every``: steps between dumps.
    - ``cracks``: pre-cracks whose growth is tracked (one tracked crack each).
    - ``scheme``: ``"explicit"`` (central difference) or ``"implicit"`` (the paper's listed
      average-acceleration Newmark scheme).
    """

    name: str
    model: Any
    state: State
    dt: float
    n_steps: int
    dump_every: int
    cracks: tuple[Segment, ...] = ()
    config: dict = dataclasses.field(default_factory=dict)
    scheme: str = "explicit"

    @property
    def dtype(self) -> str:
        return str(self.model.dtype)


SCHEMES = ("explicit", "implicit")


def make_simulation(
    name, model, history, *, dt, t_end, dump_interval, cracks=(), config=None, allow_unstable=False,
    scheme="explicit",
) -> Simulation:
    """Check the time parameters and assemble a :class:`Simulation`.

    ``dt`` (s) above the model's stable step is refused unless ``allow_unstable`` (the implicit
    scheme is unconditionally stable for linear problems, but the check is kept: accuracy and
    bond breaking need explicit-size steps); ``t_end`` and ``dump_interval`` (s) are rounded to
    whole steps; ``scheme`` is ``"explicit"`` or ``"implicit"``.
    """
    require_choice("scheme", scheme, SCHEMES)
    require_positive("dt", dt, "s")
    require_positive("t_end", t_end, "s")
    require_positive("dump_interval", dump_interval, "s")
    stable = model.stable_dt()
    require(
        allow_unstable or dt <= stable,
        f"dt must be <= the stable step {stable:.4g} s for this model, got {dt:.4g} s "
        "(pass allow_unstable=True / --allow-unstable to override)",
    )
    n_steps = max(1, round(t_end / dt))
    dump_every = max(1, min(n_steps, round(dump_interval / dt)))
    state = initial_state(model, history)
    cfg = dict(config or {})
    cfg.update(dt_s=dt, t_end_s=n_steps * dt, dump_every=dump_every, n_steps=n_steps, stable_dt_s=stable,
               dtype=str(jnp.dtype(model.dtype)), scheme=scheme)
    return Simulation(name=name, model=model, state=state, dt=float(dt), n_steps=n_steps,
                      dump_every=dump_every, cracks=tuple(cracks), config=cfg, scheme=scheme)
