"""Draw the figure of docs/scaling.md from a ``bench_scaling.py`` JSON file.

    python scripts/plot_scaling.py scaling.json docs/scaling.png [--overwrite]

Left: time per step and peak memory against nodes (one device); right: time per step of paper
case 3 on one device and on several, pure PD and coupled.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("table")
    ap.add_argument("figure")
    ap.add_argument("--overwrite", action="store_true")
    args = ap.parse_args()
    if Path(args.figure).exists() and not args.overwrite:
        sys.exit(f"plot_scaling.py: {args.figure} exists; pass --overwrite to replace it")
    data = json.loads(Path(args.table).read_text())
    rows = data["nodes"]
    nodes = [r["n_nodes"] for r in rows]
    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 4))
    left.loglog(nodes, [r["ms_per_step"] for r in rows], "o-", label="ms per step")
    left.loglog(nodes, [r["peak_rss_mb"] for r in rows], "s-", label="peak RSS (MB)")
    left.loglog(nodes, [r["estimate_mb"] for r in rows], "s:", color="grey", label="memory estimate (MB)")
    left.set_xlabel("nodes (pure PD, float32, δ = 4Δx)")
    left.set_title("one device")
    left.grid(True, which="both", alpha=0.3)
    left.legend()
    devices = data["devices"]
    n = devices[0]["devices"]
    x = range(len(devices))
    right.bar([i - 0.2 for i in x], [d["ms_per_step_1"] for d in devices], 0.4, label="1 device")
    right.bar([i + 0.2 for i in x], [d["ms_per_step_n"] for d in devices], 0.4, label=f"{n} devices")
    right.set_xticks(list(x), [f"{d['model']}\n×{d['speedup']:.2f}" for d in devices])
    right.set_ylabel("ms per step")
    right.set_title("paper case 3, float32 (64,000 nodes)")
    right.legend()
    fig.suptitle(f"jaxpd scaling, {data['cpu']}-core CPU")
    fig.tight_layout()
    fig.savefig(args.figure, dpi=120)
    print(args.figure)


if __name__ == "__main__":
    main()
