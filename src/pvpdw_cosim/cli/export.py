"""`pvpdw export-c DIR`: write the standalone C tree (and, with --build, build and run it)."""
from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path


def cmd_export_c(args: argparse.Namespace) -> int:
    from pvpdw_cosim.cli import UserError
    from pvpdw_cosim.export.ctree import ExportError, cmake_build, export_c

    dest = Path(args.dir)
    try:
        guid = export_c(dest)
    except ExportError as e:
        raise UserError(str(e)) from None
    print(f"wrote {dest} (GUID {guid})")
    if not args.build:
        print(f"build it with: cmake -S {dest} -B {dest}/build && cmake --build {dest}/build")
        return 0
    try:
        built = cmake_build(dest, dest / "build")
    except ExportError as e:
        print(f"pvpdw: error: {e}", file=sys.stderr)
        return 2
    print(f"built {built['library']}")
    if "example" not in built:
        print("pvpdw: error: example_cosim was not built", file=sys.stderr)
        return 2
    r = subprocess.run([str(built["example"])], capture_output=True, text=True)
    sys.stdout.write(r.stdout)
    sys.stderr.write(r.stderr)
    return r.returncode


def add_parsers(sub: argparse._SubParsersAction) -> None:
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
