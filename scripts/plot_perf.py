"""Draw the performance figure of the README from a ``bench_all.py`` JSON file (PD throughput vs
δ/Δx, and vs node count) and print the README's performance tables (Markdown) from it.

    python scripts/plot_perf.py perf.json docs/performance.png
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def tables(t: dict) -> str:
    """The README's performance tables, in Markdown, from a ``bench_all.py`` table ``t``."""
    g = lambda v: f"{v / 1e9:.2f} × 10⁹"  # noqa: E731
    base = {r["horizon_ratio"]: r for r in t.get("pd_ratio_baseline", [])}
    lines = ["| δ/Δx | offsets | directed bond updates/s | compile (s) | before: updates/s | before: compile (s) |",
             "|---|---|---|---|---|---|"]
    for r in t["pd_ratio"]:
        b = base.get(r["horizon_ratio"])
        before = f"{g(b['bond_updates_per_s'])} | {b['compile_s']:.1f}" if b else "— | —"
        lines.append(f"| {r['horizon_ratio']:g} | {r['n_offsets']} | {g(r['bond_updates_per_s'])} | {r['compile_s']:.1f} "
                     f"| {before} |")
    lines += ["", "| case 3, dtype | directed bond updates/s | steps (s) | compile (s) | build (s) | whole (s) | peak RSS |",
              "|---|---|---|---|---|---|---|"]
    lines += [f"| {r['dtype']} | {g(r['bond_updates_per_s'])} | {r['run_s']:.2f} | {r['compile_s']:.2f} | "
              f"{r['build_s']:.2f} | {r['wall_s']:.2f} | {r['peak_rss_mb']:.0f} MB |" for r in t["pd_case3"]]
    lines += ["", "| nodes | ms/step | directed bond updates/s | peak RSS |", "|---|---|---|---|"]
    lines += [f"| {r['n_nodes']:,} | {1e3 * r['run_s'] / r['n_steps']:.1f} | {g(r['bond_updates_per_s'])} | "
              f"{r['peak_rss_mb']:.0f} MB |" for r in t["pd_nodes"]]
    c = t["coupled"]
    lines += ["", "| case 3 float32, 600 steps | pure PD | coupled | coupled gain |", "|---|---|---|---|",
              f"| steps (s) | {c['pd_run_s']:.2f} | {c['coupled_run_s']:.2f} | {c['run_speedup']:.2f}× |",
              f"| compile (s) | {c['pd_compile_s']:.2f} | {c['coupled_compile_s']:.2f} | |",
              f"| build (s) | {c['pd_build_s']:.2f} | {c['coupled_build_s']:.2f} | |"]
    m = t["command"]
    lines += ["", "| whole command (s) | first run (empty cache) | second run (cache filled) |", "|---|---|---|"]
    for name, label in (("case3_pd", "`run branching --case 3 --model pd`"),
                        ("case3_coupled", "`run branching --case 3 --model coupled`"),
                        ("case1_pd", "`run branching --case 1`")):
        lines.append(f"| {label} | {m[name + '_first_s']:.1f} | {m[name + '_second_s']:.1f} |")
    lines.append(f"| coupled / pure PD, case 3 | {m['case3_coupled_over_pd_first']:.2f} | "
                 f"{m['case3_coupled_over_pd_second']:.2f} |")
    if "sweep" in t:
        w = t["sweep"]
        lines += ["", "| 8 loads, case 2 | wall (s) | vs members alone |", "|---|---|---|",
                  f"| members alone, one after another | {w['loads_alone_wall_s']:.1f} | 1 |",
                  f"| sweep, 1 CPU device (default grouping) | {w['loads_sweep_wall_s']:.1f} | {w['loads_speedup']:.2f}× |",
                  f"| sweep, 2 CPU devices | {w['loads_sweep_2cpu_wall_s']:.1f} | {w['loads_2cpu_speedup']:.2f}× |",
                  f"| all 8 vmapped in one group | {w['loads_sweep_vmap8_wall_s']:.1f} | {w['loads_vmap8_speedup']:.2f}× |"]
    if "symmetry" in t:
        lines += ["", "| coupled branching | final tips x (mm) | tips y (mm) | mirror gap in x |", "|---|---|---|---|"]
        lines += [f"| case {r['case']} {r['dtype']} | {' / '.join(f'{1e3 * v:.3f}' for v in r['tips_x_m'])} | "
                  f"{' / '.join(f'{1e3 * v:.3f}' for v in r['tips_y_m'])} | {1e3 * r['mirror_gap_x_m']:.3f} mm |"
                  for r in t["symmetry"]]
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("table", help="bench_all.py JSON output")
    ap.add_argument("figure", help="PNG to write (must not exist)")
    args = ap.parse_args()
    if Path(args.figure).exists():
        raise SystemExit(f"plot_perf.py: error: {args.figure} exists; choose another name")
    table = json.loads(Path(args.table).read_text())
    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 3.8), constrained_layout=True)
    ratio = table["pd_ratio"]
    left.plot([r["horizon_ratio"] for r in ratio], [r["bond_updates_per_s"] / 1e9 for r in ratio], "o-",
              label="this version")
    if "pd_ratio_baseline" in table:
        base = table["pd_ratio_baseline"]
        left.plot([r["horizon_ratio"] for r in base], [r["bond_updates_per_s"] / 1e9 for r in base], "s--",
                  color="0.5", label="before (one fusion over all offsets)")
        left.legend(loc="upper right", fontsize=8)
    top = 1.45 * max(r["bond_updates_per_s"] / 1e9 for r in ratio + table.get("pd_ratio_baseline", []))
    left.set(xlabel="δ/Δx", ylabel="directed bond updates / s (×10⁹)", ylim=(0, top),
             title=f"pure PD, {ratio[0]['n_nodes']:,} nodes, {ratio[0]['dtype']}, medians of {ratio[0]['repeats']}")
    nodes = table["pd_nodes"]
    right.semilogx([r["n_nodes"] for r in nodes], [r["bond_updates_per_s"] / 1e9 for r in nodes], "o-")
    right.set(xlabel="nodes", ylabel="directed bond updates / s (×10⁹)",
              ylim=(0, 1.2 * max(r["bond_updates_per_s"] / 1e9 for r in nodes)),
              title=f"pure PD, δ/Δx = {nodes[0]['horizon_ratio']:g}, {nodes[0]['dtype']}, medians of {nodes[0]['repeats']}")
    fig.suptitle(f"jaxpd on {table['cpus']} CPU cores (scripts/bench_all.py)", fontsize=10)
    fig.savefig(args.figure, dpi=110)
    print(tables(table))


if __name__ == "__main__":
    main()
