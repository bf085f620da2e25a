"""Consistency of adaptive switches without fracture (jaxpd.adaptive.verify), as JSON.

    python scripts/check_adaptive_switch.py [--widths 6e-3 12e-3 24e-3 48e-3] [--dtype float64]

A plane P pulse crosses a PD disc that grows and shrinks every few steps. For each pulse
half-width (m), prints the energy jump of every switch (relative to the energy before it), the
largest, and the reflected amplitude (relative to the pulse's). The plate is 10 widths long
(at least 80 mm) and 40 mm high, the disc 10 mm in radius.
"""

import argparse
import json

import jax

from jaxpd.adaptive.verify import switch_consistency


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--widths", type=float, nargs="+", default=[6e-3, 12e-3, 24e-3, 48e-3],
                        help="pulse half-widths (m)")
    parser.add_argument("--dtype", default="float64")
    args = parser.parse_args()
    if args.dtype == "float64":
        jax.config.update("jax_enable_x64", True)
    out = []
    for width in args.widths:
        check = switch_consistency(width=width, length=max(80e-3, 10 * width), height=40e-3, radius=10e-3,
                                   dtype=args.dtype)
        out.append(dict(width_m=width, **check))
    print(json.dumps(out, default=float))


if __name__ == "__main__":
    main()
