"""`pvpdw build-fmu`, `pvpdw demo`, `pvpdw export-c`: the FMU and the generated C."""
from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

from pvpdw_cosim.cli.args import FMU_MODELS, output_dir, positive


def cmd_build_fmu(args: argparse.Namespace) -> int:
    from pvpdw_cosim.fmu.build import build_fmu
    from pvpdw_cosim.systems.controllers import MODELS
    model = MODELS[args.model]
    out = Path(args.out) if args.out else Path.cwd() / f"{model.identifier}.fmu"
    path = build_fmu(out, with_sources=args.with_sources, platforms=args.platforms,
                     fmi_version=args.fmi_version, model=model)
    print(path)
    if args.reference:
        from pvpdw_cosim.export.crosscheck import embed_reference, write_reference
        embed_reference(path, args.model)   # the run inside the FMU too: FMI-LS-REF under extra/
        for f in write_reference(path):
            print(f)
    return 0


def cmd_cross_check(args: argparse.Namespace) -> int:
    from pvpdw_cosim.export.crosscheck import write_cross_check
    for folder in write_cross_check(Path(args.dir), stop_time=args.stop_time):
        print(folder)
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    """Build the FMU if needed, simulate the Table I gait, print the steps, plot."""
    from pvpdw_cosim.fmu.build import default_fmu_path, ensure_fmu
    from pvpdw_cosim.plots.run import plot_run
    from pvpdw_cosim.simulate import Simulator

    out = output_dir(args.out)
    if not default_fmu_path().exists():
        print("building the FMU (first run only) ...", file=sys.stderr, flush=True)
    path = ensure_fmu()
    print(f"FMU: {path}")
    with Simulator(path) as sim:
        run = sim.run(t_end=args.time, series_dt=0.01)
    header = f"{'step':>4} {'t [s]':>9} {'alpha [rad]':>12} {'T [s]':>9} {'dX [m]':>9} " \
             f"{'v [m/s]':>9} {'dE [J]':>9} {'SR':>9} {'impulse [Ns]':>12}"
    print("Table I gait, co-simulation through fmpy; per-step descriptors:")
    print(header)
    for i, s in enumerate(run.steps, 1):
        print(f"{i:>4} {s['t_impact']:9.4f} {s['alpha']:12.8f} {s['T']:9.6f} {s['dX']:9.6f} "
              f"{s['v']:9.6f} {s['dE']:9.6f} {s['SR']:9.6f} {s['impulse_y']:12.6f}")
    if run.fell:
        print(f"the run ended early: {run.reason}")
    elif len(run.steps) > 2:
        drift = abs(run.steps[-1]["alpha"] - run.steps[0]["alpha"])
        print(f"The run starts on the 1-period gait of Table I, which is flip-unstable under this "
              f"model's heel strike (alpha has drifted by {drift:.1e} rad); `pvpdw gait` follows it "
              f"to the stable 2-period gait.")
    png = plot_run(run, out / "pvpdw_demo.png",
                   title=f"PVPDW biped, Table I, phi = 0.01 rad ({len(run.steps)} steps)")
    print(f"plot: {png}")
    return 1 if run.fell else 0


def cmd_export_c(args: argparse.Namespace) -> int:
    from pvpdw_cosim.errors import BuildError
    from pvpdw_cosim.export.ctree import cmake_build, export_c

    dest = Path(args.dir)
    guid = export_c(dest)
    print(f"wrote {dest} (GUID {guid})")
    if not args.build:
        print(f"build it with: cmake -S {dest} -B {dest}/build && cmake --build {dest}/build")
        return 0
    built = cmake_build(dest, dest / "build")
    print(f"built {built['library']}")
    if "example" not in built:
        raise BuildError("example_cosim was not built")
    r = subprocess.run([str(built["example"])], capture_output=True, text=True)
    sys.stdout.write(r.stdout)
    sys.stderr.write(r.stderr)
    return r.returncode


def add_parsers(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("build-fmu", help="build the FMU (co-simulation + model exchange)")
    p.add_argument("--model", choices=FMU_MODELS, default="biped",
                   help="the biped (default) or one of the controller FMUs (co-simulation only)")
    p.add_argument("--out", help="where to write the FMU (default ./<model identifier>.fmu, e.g. "
                                 "./pvpdw_biped.fmu)")
    p.add_argument("--with-sources", action="store_true",
                   help="also put the C sources in sources/ (a source FMU)")
    p.add_argument("--reference", action="store_true",
                   help="also write <model>_ref.csv and <model>_ref.opt next to the FMU, and put the "
                        "reference run into the FMU (FMI-LS-REF, under extra/)")
    p.add_argument("--platforms", metavar="all|LIST",
                   help="binaries for these platforms: all, or a comma-separated list of x86_64-linux, "
                        "aarch64-linux, x86_64-windows, x86_64-darwin, aarch64-darwin (default: this "
                        "machine's only); see docs/fmu.md, Platforms")
    p.add_argument("--fmi-version", choices=("2", "3"), default="2",
                   help="FMI version of the FMU: 2 (default) or 3 (the biped: co-simulation with event "
                        "mode and early return, model exchange; a controller: co-simulation); see "
                        "docs/fmu.md, FMI 3.0")
    p.set_defaults(func=cmd_build_fmu)

    p = sub.add_parser(
        "cross-check", help="write the FMI Cross-Check tree of the four FMUs (FMI 2.0 and 3.0)",
        description="Write fmus/<2.0|3.0>/<cs|me>/<platform>/pvpdw-cosim/<version>/<Model>/ with "
                    "<Model>.fmu, <Model>_ref.csv, <Model>_ref.opt (and the controllers' <Model>_in.csv) "
                    "and README.md for the biped and both controllers; each FMU carries the same "
                    "reference run as an FMI-LS-REF experiment under extra/. See docs/fmu.md.")
    p.add_argument("dir", help="the folder to write the tree into (created if needed)")
    p.add_argument("--stop-time", type=positive, default=10.0,
                   help="end of the reference run in s (default 10: about 7 heel strikes)")
    p.set_defaults(func=cmd_cross_check)

    p = sub.add_parser("demo", help="build the FMU if needed and simulate the Table I gait")
    p.add_argument("--time", type=positive, default=30.0, help="simulated time in s (default 30)")
    p.add_argument("--out", default=".", help="folder for the plot (default .)")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser(
        "export-c",
        help="write the model C, the FMI layer, a CMake project and an example C program",
        description="Write a standalone C tree: the CasADi-generated model, the FMI 2.0 layer, "
                    "the FMI headers, a CMake project and example_cosim.c, which drives the "
                    "model through the FMI co-simulation calls. It builds with "
                    "`cmake -S DIR -B DIR/build && cmake --build DIR/build`, without Python.")
    p.add_argument("dir", help="folder to write (created if needed; files of the same name are replaced)")
    p.add_argument("--build", action="store_true",
                   help="also build the tree with CMake (in DIR/build) and run the example")
    p.set_defaults(func=cmd_export_c)
