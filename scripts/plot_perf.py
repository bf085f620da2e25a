"""Draw the performance figure of the README from a ``bench_all.py`` JSON file: PD throughput
vs δ/Δx, and vs node count.

    python scripts/plot_perf.py perf.json docs/performance.png
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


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
    left.plot([r["horizon_ratio"] for r in ratio], [r["bond_updates_per_s"] / 1e9 for r in ratio], "o-")
    left.set(xlabel="δ/Δx", ylabel="directed bond updates / s (×10⁹)", ylim=(0, None),
             title=f"pure PD, {ratio[0]['n_nodes']:,} nodes, {ratio[0]['dtype']}")
    nodes = table["pd_nodes"]
    right.semilogx([r["n_nodes"] for r in nodes], [r["bond_updates_per_s"] / 1e9 for r in nodes], "o-")
    right.set(xlabel="nodes", ylabel="directed bond updates / s (×10⁹)", ylim=(0, None),
              title=f"pure PD, δ/Δx = {nodes[0]['horizon_ratio']:g}, {nodes[0]['dtype']}")
    fig.suptitle(f"jaxpd on {table['cpus']} CPU cores (scripts/bench_all.py, medians of {table['repeats']})",
                 fontsize=10)
    fig.savefig(args.figure, dpi=110)


if __name__ == "__main__":
    main()
