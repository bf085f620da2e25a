"""The ``jaxpd`` command: ``jaxpd run CASE ...``, ``jaxpd run --resume FILE.h5``, ``jaxpd info FILE.h5``.

Exit codes: 0 done; 2 bad input, or an output that would replace an existing file (without
``--overwrite``), an input, or a file another process writes; 3 a run (or a sweep member)
stopped unhealthy; 130 interrupted. Every error is one line on stderr, ``jaxpd: error: ...``;
a value jaxpd adjusted or a caveat of a result is one line ``jaxpd: warning: ...``.
"""

from __future__ import annotations

import argparse
import inspect
import json
import math
import os
import re
import sys
import warnings

from jaxpd.checks import JaxpdWarning, require
from jaxpd.compile_cache import cache_disabled_by_env, enable_compile_cache
from jaxpd.run.runner import MAX_CHECKPOINT_EVERY

EXIT_USAGE = 2
EXIT_UNSTABLE = 3
EXIT_INTERRUPTED = 130


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (exit 2, no usage dump, no traceback), taking values that
    start with a minus sign and a number (``--load -1e12``, ``--values -1,2``, ``--load -inf``)
    as values rather than options."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = re.compile(r"^-(\.?\d|inf|nan)", re.IGNORECASE)

    def error(self, message):
        self.exit(EXIT_USAGE, f"jaxpd: error: {message}\n")


def _number(name):
    def parse(text):
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name} must be a number, got {text!r}") from None
        return value

    return parse


def _positive_int(name):
    def parse(text):
        try:
            value = int(text)
        except ValueError:
            value = 0
        if value < 1:
            raise argparse.ArgumentTypeError(f"{name} must be an integer >= 1, got {text!r}")
        return value

    return parse


#: ``jaxpd sweep`` studies: the two built-in convergence studies and the case options to vary.
SWEEP_STUDIES = ("delta", "m", "load", "G_c", "s_c", "dt", "horizon", "material")


def _checkpoint_every(text):
    try:
        value = int(text)
    except ValueError:
        value = -1
    if not 0 <= value <= MAX_CHECKPOINT_EVERY:
        raise argparse.ArgumentTypeError(
            f"--checkpoint-every must be an integer in [0, {MAX_CHECKPOINT_EVERY}], got {text!r}")
    return value


def _overwrite(parser) -> None:
    parser.add_argument("--overwrite", action="store_true",
                        help="replace an existing output file (refused by default; never an input, nor a file "
                             "another process is writing)")


def _parser() -> argparse.ArgumentParser:
    from jaxpd.cases import CASES, HORIZONS

    p = _Parser(prog="jaxpd", description="XFEM/peridynamics dynamic fracture simulator (SI units).")
    p.add_argument("--no-compile-cache", action="store_true",
                   help="do not keep compiled programs on disk (default: they are kept in $JAXPD_COMPILE_CACHE, "
                   "else ~/.cache/jaxpd/xla, so a second run of the same shapes skips XLA's compile; "
                   "JAXPD_COMPILE_CACHE=off also turns it off)")
    sub = p.add_subparsers(dest="command", required=True, parser_class=_Parser)
    r = sub.add_parser("run", help="run a built-in case or a problem file and write an HDF5 file", epilog=(
        "branching and crack_speed load the top and bottom edges and, as the paper does, keep the bonds within "
        "one horizon of those edges unbreakable (a no-fail zone: the traction acts on the outermost node row, "
        "which would otherwise tear off first); kalthoff_winkler has no no-fail zone. A problem file "
        "(FILE.toml or FILE.json, layout in jaxpd/problem/spec.py) holds all of a run's settings: only --model "
        "and --dtype may override them."))
    r.add_argument("name", metavar="CASE|FILE.toml", nargs="?",
                   help=f"a built-in case ({', '.join(sorted(CASES))}) or a problem file (none with --resume; "
                   "see the note below)")
    r.add_argument("--model", default=None, choices=["pd", "xfem", "coupled", "adaptive"],
                   help="discretisation (default: pd for the glass plates, coupled for kalthoff_winkler; a problem "
                   "file's own); adaptive: PD only around the crack tips, moved as they run (docs/adaptive.md)")
    r.add_argument("--write-problem", metavar="FILE.toml", default=None,
                   help="write the case (with its options) as an editable problem file and stop")
    r.add_argument("--case", type=int, default=1, choices=sorted(HORIZONS),
                   help="paper case: delta = 4/2/1 mm (glass plates; kalthoff_winkler has case 1 only)")
    r.add_argument("--dx", type=_number("--dx"), help="lattice spacing (m), default horizon/4")
    r.add_argument("--horizon", type=_number("--horizon"), help="PD horizon delta (m)")
    r.add_argument("--load", type=_number("--load"),
                   help="edge traction (Pa); impact velocity (m/s) for kalthoff_winkler")
    r.add_argument("--t-end", type=_number("--t-end"), help="simulated time (s)")
    r.add_argument("--dt", type=_number("--dt"), help="time step (s)")
    r.add_argument("--dump-interval", type=_number("--dump-interval"), help="time between dumps (s)")
    r.add_argument("--partial-volume", choices=["full", "linear", "exact"], default="full")
    r.add_argument("--dtype", choices=["float32", "float64"], default=None, help="default float32 (a problem "
                   "file's own)")
    r.add_argument("--scheme", choices=["explicit", "implicit"], default="explicit",
                   help="central difference (default) or the paper's implicit Newmark with BiCGSTAB")
    r.add_argument("--allow-unstable", action="store_true", help="accept dt above the stable step")
    r.add_argument("--save-fields", action="store_true",
                   help="also dump the nodal displacement and velocity and the bonds' intact flags")
    r.add_argument("--out", default=None, help="output HDF5 file (default jaxpd_CASE.h5)")
    r.add_argument("--checkpoint-every", type=_checkpoint_every, default=1, metavar="K",
                   help="save the integrator state for --resume every K dumps (default 1; 0: never)")
    r.add_argument("--resume", metavar="FILE.h5", default=None,
                   help="finish the interrupted run in FILE.h5 from its last checkpoint (no CASE or case options)")
    _overwrite(r)
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    r.add_argument("--json", action="store_true", help="print the summary as JSON")
    _process_options(r, "split the plate in column slabs over this many devices, of all processes (default: 1, or "
                     "one per process); on a CPU, each process splits its cores into its share of them")
    k = sub.add_parser("check", help="check a problem file and print what it builds, without running it")
    k.add_argument("file", metavar="FILE.toml")
    k.add_argument("--model", default=None, choices=["pd", "xfem", "coupled", "adaptive"],
                   help="override the file's model")
    k.add_argument("--plot", metavar="FIG.png", default=None,
                   help="also draw the body, point sets, cracks and regions")
    _overwrite(k)
    k.add_argument("--json", action="store_true", help="print the counts as JSON")
    i = sub.add_parser("info", help="summarise a jaxpd HDF5 file (a run, or a sweep's table)")
    i.add_argument("file", metavar="FILE.h5")
    i.add_argument("--json", action="store_true", help="print the summary as JSON")
    c = sub.add_parser("calibrate", help="fit s_c or G_c of a case to a measured crack speed")
    c.add_argument("name", metavar="CASE", choices=sorted(CASES), help=f"one of {', '.join(sorted(CASES))}")
    c.add_argument("--case", type=int, default=1, choices=sorted(HORIZONS))
    c.add_argument("--parameter", choices=["s_c", "G_c"], default="G_c")
    c.add_argument("--start", type=_number("--start"), help="initial value (default: the case's own)")
    target = c.add_mutually_exclusive_group(required=True)
    target.add_argument("--mean-speed", type=_number("--mean-speed"),
                        help="target mean crack speed (m/s) over --window")
    target.add_argument("--history", metavar="FILE.csv",
                        help="target speed history: CSV columns time_s,speed_m_s at the case's dump times")
    c.add_argument("--window", type=_number("--window"), nargs=2, default=[10e-6, 30e-6],
                   metavar=("T0", "T1"), help="time window (s) of --mean-speed (default 10e-6 30e-6)")
    c.add_argument("--steps", type=int, default=40, help="optimiser steps at most (default 40)")
    c.add_argument("--learning-rate", type=_number("--learning-rate"), default=0.05)
    c.add_argument("--t-end", type=_number("--t-end"), help="simulated time (s)")
    c.add_argument("--json", action="store_true", help="print the result as JSON")
    f = sub.add_parser("plot", help="draw damage map, crack path and crack speed of a jaxpd HDF5 file")
    f.add_argument("file", metavar="FILE.h5")
    f.add_argument("--kind", choices=["summary", "damage", "path", "speed"], default="summary")
    f.add_argument("--dump", type=int, default=None, help="dump index for --kind damage (default last)")
    f.add_argument("--out", default=None, help="image file (default FILE.png)")
    _overwrite(f)
    w = sub.add_parser("sweep", help="run a study (many runs as one vmapped program) into one HDF5 file")
    w.add_argument("study", choices=list(SWEEP_STUDIES),
                   help="delta: paper cases 1-3 (m = 4); m: delta = m*dx at fixed --dx; or a case option to vary "
                        "(material: preset names)")
    w.add_argument("name", metavar="CASE", choices=sorted(CASES), help=f"one of {', '.join(sorted(CASES))}")
    w.add_argument("--values", default=None,
                   help="comma-separated values: paper cases (delta, default 1,2,3), m (default 2,3,4,5), "
                        "or values of the varied option (required)")
    w.add_argument("--dx", type=_number("--dx"), default=None, help="lattice spacing of the m study (m, default 0.5e-3)")
    w.add_argument("--model", default=None, choices=["pd", "coupled", "adaptive"],
                   help="the members' model (default the case's own); adaptive members run one at a time")
    w.add_argument("--dtype", choices=["float32", "float64"], default="float32")
    w.add_argument("--load", type=_number("--load"), help="fixed edge traction (Pa) or impact velocity (m/s)")
    w.add_argument("--t-end", type=_number("--t-end"), help="simulated time (s)")
    w.add_argument("--dt", type=_number("--dt"), help="time step (s)")
    w.add_argument("--allow-unstable", action="store_true", help="accept dt above the members' stable steps")
    w.add_argument("--batch-size", type=_positive_int("--batch-size"), default=None,
                   help="members vmapped together (bounds memory; default: a whole bucket)")
    w.add_argument("--max-waste", type=_number("--max-waste"), default=0.25,
                   help="padding allowed per bucket, as a fraction of its members' work (default 0.25)")
    w.add_argument("--cpu-devices", type=_positive_int("--cpu-devices"), default=os.cpu_count() or 1,
                   help="split the CPU into this many XLA devices, so members run in parallel on its cores "
                        "(default: the number of cores; no effect on accelerators)")
    w.add_argument("--out", default=None, help="output HDF5 file (default jaxpd_sweep_STUDY_CASE.h5)")
    _overwrite(w)
    w.add_argument("--quiet", action="store_true", help="no progress bar")
    w.add_argument("--json", action="store_true", help="print the table as JSON")
    _process_options(w)
    x = sub.add_parser("xdmf", help="write the ParaView XDMF sidecar of a jaxpd HDF5 file")
    x.add_argument("file", metavar="FILE.h5")
    x.add_argument("--out", default=None, help="XDMF file (default FILE.xdmf; its views go to FILE.xdmf.h5)")
    _overwrite(x)
    return p


def _process_options(parser, extra: str = "") -> None:
    """The options of a run split over processes (docs/scaling.md)."""
    g = parser.add_argument_group("devices and processes (docs/scaling.md)")
    if extra:
        g.add_argument("--devices", type=_positive_int("--devices"), default=None, help=extra)
    g.add_argument("--coordinator", metavar="HOST:PORT", default=None,
                   help="address of process 0 of a run split over processes (default $JAXPD_COORDINATOR; "
                   "without it and the two below, JAX reads SLURM's or Open MPI's variables when --num-processes "
                   "is set)")
    g.add_argument("--num-processes", type=_positive_int("--num-processes"), default=None,
                   help="processes of the run (default $JAXPD_NUM_PROCESSES)")
    g.add_argument("--process-id", type=int, default=None, help="this process, 0-based (default $JAXPD_PROCESS_ID)")


def _several_processes(args) -> tuple[bool, int]:
    """``(several, count)``: whether the command runs as cooperating processes, and how many."""
    from jaxpd.run.devices import PROCESS_ENV, process_options

    given = process_options(**{key: getattr(args, key) for key in PROCESS_ENV})  # the environment's included
    return any(v is not None for v in given.values()), given["num_processes"] or 1


def _start_devices(args, devices_per_process: int | None = None) -> int:
    """Before JAX starts: split the CPU into this process's devices (its share of ``--devices``,
    or ``devices_per_process``) and join the other processes, if the command has several.
    Returns the devices of all processes the run is split over."""
    from jaxpd.run.devices import PROCESS_ENV, start_processes

    several, n_processes = _several_processes(args)
    if devices_per_process is None:
        devices = args.devices or (n_processes if several else 1)
        require(devices % n_processes == 0, f"--devices must be a multiple of the {n_processes} processes, got {devices}")
        devices_per_process = devices // n_processes
    _split_cpu(devices_per_process)
    if several:
        start_processes(**{key: getattr(args, key) for key in PROCESS_ENV})
    return devices_per_process * n_processes


def _finite_or_null(value):
    """``value`` with every NaN or infinite float inside it replaced by None (JSON null)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite_or_null(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite_or_null(v) for v in value]
    return value


def _json(value) -> str:
    """``value`` as strict JSON: a number that is not finite is written null."""
    return json.dumps(_finite_or_null(value), allow_nan=False)


def _print_summary(summary: dict, as_json: bool) -> None:
    """The summary as JSON, or as aligned rows (its crack details, warnings and an adaptive run's
    switch log left out: the log is in the file and in the JSON)."""
    if as_json:
        print(_json({k: v for k, v in summary.items() if k != "cracks"} | {"cracks": summary.get("cracks", [])}))
        return
    rows = {key: value for key, value in summary.items() if key not in ("cracks", "warnings")}
    if "adaptive" in rows:
        adaptive = rows["adaptive"]
        room = (f"room for {adaptive['pd_capacity']} PD nodes" if "pd_capacity" in adaptive  # older files: windows
                else f"{adaptive.get('windows')} windows of {adaptive.get('window_nodes')} nodes")
        rows["adaptive"] = (f"{len(adaptive['switches'])} switches, mean PD fraction {adaptive['mean_pd_fraction']:.3f}, "
                            f"{room}, {adaptive['stepping_programs']} compiled stepping programs")
    width = max(map(len, rows), default=0)
    for key, value in rows.items():
        print(f"{key:>{width}}: {value}")


def _given(args, *base: str) -> list[str]:
    """The ``jaxpd run`` options (dest names) that ``args`` sets away from their defaults, next to
    the command line ``run *base``."""
    plain = vars(_parser().parse_args(["run", *base]))
    return [key for key, value in vars(args).items() if value != plain[key]]


def _flag(key: str) -> str:
    return "CASE" if key == "name" else "--" + key.replace("_", "-")


def _resume_conflicts(args) -> list[str]:
    """The options of ``jaxpd run`` given besides ``--resume`` that it cannot honour."""
    return [_flag(k) for k in _given(args, "--resume", args.resume) if k not in ("quiet", "json") + ANY_RUN]


#: The ``jaxpd run`` options of where a run runs (they go with any case, file or --resume).
DEVICE_OPTIONS = ("devices", "coordinator", "num_processes", "process_id")
#: What goes with any run: where it runs, and the command's own ``--no-compile-cache``.
ANY_RUN = DEVICE_OPTIONS + ("no_compile_cache",)
#: The ``jaxpd run`` options that are options of a built-in case function.
CASE_OPTIONS = ("case", "dtype", "partial_volume", "allow_unstable", "scheme", "model", "dx", "horizon", "load",
                "t_end", "dt", "dump_interval")


def _is_problem_file(name: str) -> bool:
    return name.endswith((".toml", ".json"))


def _file_conflicts(args) -> list[str]:
    """The case options given with a problem file (which holds them itself)."""
    keep = ("quiet", "json", "out", "overwrite", "save_fields", "checkpoint_every", "model", "dtype") + ANY_RUN
    return [_flag(k) for k in _given(args, args.name) if k not in keep]


def _case_simulation(args):
    """The simulation of the built-in case ``args.name`` with the command's options (64-bit JAX
    switched on for ``--dtype float64``)."""
    import jax

    from jaxpd.cases import CASES, get_case
    from jaxpd.checks import require_choice

    require_choice("CASE", args.name, tuple(sorted(CASES)))
    accepted = inspect.signature(CASES[args.name]).parameters
    options = {}
    for key in _given(args, args.name):
        if key in CASE_OPTIONS:
            require(key in accepted, f"case {args.name} has no option {_flag(key)}")
            options[key] = getattr(args, key)
    if args.dtype == "float64":
        jax.config.update("jax_enable_x64", True)
    return get_case(args.name, **options)


def _problem_simulation(args, path: str):
    """The simulation of the problem file ``path``, with ``--model`` / ``--dtype`` overriding the file's."""
    import jax

    from jaxpd.problem import discretise, read_problem

    problem = read_problem(path)
    if (args.dtype or problem.spec["model"]["dtype"]) == "float64":
        jax.config.update("jax_enable_x64", True)
    try:
        return discretise(problem, model=args.model, dtype=args.dtype)
    except ValueError as err:  # laid out on its lattice, the file's problem does not hold
        raise ValueError(f"problem file {path}: {err}") from None


def _run(args) -> int:
    devices = _start_devices(args)
    import jax

    from jaxpd.io.output import check_output
    from jaxpd.problem import resume, simulation_of
    from jaxpd.run import run
    from jaxpd.run.devices import shard

    first = jax.process_index() == 0

    if args.resume is not None:
        from jaxpd.io.hdf5 import ended_status, read_config, require_idle

        conflicts = _resume_conflicts(args)
        if conflicts:
            raise ValueError(f"--resume takes the case from the file: drop {', '.join(conflicts)}")
        out = args.resume
        require_idle(out)
        finished = ended_status(out)
        require(finished is None, f"{out} holds a finished run (status {finished}): there is nothing to resume "
                "(jaxpd info shows its summary)")
        if read_config(out)[1].get("dtype") == "float64":
            jax.config.update("jax_enable_x64", True)
        return _finish(lambda: resume(out, shard(simulation_of(out), devices),
                                      progress=None if not args.quiet and first else False), out, args.json)
    if args.name is None:
        raise ValueError("give a CASE or a problem file to run, or --resume FILE.h5")
    from pathlib import Path

    problem_file = _is_problem_file(args.name)
    if problem_file:
        conflicts = _file_conflicts(args)
        if conflicts:
            raise ValueError(f"a problem file holds the run's settings: drop {', '.join(conflicts)} (edit the file)")
    stem = Path(args.name).stem if problem_file else args.name
    if args.write_problem is not None:
        from jaxpd.problem import Problem, write_problem

        require(not problem_file, "--write-problem writes a built-in case; a problem file is one already")
        unused = [_flag(k) for k in _given(args, args.name) if k not in CASE_OPTIONS + ("write_problem", "overwrite", "quiet")]
        require(not unused, f"--write-problem writes the case and stops: drop {', '.join(unused)}")
        sim = _case_simulation(args)
        print(write_problem(Problem.from_dict(sim.config["problem"]), args.write_problem, overwrite=args.overwrite))
        return 0
    out = args.out or f"jaxpd_{stem}.h5"
    if first:  # the file is process 0's
        out = check_output(out, overwrite=args.overwrite, inputs=[args.name] if problem_file else [])
    sim = _problem_simulation(args, args.name) if problem_file else _case_simulation(args)
    sim = shard(sim, devices)
    # the command prints the summary only: no fields kept in memory (a BondTable alone is ~50 bytes per bond)
    return _finish(lambda: run(sim, out, save_fields=args.save_fields, keep_fields=False,
                               progress=None if not args.quiet and first else False,
                               checkpoint_every=args.checkpoint_every,
                               overwrite=args.overwrite),
                   str(out), args.json)


def _check(args) -> int:
    from jaxpd.io.output import check_output
    from jaxpd.model import REGIONS

    if args.plot is not None:
        check_output(args.plot, overwrite=args.overwrite, inputs=[args.file], what="image file")
    sim = _problem_simulation(argparse.Namespace(model=args.model, dtype=None), args.file)
    counts = dict(problem=sim.name, model=sim.config["model"], nodes=int(sim.lattice.n_nodes),
                  body_nodes=int(sim.config.get("n_body_nodes", sim.lattice.n_nodes)), **sim.model.counts(),
                  **{f"nodes_{name}": int((sim.model.region() == rid).sum()) for name, rid in REGIONS.items()},
                  lattice=f"{sim.lattice.nx} x {sim.lattice.ny}, dx = {sim.lattice.dx:g} m",
                  stable_dt_s=sim.model.stable_dt(), dt_s=sim.dt, n_steps=sim.n_steps, dump_every=sim.dump_every)
    if args.plot is not None:
        from jaxpd.plot_problem import problem_figure

        problem_figure(sim, out=args.plot, overwrite=args.overwrite)
        counts["figure"] = args.plot
    _print_summary(counts, args.json)
    return 0


def _finish(execute, out: str, as_json: bool) -> int:
    """Run ``execute()`` (-> Result) and print its summary; exit 3 on an unstable or unsolved run,
    130 on Ctrl-C (the file keeps its dumps and checkpoints)."""
    from jaxpd.run import RunError

    try:
        result = execute()
    except RunError as err:
        print(f"jaxpd: {err}; dumps before it are in {out}", file=sys.stderr)
        return EXIT_UNSTABLE
    except KeyboardInterrupt:
        print(f"jaxpd: interrupted; dumps so far are in {out} (finish it with jaxpd run --resume {out})",
              file=sys.stderr)
        return EXIT_INTERRUPTED
    import jax

    if jax.process_index() == 0:  # one summary for a run split over processes
        _print_summary(dict(result.summary, out=out), as_json)
    return 0


def _sweep_info(path: str, as_json: bool) -> int:
    from jaxpd.io.sweep_file import read_sweep
    from jaxpd.sweeps import format_table

    data = read_sweep(path)
    members = [dict(label=label, status=status, n_dumps=len(run.times))
               for label, status, run in zip(data.labels, data.status, data.runs)]
    if as_json:
        print(_json(dict(file=path, version=data.version, study=data.study, members=members, table=data.table)))
    elif data.table:
        print(format_table(data.table))
    else:
        for m in members:
            print(f"{m['label']}: {m['status']}, {m['n_dumps']} dumps")
    return 0


def _stored(data) -> str:
    """What a run file holds per dump: ``name (dtype, shape)``; damage is float32 in every run."""
    arrays = {name: getattr(data, name) for name in ("damage", "displacement", "velocity", "bond_intact")}
    return ", ".join(f"{name} ({a.dtype}, {'x'.join(map(str, a.shape[1:]))})" for name, a in arrays.items()
                     if a is not None)


def _info(args) -> int:
    from jaxpd.io.hdf5 import read
    from jaxpd.io.output import being_written
    from jaxpd.io.sweep_file import is_sweep_file
    from jaxpd.run import summarize

    if is_sweep_file(args.file):
        return _sweep_info(args.file, args.json)
    data = read(args.file)
    running = being_written(args.file)
    require(len(data.times) > 0, f"file {args.file} has no dumps yet (its run "
            f"{'is starting' if running else 'stopped before its first dump'})")
    summary = dict(data.summary)
    fresh, _ = summarize(data.times, data.damage, data.lattice, data.cracks)
    summary.update({k: v for k, v in fresh.items() if k not in summary or k in ("n_dumps", "t_last_s")})
    summary.setdefault("status", "running" if running else "incomplete")
    summary.update(file=args.file, case=data.case, version=data.version, stored_per_dump=_stored(data))
    for message in summary.get("warnings", []):
        print(f"jaxpd: warning: {message}", file=sys.stderr)
    _print_summary(summary, args.json)
    return 0


def _read_history(path: str):
    """``calibrate --history``: a CSV file, a header line, then time_s,speed_m_s rows (the first
    speed may be NaN: it has no interval)."""
    import numpy as np

    try:
        table = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    except FileNotFoundError:
        raise ValueError(f"--history file {path} does not exist") from None
    except (OSError, ValueError) as err:
        raise ValueError(f"--history file {path} is not a CSV of time_s,speed_m_s rows ({err})") from None
    require(table.shape[0] >= 2 and table.shape[1] == 2,
            f"--history file {path} must hold at least two rows of two columns time_s,speed_m_s, got "
            f"{table.shape[0]} rows of {table.shape[1]} columns")
    require(bool(np.all(np.isfinite(table[:, 0])) and np.all(np.isfinite(table[1:, 1]))),
            f"--history file {path} must hold finite times and speeds (the first speed may be nan)")
    return table


def _calibrate(args) -> int:
    from jaxpd.grad import MeanSpeed, SpeedHistory, calibrate
    from jaxpd.cases import get_case

    if args.mean_speed is not None:
        target = MeanSpeed(args.mean_speed, *args.window)
    else:
        table = _read_history(args.history)
        target = SpeedHistory(times=table[:, 0], speeds=table[:, 1])
    from jaxpd.cases import CASES

    takes_case = "case" in inspect.signature(CASES[args.name]).parameters
    options = (dict(case=args.case) if takes_case else {}) | ({"t_end": args.t_end} if args.t_end is not None else {})
    sim = get_case(args.name, **options)
    require(len(sim.cracks) > 0, f"case {args.name} tracks no pre-crack: calibrate fits crack speeds, so it needs one")
    start = args.start if args.start is not None else float(sim.model.parameters()[args.parameter])
    result = calibrate(sim, target, parameter=args.parameter, start=start, steps=args.steps,
                       learning_rate=args.learning_rate)
    _print_summary(result.summary(), args.json)
    return 0


def _plot(args) -> int:
    from pathlib import Path

    from jaxpd import plot
    from jaxpd.io.hdf5 import read
    from jaxpd.io.output import check_output

    require(args.dump is None or args.kind == "damage", f"--dump is for --kind damage, not --kind {args.kind}")
    out = str(check_output(args.out or Path(args.file).with_suffix(".png"), overwrite=args.overwrite,
                           inputs=[args.file], what="image file"))
    data = read(args.file)
    if args.kind == "summary":
        plot.summary_figure(data, out=out, overwrite=args.overwrite)
    elif args.kind == "damage":
        plot.damage_map(data, dump=-1 if args.dump is None else args.dump, out=out, overwrite=args.overwrite)
    elif args.kind == "path":
        plot.crack_path(data, out=out, overwrite=args.overwrite)
    else:
        plot.crack_speed(data, out=out, overwrite=args.overwrite)
    print(out)
    return 0


def _xdmf(args) -> int:
    from jaxpd.io.xdmf import write_xdmf

    print(write_xdmf(args.file, args.out, overwrite=args.overwrite))
    return 0


def _sweep_values(text: str | None, study: str) -> list:
    if text is None:
        if study not in ("delta", "m"):
            raise ValueError(f"--values is required for a {study} sweep (comma-separated numbers)")
        return [1, 2, 3] if study == "delta" else [2, 3, 4, 5]
    parse = int if study in ("delta", "m") else str.strip if study == "material" else float
    try:
        return [parse(v) for v in text.split(",") if v.strip()]
    except ValueError:
        kind = "integers" if parse is int else "numbers"
        raise ValueError(f"--values must be comma-separated {kind}, got {text!r}") from None


def _split_cpu(n_devices: int) -> None:
    """Ask XLA for ``n_devices`` host devices (takes effect only before JAX starts its backend;
    an ``XLA_FLAGS`` setting of the user's wins)."""
    flags = os.environ.get("XLA_FLAGS", "")
    if n_devices > 1 and "xla_force_host_platform_device_count" not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={n_devices}".strip()


def _sweep(args) -> int:
    _start_devices(args, args.cpu_devices)
    import jax

    from jaxpd.cases import delta_study, m_study, parameter_study
    from jaxpd.io.output import check_output
    from jaxpd.sweeps import format_table

    if args.dtype == "float64":
        jax.config.update("jax_enable_x64", True)
    out = args.out or f"jaxpd_sweep_{args.study}_{args.name}.h5"
    if jax.process_index() == 0:  # the file is process 0's
        out = check_output(out, overwrite=args.overwrite)
    values = _sweep_values(args.values, args.study)
    require(args.dx is None or args.study == "m", f"--dx sets the lattice of the m study, not of a {args.study} sweep")
    options = dict(dtype=args.dtype) | ({"allow_unstable": True} if args.allow_unstable else {})
    for key in ("model", "load", "t_end", "dt"):
        if getattr(args, key) is not None:
            options[key] = getattr(args, key)
    if args.study == "delta":
        study = delta_study(args.name, cases=values, **options)
    elif args.study == "m":
        study = m_study(args.name, ms=values, dx=0.5e-3 if args.dx is None else args.dx, **options)
    else:
        study = parameter_study(args.name, args.study, values, **options)
    try:
        result = study.run(out, max_waste=args.max_waste, batch_size=args.batch_size,
                           progress=None if not args.quiet else False, overwrite=args.overwrite)
    except KeyboardInterrupt:
        print(f"jaxpd: interrupted; the members' dumps so far are in {out} (those not finished are marked "
              "interrupted)", file=sys.stderr)
        return EXIT_INTERRUPTED
    failed = [m for m in result.members if m.status != "ok"]
    if jax.process_index() != 0:  # one table, from process 0
        return EXIT_UNSTABLE if failed else 0
    table = result.table()
    if args.json:
        print(_json(dict(out=str(out), wall_s=result.wall_s, members=table)))
    else:
        print(format_table(table))
        print(f"wrote {out} ({len(table)} members, {len(result.buckets)} buckets, {len(jax.devices())} devices, "
              f"{result.wall_s:.1f} s)")
    for m in failed:
        print(f"jaxpd: {m.label}: {_failure(m)}; its dumps before it are in {out}", file=sys.stderr)
    return EXIT_UNSTABLE if failed else 0


def _failure(member) -> str:
    """Why a failed sweep member stopped: the message of the RunError its lone run raises."""
    from jaxpd.run import RunError
    from jaxpd.run.runner import raise_for

    try:
        raise_for(member.state.result, member.failed_step, member.simulation)
    except RunError as err:
        return str(err)
    return member.result


COMMANDS = {"run": _run, "check": _check, "info": _info, "calibrate": _calibrate, "plot": _plot, "xdmf": _xdmf, "sweep": _sweep}


def _one_line_warnings(show):
    """A ``warnings.showwarning`` that prints a :class:`~jaxpd.checks.JaxpdWarning` as one line
    ``jaxpd: warning: ...`` and hands other warnings to ``show``."""

    def show_warning(message, category, filename, lineno, file=None, line=None):
        if issubclass(category, JaxpdWarning):
            print(f"jaxpd: warning: {message}", file=sys.stderr)
        else:
            show(message, category, filename, lineno, file, line)

    return show_warning


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    with warnings.catch_warnings():
        warnings.simplefilter("always", JaxpdWarning)
        warnings.showwarning = _one_line_warnings(warnings.showwarning)
        try:
            if not (args.no_compile_cache or cache_disabled_by_env()):
                try:
                    enable_compile_cache()
                except OSError as err:  # an unwritable cache directory must not stop a run
                    warnings.warn(f"no compilation cache ({err}); set JAXPD_COMPILE_CACHE to a writable directory",
                                  JaxpdWarning)
            require(getattr(args, "out", None) != "", "--out must be a file name, got ''")
            return COMMANDS[args.command](args)
        except (ValueError, OSError) as err:
            print(f"jaxpd: error: {err}", file=sys.stderr)
        except MemoryError as err:
            print(f"jaxpd: error: not enough memory ({err or 'MemoryError'}): use a larger --dx", file=sys.stderr)
    return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
