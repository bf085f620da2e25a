"""Pure-XFEM plates through the shared integrator, runner and HDF5 output."""

import numpy as np
import pytest

import jaxpd
from jaxpd.model import REGIONS
from jaxpd.materials import longitudinal_speed
from jaxpd.xfem import build_xfem_model

DX = 0.25e-3


@pytest.fixture(scope="module")
def cut_plate():
    """Duran plate 20 × 10 mm at Δx = 0.25 mm, cut through by a crack midway between node rows."""
    mat = jaxpd.duran50()
    lattice = jaxpd.Lattice.rectangle(20e-3, 10e-3, DX, 1e-3)
    crack = jaxpd.Segment((0.0, 5e-3), (20e-3, 5e-3))
    load = jaxpd.traction_load(lattice, "top", 12e6) + jaxpd.traction_load(lattice, "bottom", 12e6)
    model, history = build_xfem_model(lattice, mat, cracks=(crack,), load=load)
    return mat, lattice, model, history


def test_fully_cut_lattice_critical_step(cut_plate):
    mat, _, model, _ = cut_plate
    ratio = model.stable_dt() / (DX / float(longitudinal_speed(mat)))
    assert ratio >= 0.85
    assert model.stable_dt() > 25e-9  # the paper's step is stable at Δx = 0.25 mm


def test_paper_step_runs_stably_and_crack_opens(cut_plate, tmp_path):
    mat, lattice, model, history = cut_plate
    sim = jaxpd.make_simulation("xfem_strip", model, history, lattice=lattice, dt=25e-9, t_end=10e-6,
                                dump_interval=2e-6)
    result = jaxpd.run(sim, tmp_path / "x.h5", save_fields=True, progress=False)
    uy = np.asarray(result.state.u[0][1])
    assert np.all(np.isfinite(uy))
    opening = uy[lattice.ny // 2] - uy[lattice.ny // 2 - 1]  # across the crack, the two node rows beside it
    assert np.all(opening > 0)
    assert np.max(np.abs(np.asarray(result.state.u[1]))) > 0  # enriched dofs carry the jump
    data = jaxpd.read(tmp_path / "x.h5")
    assert data.displacement.shape == (6, 2, lattice.ny, lattice.nx)
    assert np.all(data.region == REGIONS["xfe"])
    np.testing.assert_array_equal(data.displacement[-1], np.asarray(result.state.u[0]))


def test_step_above_critical_is_refused(cut_plate):
    _, lattice, model, history = cut_plate
    with pytest.raises(ValueError, match="dt must be <= the stable step"):
        jaxpd.make_simulation("xfem_strip", model, history, lattice=lattice, dt=2 * model.stable_dt(), t_end=1e-6,
                              dump_interval=1e-7)
