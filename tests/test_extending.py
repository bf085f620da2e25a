"""The worked examples of docs/architecture.md: a new scheme and a new breaking rule plug into the
one stepping core and give the numbers they should."""

import jax
import jax.numpy as jnp
import numpy as np

import jaxpd


class Leapfrog(jaxpd.AbstractScheme):  # velocity Verlet, the same as central difference
    def step(self, model, state, dt):
        v_half = jax.tree.map(lambda v, a: v + 0.5 * dt * a, state.v, state.a)
        u = jax.tree.map(lambda u, v: u + dt * v, state.u, v_half)
        a, bonds = jaxpd.solve.state.acceleration(model, u, state.bonds, state.t + dt)
        v = jax.tree.map(lambda v, a: v + 0.5 * dt * a, v_half, a)
        result, failed = jaxpd.solve.results.first_failure(
            state.result, state.failed_step, jaxpd.solve.state.step_outcome(model, u, v), state.step + 1)
        return jaxpd.State(u=u, v=v, a=a, bonds=bonds, t=state.t + dt, step=state.step + 1,
                           failed_step=failed, result=result), {}


class DelayedBreaking(jaxpd.BreakingRule):  # a bond breaks after `n` steps above s_c
    n: int = 3

    def initial(self, intact, dtype):
        return jnp.where(intact, 0, self.n).astype(jnp.int32)  # steps spent above s_c

    def update(self, history, stretch, s_c, breakable):
        over = breakable & (stretch >= s_c)
        return jnp.where(history >= self.n, history, jnp.where(over, history + 1, 0))

    def weight(self, history, s_c, dtype):
        return (history < self.n).astype(dtype)


def test_a_new_scheme_runs_through_make_simulation_and_run(x64):
    plain = jaxpd.branching(1, dtype="float64", t_end=16e-6)
    leap = jaxpd.make_simulation("branching", plain.model, plain.state.bonds, lattice=plain.lattice, dt=plain.dt,
                                 t_end=16e-6, dump_interval=2e-6, cracks=plain.cracks, scheme=Leapfrog())
    a, b = jaxpd.run(plain, progress=False), jaxpd.run(leap, progress=False)
    assert b.summary["scheme"] == "Leapfrog" and b.summary["status"] == "ok"
    assert a.summary["tip_x_m"][0] > 55e-3  # the crack has grown
    np.testing.assert_allclose(np.asarray(b.state.u), np.asarray(a.state.u), rtol=1e-6,
                               atol=1e-6 * float(jnp.abs(a.state.u).max()))  # the same scheme up to round-off
    assert a.summary["tip_x_m"] == b.summary["tip_x_m"]


def test_a_new_breaking_rule_plugs_into_build_model(x64):
    lattice = jaxpd.Lattice.rectangle(0.1, 0.04, 1e-3, 1e-3)
    notch = jaxpd.Segment((0.0, 0.02), (0.05, 0.02))
    load = jaxpd.traction_load(lattice, "top", 12e6) + jaxpd.traction_load(lattice, "bottom", 12e6)
    edges = lattice.near_edges(4e-3, ("bottom", "top"))

    def tip(rule):
        model, history = jaxpd.build_model(lattice, jaxpd.duran50(), 4e-3, cracks=(notch,), load=load, no_fail=edges,
                                           rule=rule, dtype=jnp.float64)
        sim = jaxpd.make_simulation("plate", model, history, lattice=lattice, dt=25e-9, t_end=16e-6,
                                    dump_interval=2e-6, cracks=(notch,))
        return jaxpd.run(sim, progress=False)

    hard, once, slow = tip(jaxpd.HardBreaking()), tip(DelayedBreaking(n=1)), tip(DelayedBreaking(n=40))
    np.testing.assert_array_equal(once.damage, hard.damage)  # n = 1 is brittle breaking, bit for bit
    assert hard.summary["tip_x_m"][0] > 55e-3  # the crack has grown by 16 µs
    assert slow.summary["tip_x_m"][0] < hard.summary["tip_x_m"][0]  # a delay holds the crack back
