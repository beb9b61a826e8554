"""`pvpdw fuzz` and `pvpdw memcheck`: the FMU's robustness checks (pvpdw_cosim.conformance)."""
from __future__ import annotations

import argparse
import json
import os

from pvpdw_cosim.cli.args import FMU_MODELS, count, positive_int


def cmd_fuzz(args: argparse.Namespace) -> int:
    from pvpdw_cosim.conformance import fuzz
    from pvpdw_cosim.fmu.build import ensure_fmu
    fmu = args.fmu or str(ensure_fmu())
    if args.self_test:   # the test suite reads what the checker caught
        print(json.dumps(fuzz.self_test(fmu), indent=1))
        return 0
    seed = args.seed if args.seed is not None else int(os.environ.get(fuzz.SEED_ENV, fuzz.DEFAULT_SEED))
    summary = fuzz.run(fmu, seed=seed, calls=args.calls, library=args.library, verbose=args.verbose)
    print(json.dumps(summary, indent=1))
    return 1 if summary["n_violations"] else 0


def cmd_memcheck(args: argparse.Namespace) -> int:
    from pvpdw_cosim.conformance import memcheck
    checks = memcheck.run_all(cycles=args.cycles, threads=args.threads,
                              skip_valgrind=args.skip_valgrind)
    for c in checks:
        print(c.line())
    return 0 if all(c.ok for c in checks) else 1


def cmd_platform_check(args: argparse.Namespace) -> int:
    from pathlib import Path

    from pvpdw_cosim.conformance import platforms
    from pvpdw_cosim.systems.controllers import MODELS
    fmu = Path(args.fmu) if args.fmu else platforms.all_platforms_fmu(args.model, args.fp_contract)
    checks = platforms.run_all(fmu, MODELS[args.model].identifier, n_steps=args.steps)
    for c in checks:
        print(c.line())
    return 0 if all(c.ok for c in checks) else 1


def add_parsers(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("fuzz", help="random sequences of FMI calls against the FMU binary",
                       description="Drive the FMU binary through random FMI 2.0 call sequences "
                       "and check that every call returns a valid status in time and every "
                       "error comes with a log message. Prints a JSON summary; exit 1 on a "
                       "violation. Run it in a process of its own (a crash ends the process).")
    p.add_argument("--fmu", help="the FMU (default: the cached build)")
    p.add_argument("--seed", type=int, default=None,
                   help="random seed (default $PVPDW_FUZZ_SEED, else a fixed seed)")
    p.add_argument("--calls", type=positive_int, default=20000, help="number of calls (default 20000)")
    p.add_argument("--library", help="fuzz this build of the binary instead of the FMU's (e.g. "
                   "one built with AddressSanitizer; the FMU gives the model description)")
    p.add_argument("--verbose", action="store_true", help="print every call")
    p.add_argument("--self-test", action="store_true",
                   help="check the checker: lost messages, bad statuses and a wrong GUID are caught")
    p.set_defaults(func=cmd_fuzz)

    p = sub.add_parser("memcheck", help="valgrind, AddressSanitizer and ThreadSanitizer checks",
                       description="Instantiate / simulate / free cycles under valgrind and "
                       "AddressSanitizer, several instances in one thread and in threads under "
                       "ThreadSanitizer (builds the C stress driver once; then about 6 s).")
    p.add_argument("--cycles", type=count, default=1000, help="cycles per run (default 1000)")
    p.add_argument("--threads", type=positive_int, default=8, help="threads (default 8)")
    p.add_argument("--skip-valgrind", action="store_true", help="only the sanitizer checks")
    p.set_defaults(func=cmd_memcheck)

    p = sub.add_parser("platform-check", help="the FMU's binaries for the five platforms, run and read",
                       description="Build (or take) an FMU with every platform's binary and check "
                       "each: exports, imports, Mach-O CPU type; the Linux aarch64 binary under "
                       "qemu-user and the Windows DLL under wine walk N heel strikes, compared with "
                       "this machine's binary (docs/fmu.md, Platforms).")
    p.add_argument("--model", choices=FMU_MODELS, default="biped",
                   help="which FMU (default biped)")
    p.add_argument("--fmu", help="check this FMU instead of building one (with --model naming it)")
    p.add_argument("--steps", type=positive_int, default=3, help="heel strikes to walk (default 3)")
    p.add_argument("--fp-contract", action="store_true",
                   help="build with fused multiply-adds (to see what they change)")
    p.set_defaults(func=cmd_platform_check)
