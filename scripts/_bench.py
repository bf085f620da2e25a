"""Shared by the benchmark scripts: run a worker snippet in a fresh Python process."""

from __future__ import annotations

import json
import subprocess
import sys


def measure(worker: str, *args) -> dict:
    """Run ``worker`` (Python source) with ``args`` in a fresh process; its last stdout line is JSON."""
    out = subprocess.run([sys.executable, "-c", worker, *map(str, args)], check=True, capture_output=True,
                         text=True).stdout
    return json.loads(out.strip().splitlines()[-1])
