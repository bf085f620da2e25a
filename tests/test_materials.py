import numpy as np
import pytest

import jaxpd

# REFERENCE.md §1 (h = 1 mm): (material, delta, c0, s_c)
TABLE = [
    (jaxpd.duran50, 4e-3, 2.9096e21, 1.0467e-3),
    (jaxpd.duran50, 2e-3, 2.3276e22, 1.4802e-3),
    (jaxpd.duran50, 1e-3, 1.8621e23, 2.0934e-3),
    (jaxpd.soda_lime, 4e-3, 3.2229e21, 8.0901e-4),
    (jaxpd.soda_lime, 2e-3, 2.5783e22, 1.1441e-3),
    (jaxpd.soda_lime, 1e-3, 2.0626e23, 1.6180e-3),
    (jaxpd.maraging_steel, 2e-3, 6.8039e22, 9.0256e-3),
]


@pytest.mark.parametrize("make, delta, c0, sc", TABLE)
def test_pd_constants_match_reference(make, delta, c0, sc):
    mat = make()
    assert float(jaxpd.micromodulus(mat, delta)) == pytest.approx(c0, rel=1e-4)
    assert float(jaxpd.critical_stretch(mat, delta)) == pytest.approx(sc, rel=1e-4)


@pytest.mark.parametrize(
    "make, nu, expected",
    [(jaxpd.soda_lime, 0.22, 3156), (jaxpd.soda_lime, 1 / 3, 3058), (jaxpd.maraging_steel, 0.3, 2769),
     (jaxpd.maraging_steel, 1 / 3, 2744), (jaxpd.duran50, 0.2, 3151)],
)
def test_rayleigh_speed(make, nu, expected):
    assert jaxpd.rayleigh_speed(make().replace(nu=nu)) == pytest.approx(expected, abs=1.0)


@pytest.mark.parametrize(
    "field, value, words",
    [("E", 0.0, "E must be > 0"), ("rho", -1.0, "rho must be > 0"), ("G_c", 0.0, "G_c must be > 0"),
     ("thickness", 0.0, "thickness must be > 0"), ("nu", 0.5, "nu must be in (-1.0, 0.5)"),
     ("nu", -1.0, "nu must be in (-1.0, 0.5)")],
)
def test_bad_material_is_refused(field, value, words):
    with pytest.raises(ValueError, match=words.replace("(", r"\(").replace(")", r"\)")):
        jaxpd.duran50().replace(**{field: value})


def test_material_is_a_differentiable_pytree():
    import jax

    grad = jax.grad(lambda E: jaxpd.critical_stretch(jaxpd.duran50().replace(E=E), 4e-3))(65e9)
    sc = float(jaxpd.critical_stretch(jaxpd.duran50(), 4e-3))
    assert float(grad) == pytest.approx(-0.5 * sc / 65e9, rel=1e-4)
    assert np.isfinite(float(grad))


def _plate(material: dict, dtype: str = "float32") -> dict:
    """A 4 × 4 mm plate problem of ``material`` (Δx = 1 mm, δ = 3 mm)."""
    return dict(name="plate", body=[{"add": {"rectangle": [0.0, 0.0, 4e-3, 4e-3]}}], material=material,
                discretisation=dict(dx=1e-3, horizon=3e-3), time=dict(dt=1e-8, t_end=1e-7, dump_interval=1e-7),
                model={"dtype": dtype})


@pytest.mark.parametrize("field, value, words", [
    ("rho", 1e300, "material.rho must lie in the range of float32 (magnitude 1.2e-38 to 3.4e+38 kg/m^3), got 1e+300"),
    ("thickness", 1e-300, "material.thickness must lie in the range of float32 (magnitude 1.2e-38 to 3.4e+38 m), "
                          "got 1e-300"),
    ("E", 1e39, "material.E must lie in the range of float32 (magnitude 1.2e-38 to 3.4e+38 Pa), got 1e+39"),
])
def test_material_beyond_the_run_dtype_is_refused(field, value, words):
    """A constant finite in float64 but inf or 0 in the run's float32 (a stable step of inf or nan s)."""
    with pytest.raises(ValueError) as err:
        jaxpd.Problem.from_dict(_plate({"preset": "duran50", field: value}))
    assert words in str(err.value)
    jaxpd.Problem.from_dict(_plate({"preset": "duran50", field: value}, "float64"))


@pytest.mark.parametrize("field, value, words", [
    ("thickness", 1e-30, "the micromodulus 9E/(pi h delta^3) of material.E, material.thickness and "
                         "discretisation.horizon must lie in the range of float32 (magnitude 1.2e-38 to 3.4e+38 N/m^6)"),
    ("thickness", 1e-15, "the squared nodal volume (dx^2 h)^2 of material.thickness and discretisation.dx must lie"),
    ("E", 1e-37, "the bond stiffness c0 (dx^2 h)^2 of material.E, material.thickness, discretisation.dx and horizon "
                 "must lie in the range of float32"),
])
def test_material_whose_model_overflows_the_run_dtype_is_refused(field, value, words):
    """Each constant fits float32, the model's products of them and of dx, horizon do not."""
    from jaxpd.problem import layout

    with pytest.raises(ValueError) as err:
        layout(jaxpd.Problem.from_dict(_plate({"preset": "duran50", field: value})))
    assert words in str(err.value)
    layout(jaxpd.Problem.from_dict(_plate({"preset": "duran50", field: value}, "float64")))
