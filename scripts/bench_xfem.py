"""Benchmark: XFE internal force (standard stencil + enriched blocks) against the PD bond force.

A 251 × 141 node plate (35,000 Q4 elements) cut across its whole length (250 Heaviside elements);
the PD force is :class:`jaxpd.pd.PDForce` on the same lattice at δ = 4Δx. Each timing is the median
of 5 runs of 20 jitted calls. The last line printed is one JSON object.

    python scripts/bench_xfem.py
"""

from __future__ import annotations

import json
import statistics
import time

import jax

jax.config.update("jax_enable_x64", True)  # float64 is measured too; float32 arrays stay float32

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from jaxpd import xfem  # noqa: E402
from jaxpd.geometry import Lattice, Segment  # noqa: E402
from jaxpd.materials import critical_stretch, duran50, micromodulus  # noqa: E402
from jaxpd.pd import HardBreaking, PDForce, build_family  # noqa: E402

NX, NY, DX = 251, 141, 1e-3
RUNS, CALLS = 5, 20


def seconds_per_call(fn, *args) -> float:
    jax.block_until_ready(fn(*args))  # compile
    times = []
    for _ in range(RUNS):
        start = time.perf_counter()
        for _ in range(CALLS):
            out = fn(*args)
        jax.block_until_ready(out)
        times.append((time.perf_counter() - start) / CALLS)
    return statistics.median(times)


def main() -> None:
    mat = duran50()
    lat = Lattice(nx=NX, ny=NY, dx=DX, thickness=float(mat.thickness))
    y_crack = NY * DX / 2 + DX / 2  # midway between two node rows
    layout = xfem.classify(lat, np.ones((NY - 1, NX - 1), bool), [Segment((0.0, y_crack), (NX * DX, y_crack))])
    rng = np.random.default_rng(0)
    horizon = 4 * DX
    report = {
        "n_nodes": lat.n_nodes,
        "n_elements": (NX - 1) * (NY - 1),
        "n_enriched_elements": int(len(layout.elements)),
        "n_enriched_rows": layout.n_rows,
        "pd_force": "jaxpd.pd.PDForce, delta = 4 dx, full volumes",
        "device": jax.devices()[0].device_kind,
    }
    for dtype in (jnp.float32, jnp.float64):
        enr = xfem.build_enrichment(layout, mat, dtype=dtype)
        k_e = xfem.q4_stiffness(mat.E, mat.nu, DX, mat.thickness).astype(dtype)
        u = jnp.asarray(rng.normal(size=(2, NY, NX)) * 1e-6, dtype)
        a = jnp.asarray(rng.normal(size=(enr.capacity, 2)) * 1e-6, dtype)

        xfe_force = jax.jit(lambda u, a, enr=enr, k_e=k_e: xfem.stiffness_action(u, a, k_e, enr))
        enriched_only = jax.jit(lambda u, a, enr=enr: xfem.enriched_force(u, a, enr))
        family, alive = build_family(lat, horizon, micromodulus(mat, horizon), dtype=dtype)
        s_c = jnp.asarray(critical_stretch(mat, horizon), dtype)
        pd = PDForce(bonds=family, s_c=s_c, horizon=jnp.asarray(horizon, dtype), rows=jnp.ones(lat.shape, dtype))
        history = HardBreaking().initial(alive, dtype)
        pd_force = jax.jit(lambda u, h: pd(u, h)[0])

        t_xfe = seconds_per_call(xfe_force, u, a)
        t_enr = seconds_per_call(enriched_only, u, a)
        t_pd = seconds_per_call(pd_force, u, history)
        name = jnp.dtype(dtype).name
        report[name] = {
            "xfe_element_evals_per_s": report["n_elements"] / t_xfe,
            "xfe_ms_per_call": 1e3 * t_xfe,
            "enriched_ms_per_call": 1e3 * t_enr,
            "pd_ms_per_call": 1e3 * t_pd,
            "xfe_ns_per_node": 1e9 * t_xfe / lat.n_nodes,
            "pd_ns_per_node": 1e9 * t_pd / lat.n_nodes,
            "xfe_over_pd_per_node": t_xfe / t_pd,
        }
        print(f"{name}: XFE {1e3 * t_xfe:.3f} ms ({report['n_elements'] / t_xfe:.3g} elements/s, enriched part "
              f"{1e3 * t_enr:.3f} ms), PD {1e3 * t_pd:.3f} ms, XFE/PD per node {t_xfe / t_pd:.3f}")
    report["target_xfe_over_pd_per_node"] = 0.2
    print(json.dumps(report))


if __name__ == "__main__":
    main()
