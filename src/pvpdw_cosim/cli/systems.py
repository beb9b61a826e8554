"""`pvpdw system` and `pvpdw cosim`: systems of FMUs as SSP files, and the master that runs them."""
from __future__ import annotations

import argparse
import json

from pvpdw_cosim.cli.args import add_param, count, number, output_dir, parameters, positive, positive_int

SYSTEMS = ("pvpdw", "stabilized", "energy")   # pvpdw_cosim.systems.catalog.SYSTEMS (checked by the tests)
ORDERINGS = ("jacobi", "gauss-seidel", "libcosim")


def cmd_system(args: argparse.Namespace) -> int:
    from pvpdw_cosim.errors import InputError
    from pvpdw_cosim.systems.catalog import make_system
    from pvpdw_cosim.systems.ssp import write_ssp
    if args.name not in SYSTEMS:
        raise InputError(f"unknown system {args.name!r}; systems are: {', '.join(SYSTEMS)}")
    target = output_dir(args.out) / f"{args.name}.ssp"
    if target.exists() and not args.force:   # refused before the gait is solved
        raise InputError(f"{target} exists; give another --out folder, or --force to replace it")
    system, info = make_system(args.name, parameters(args.param), dphi_max=args.dphi_max,
                               step_size=args.step, fmi_version=int(args.fmi_version))
    path = write_ssp(system, args.out, replace=args.force)
    if args.json:
        print(json.dumps({"ssp": str(path), **info}, indent=1))
    else:
        print(path)
        if "controller" in info:
            c = info["controller"]
            mus = ", ".join(f"{m[0]:.6f}" + (f"{m[1]:+.6f}j" if m[1] else "")
                            for m in c["open_loop_multipliers"])
            print(f"held 1-period gait: multipliers {mus}; deadbeat gain K = "
                  + ", ".join(f"{k:.6g}" for k in c["K"]) + f", |dphi| <= {c['dphi_max']:g} rad")
    return 0


ROW = "{step:>4} {t_impact:10.5f} {alpha:12.9f} {T:10.6f} {dX:10.6f} {SR:10.7f} {dphi:11.3e}"
HEADER = f"{'step':>4} {'t [s]':>10} {'alpha':>12} {'T [s]':>10} {'dX [m]':>10} {'SR':>10} {'dphi':>11}"


def _rows(title: str):
    """Print each heel strike as it comes, under a title and header printed with the first."""
    shown = []

    def row(s: dict) -> None:
        if not shown:
            print(title + "\n" + HEADER)
            shown.append(True)
        print(ROW.format(**{**s, "dphi": s.get("dphi", 0.0)}), flush=True)
    return row


def cmd_cosim(args: argparse.Namespace) -> int:
    import sys

    from pvpdw_cosim.cli import exit_status
    from pvpdw_cosim.errors import InputError
    from pvpdw_cosim.params import robot
    from pvpdw_cosim.systems.libcosim_run import run_libcosim
    from pvpdw_cosim.systems.master import check_run, run_ssp
    check_run(args.step, args.steps, args.stop, args.perturb)   # before the archive is read
    if args.ordering == "libcosim" and args.early_return:
        raise InputError("libcosim (--ordering libcosim) runs without early return; the package's "
                         "master (jacobi, gauss-seidel) uses it")
    on_step = None if args.json else _rows(f"{args.file}: {args.ordering}, communication step {args.step:g} s")
    if args.ordering == "libcosim":
        run = run_libcosim(args.file, args.step, steps=args.steps, stop=args.stop, perturb=args.perturb,
                           on_step=on_step)
    else:
        run = run_ssp(args.file, args.step, steps=args.steps, stop=args.stop, ordering=args.ordering,
                      perturb=args.perturb, on_step=on_step, early_return=args.early_return)
        if run.notice:
            print(f"pvpdw: notice: {run.notice}", file=sys.stderr)
    status = 1 if (run.fell or run.reason) else 0
    if args.json:
        from pvpdw_cosim.cycle import cycle_values
        p = robot({k: v for k, v in run.params.items() if k in _model_params()})
        out = run.to_dict() | {"file": str(args.file),
                               "cycle_last_2": (cycle_values(run.steps[-2:], p)
                                                if len(run.steps) >= 2 else None)}
        print(json.dumps(out, indent=1))
        return exit_status(True) if run.interrupted else status
    print(f"{len(run.steps)} heel strikes, t = {run.end_time:.6g} s (step {run.step_size:g} s)"
          + (", interrupted" if run.interrupted else ""))
    if run.interrupted:
        return exit_status(True)
    if run.reason:
        print(f"{'FELL' if run.fell else 'ENDED'}: {run.reason}")
    return status


def cmd_system_study(args: argparse.Namespace) -> int:
    import sys

    from tqdm import tqdm

    from pvpdw_cosim.systems.study import run_all
    out = output_dir(args.out)
    if args.part == "early-return":
        from pvpdw_cosim.systems.early_return import RESULT, run_part
        res = run_part(out, points=args.points, progress=not args.no_progress)
        e = res["errors"]
        print(f"early return: heel-strike times within {max(e['on']['t_impact']):.1e} s of the one-FMU "
              f"closed loop at H = {min(res['h']):g} .. {max(res['h']):g} s; without it "
              f"{min(e['off']['t_impact']):.1e} .. {max(e['off']['t_impact']):.1e} s")
        print(res["figure"])
        print(out / RESULT)
        return 0
    res = run_all(out, points=args.points, progress=not args.no_progress,
                  report=lambda line: tqdm.write(line, file=sys.stdout))
    for f in res["figures"]:
        print(f)
    print(out / "systems_study.json")
    return 0


def _model_params() -> set[str]:
    from pvpdw_cosim.params import names
    return set(names())


def add_parsers(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("system", help="write a system of FMUs as an SSP 1.0 archive (.ssp)",
                       description="Write DIR/NAME.ssp: SystemStructure.ssd (components, "
                       "connectors, connections, parameter values) and the FMUs in resources/. "
                       "pvpdw: the biped driven by the PVPDW-law controller FMU. stabilized: the "
                       "biped with its own law and the step-to-step controller FMU holding its "
                       "1-period gait (deadbeat gain computed for the given parameters).")
    p.add_argument("name", metavar="NAME", help=f"the system: {', '.join(SYSTEMS)}")
    add_param(p)
    p.add_argument("--dphi-max", type=positive, default=None,
                   help="stabilized: bound on |dphi| in rad (default: the controller's, 0.01)")
    p.add_argument("--step", type=positive, default=1e-3,
                   help="fixed step written for libcosim (OSP annotation; default 0.001 s, at most 0.1)")
    p.add_argument("--out", required=True, metavar="DIR", help="folder for NAME.ssp")
    p.add_argument("--force", action="store_true", help="replace DIR/NAME.ssp if it exists")
    p.add_argument("--json", action="store_true", help="print the gait and the gains as JSON")
    p.add_argument("--fmi-version", choices=("2", "3"), default="2",
                   help="the biped's FMU: 2 (default) or 3 (returns early at each heel strike, "
                        "for `pvpdw cosim`); the controllers are FMI 2.0")
    p.set_defaults(func=cmd_system)

    p = sub.add_parser("cosim", help="run an .ssp system with the package's fmpy master (or libcosim)",
                       description="Co-simulate an SSP system with a fixed communication step. "
                       "Prints one line per heel strike of the biped as it comes; --json prints "
                       "an object whose `steps` have the keys of `pvpdw gait --json`. A biped FMU "
                       "that returns early from a step (FMI 3.0, `pvpdw system --fmi-version 3`) "
                       "does so at each heel strike, where the controller's outputs are exchanged. "
                       "Ctrl-C keeps the heel strikes so far (status 130).")
    p.add_argument("file", metavar="FILE.ssp")
    p.add_argument("--step", type=number, required=True, metavar="H",
                   help="communication step in s (> 0, at most 0.1: one heel strike per step)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--steps", type=count, metavar="N", help="stop after N heel strikes (at most 10^7)")
    g.add_argument("--stop", type=positive, metavar="T", help="stop at time T s (at most 10^6)")
    p.add_argument("--perturb", type=number, metavar="EPS",
                   help="start off the bound gait state by EPS in theta1, dtheta1, dtheta2 "
                        "(theta2 = -theta1)")
    p.add_argument("--ordering", choices=ORDERINGS, default="jacobi",
                   help="jacobi (default, as libcosim), gauss-seidel (plant first), or libcosim "
                        "(run by libcosimpy)")
    p.add_argument("--early-return", action=argparse.BooleanOptionalAction, default=None,
                   help="exchange the controller's outputs at each heel strike where the biped's "
                        "FMU returns early from a step (FMI 3.0; the default: used where offered); "
                        "--early-return with an FMU that does not offer it runs without, with a notice")
    p.add_argument("--json", action="store_true", help="print the run as JSON")
    p.set_defaults(func=cmd_cosim)

    p = sub.add_parser("system-study", help="the communication-step and controller measurements",
                       description="Run the measurements of docs/systems.md (communication step, "
                       "masters, holding the 1-period gait, the l_T range for R = 0.3, torque "
                       "pulses) and write systems_study.json and three figures to --out. "
                       "Progress on stderr (heel strikes simulated), one line per part on stdout. "
                       "Measured at full size: 11 min on 2 cores at load average 10.6 (its JSON keeps "
                       "the seconds of each part).")
    p.add_argument("--out", required=True, metavar="DIR")
    p.add_argument("--points", type=positive_int, default=None, metavar="N",
                   help="the size of every scan: N values of l_T (default 56, every 0.02 m), at "
                        "most N step sizes (of 10) and N bisection steps (of 6 and 12); small N: "
                        "a quick, coarse study")
    p.add_argument("--part", choices=("all", "early-return"), default="all",
                   help="all (default): the study above; early-return: the stabilized system "
                        "with the FMI 3.0 biped, early return on and off, against the one-FMU "
                        "closed loop (early_return.json, systems_early_return.png; --points N: "
                        "the first N of H = 0.1, 0.03, 0.01, 0.003, 0.001 s)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_system_study)
