"""The figure of a problem before it runs (``jaxpd check FILE --plot``): the body on its lattice,
the named point sets, the cracks and the model's regions (matplotlib, imported on first use)."""

from __future__ import annotations

import numpy as np

from jaxpd._version import __version__
from jaxpd.io.output import check_output
from jaxpd.model import REGIONS
from jaxpd.problem.layout import layout
from jaxpd.problem.spec import Problem
from jaxpd.run import Simulation

_MM = 1e3
#: Colours of the point sets, in the order the problem names them.
SET_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown", "tab:pink", "tab:olive")


def problem_figure(sim: Simulation, out=None, *, overwrite: bool = False):
    """Draw the problem of ``sim`` (made by :func:`~jaxpd.problem.discretise`): body nodes in grey,
    each point set in its colour, cracks as red lines, the XFE/coupling/PD regions outlined; axes in
    mm, the figure sized for the body's aspect ratio. Saved to ``out`` if given (an existing image
    only with ``overwrite``); returns the Figure."""
    from matplotlib.colors import ListedColormap
    from matplotlib.figure import Figure
    from matplotlib.patches import Patch

    problem = Problem.from_dict(sim.config["problem"])
    lay = layout(problem)
    la = lay.lattice
    aspect = la.height / la.length
    fig = Figure(figsize=(7.0, float(np.clip(1.6 + 5.0 * aspect, 2.5, 9.0))), layout="constrained")
    ax = fig.add_subplot()
    extent = np.array([la.origin[0], la.origin[0] + la.length, la.origin[1], la.origin[1] + la.height]) * _MM
    ax.imshow(lay.body, origin="lower", extent=extent, cmap=ListedColormap(["white", "0.85"]), vmin=0, vmax=1,
              interpolation="nearest")
    handles = [Patch(color="0.85", label=f"body ({int(lay.body.sum()):,} nodes)")]
    x, y = la.coordinates()
    colours = {name: SET_COLOURS[k % len(SET_COLOURS)] for k, name in enumerate(lay.sets)}
    for name, mask in sorted(lay.sets.items(), key=lambda item: -int(item[1].sum())):  # small sets on top
        ax.scatter(x[mask] * _MM, y[mask] * _MM, s=4, color=colours[name], marker="s", lw=0)
    handles += [Patch(color=colours[name], label=f"{name} ({int(mask.sum())})") for name, mask in lay.sets.items()]
    for segments in lay.cracks:
        pts = np.array([segments[0].start] + [s.end for s in segments]) * _MM
        ax.plot(pts[:, 0], pts[:, 1], color="red", lw=2)
    if lay.cracks:
        handles.append(Patch(color="red", label="crack"))
    region = sim.model.region()
    if len(np.unique(region)) > 1:
        pd_like = np.isin(region, (REGIONS["pd"], REGIONS["coupling_pd"])).astype(float)
        ax.contour(x * _MM, y * _MM, pd_like, levels=[0.5], colors="k", linewidths=1.2)
        handles.append(Patch(facecolor="none", edgecolor="k", label="PD region boundary"))
    ax.set(aspect="equal", xlabel="x (mm)", ylabel="y (mm)", xlim=extent[:2], ylim=extent[2:])
    ax.legend(handles=handles, fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0)
    counts = sim.model.counts()
    ax.set_title(f"{sim.name} · {sim.config['model']} · δ = {sim.config['horizon_m'] * _MM:g} mm · "
                 f"Δx = {la.dx * _MM:g} mm · {sim.dtype} · jaxpd {__version__}\n"
                 f"{counts['n_bonds']:,} bonds, {counts['n_pd_nodes']:,} PD / {counts['n_xfe_nodes']:,} XFE nodes, "
                 f"stable Δt = {sim.model.stable_dt() * 1e9:.3g} ns", fontsize=8)
    if out is not None:
        check_output(out, overwrite=overwrite, what="image file")
        fig.savefig(out, dpi=150)
    return fig
