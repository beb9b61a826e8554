"""Making the FMU: generated C (codegen), modelDescription.xml (description), the CMake build
and its cache (build). All three read the one variable table, model/variables.toml."""
