"""What the FMU pipeline builds: a model = a variable table + CasADi functions + an FMI layer.

codegen, description and build take an `FMUModel` and know nothing else about it. `BIPED` is
the biped (model/variables.toml, model/biped.py, fmu_build/fmi2_biped.c or fmi3_biped.c over
biped_model.inc and the solver); the controllers of pvpdw_cosim.systems are FMUModels too, built
by the same code.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import casadi as ca

from pvpdw_cosim.model.variables import TABLE_PATH, Table, load


def _biped_functions(prefix: str) -> dict[str, ca.Function]:
    from pvpdw_cosim.model import biped
    return biped.functions(prefix=prefix)


@dataclass(frozen=True)
class FMUModel:
    """One FMU's sources and description.

    functions(prefix) returns the CasADi functions generated to C (one file, `model_c`); the
    FMI layer calls them as prefix + key. `layer` maps file names in the source tree to files
    of pvpdw_cosim.fmu_build (the hand-written FMI layer, its helpers, the CMake project);
    `layer3` the files the FMI 3.0 build adds (its layer over the same helpers).
    `jacobian` names the function whose sparsity gives ModelStructure's dependencies
    (rows: derivatives then outputs; columns: states then Real inputs).
    """

    identifier: str
    table_path: Path
    functions: Callable[[str], dict[str, ca.Function]]
    layer: dict[str, str]
    description: str
    layer3: dict[str, str] = field(default_factory=dict)
    c_prefix: str = "pvpdw_"
    model_c: str = "pvpdw_model.c"
    model_exchange: bool = True
    can_get_set_state: bool = True
    provides_directional_derivative: bool = True
    jacobian: str = "jacobian"
    fmi3_event_mode: bool = True   # FMI 3.0 co-simulation: hasEventMode, mightReturnEarlyFromDoStep
    model_files: tuple[str, ...] = ("variables.py", "mechanics.py", "hybrid.py", "biped.py")   # of pvpdw_cosim.model
    # the hybrid parts the C layer names (model/hybrid.py): indicator names in order, and the
    # (name, message: a printf format of the value) of each margin checked at an event and
    # each parameter condition
    indicators: tuple[str, ...] = ()
    margins: tuple[tuple[str, str], ...] = ()
    conditions: tuple[tuple[str, str], ...] = ()
    log_categories: dict[str, str] = field(default_factory=lambda: {
        "logEvents": "heel strikes and other events",
        "logStatusWarning": "falls and non-physical impacts",
        "logStatusError": "rejected calls and invalid values",
        "logAll": "everything",
    })
    default_experiment: dict[str, str] = field(default_factory=lambda: {
        "startTime": "0", "stopTime": "30", "stepSize": "0.01"})

    @property
    def table(self) -> Table:
        return load(self.table_path)

    def files(self) -> list[Path]:
        """Every source file the FMU is built from (for cache keys and GUIDs)."""
        model = resources.files("pvpdw_cosim.model")
        out = [Path(self.table_path)] + [Path(str(model / n)) for n in self.model_files]
        return out + self.layer_files(self.layer)

    @staticmethod
    def layer_files(layer: dict[str, str]) -> list[Path]:
        """The files of pvpdw_cosim.fmu_build that `layer` (layer or layer3) names."""
        here = resources.files("pvpdw_cosim.fmu_build")
        return [Path(str(here / n)) for n in sorted(set(layer.values()))]


def _hybrid() -> dict:
    from pvpdw_cosim.model import hybrid
    return {"indicators": hybrid.INDICATORS,
            "margins": tuple((m.name, m.text) for m in hybrid.MARGINS),
            "conditions": tuple((c.name, f"{c.text} ({c.value} = %g)") for c in hybrid.CONDITIONS)}


BIPED = FMUModel(
    identifier="pvpdw_biped",
    table_path=TABLE_PATH,
    functions=_biped_functions,
    # pvpdw_biped_all.c: the one file a source-FMU importer compiles (FMI layer + solver + model)
    # biped_model.inc: the FMI-independent glue the FMI layers include
    layer={n: n for n in ("fmi2_biped.c", "biped_model.inc", "fmi2_shared.inc", "fmu_state.inc",
                          "cosim_solver.c", "cosim_solver.h", "pvpdw_biped_all.c", "CMakeLists.txt")},
    layer3={n: n for n in ("fmi3_biped.c", "fmi3_shared.inc")},
    description="Asano & Luo's biped with semicircular feet and a torso on a bisecting hip "
                "mechanism, driven by pseudo virtual passive dynamic walking, on level ground or "
                "a real slope",
    **_hybrid(),
)
