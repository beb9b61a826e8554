"""The FMU and the generated C in other tools.

- `ctree`: `pvpdw export-c DIR`, a stand-alone C tree (model, FMI layer, CMake project and an
  example program that drives the model through the FMI 2.0 co-simulation calls);
- `crosscheck`: FMI Cross-Check style reference results (`<model>_ref.csv`, `<model>_ref.opt`);
- `importers`: running the FMU with importers other than fmpy (libcosimpy, CasADi's FMU import);
- `fuzz`: random sequences of FMI calls against the binary, run in a subprocess;
- `commands`: the `export-c` subcommand.
"""
