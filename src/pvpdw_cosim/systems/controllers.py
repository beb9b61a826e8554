"""The controller FMUs, built by the biped's pipeline (pvpdw_cosim.fmu) from their tables
(model/controllers/*.toml), their CasADi functions (model/controllers.py) and one generic
FMI layer (fmu_build/fmi2_controller.c, or fmi3_controller.c for FMI 3.0, over the same
controller_core.inc)."""
from __future__ import annotations

from pathlib import Path

from pvpdw_cosim.fmu.build import FMI_VERSION, ensure_fmu
from pvpdw_cosim.fmu.model import BIPED, FMUModel
from pvpdw_cosim.model import controllers

_LAYER = {**{n: n for n in ("fmi2_controller.c", "controller_core.inc", "fmi2_shared.inc", "fmu_state.inc")},
          "CMakeLists.txt": "CMakeLists_controller.txt"}
_LAYER3 = {n: n for n in ("fmi3_controller.c", "fmi3_shared.inc")}
_LOGS = {"logEvents": "controller updates", "logStatusError": "rejected calls and invalid values",
         "logAll": "everything"}
_COMMON = dict(layer=_LAYER, layer3=_LAYER3, c_prefix="ctrl_", model_c="controller_model.c", model_exchange=False,
               provides_directional_derivative=False, fmi3_event_mode=False, model_files=("variables.py", "biped.py",
                                                                   "controllers.py"))

PVPDW_LAW = FMUModel(
    identifier="pvpdw_law", table_path=controllers.PVPDW_LAW_TABLE,
    functions=controllers.pvpdw_law_functions,
    description="The PVPDW control law (Eq. 20 of Asano & Luo) as a controller of its own: "
                "u1 = M g tan(phi) (R + (l - R) cos(thetaH / 2)), u2 = 0, for the biped FMU with "
                "pvpdw_on = false",
    log_categories=_LOGS, **_COMMON)

STEP_CONTROL = FMUModel(
    identifier="pvpdw_stepcontrol", table_path=controllers.STEP_CONTROL_TABLE,
    functions=controllers.step_control_functions,
    description="Step-to-step controller: at each heel strike of the biped, dphi = "
                "clip(-K (s - s_star), +-dphi_max) from the post-impact section state s, held "
                "until the next heel strike",
    log_categories=_LOGS, **_COMMON)

ENERGY_TRACK = FMUModel(
    identifier="pvpdw_energytrack", table_path=controllers.ENERGY_TRACK_TABLE,
    functions=controllers.energy_track_functions,
    description="Energy-tracking controller: dphi = dphi_max tanh(k_E (E_ref - E) / dphi_max) with "
                "E_ref = E_star + M g tan(phi) Xhat(thetaH), for the biped's own PVPDW law",
    log_categories=_LOGS, **_COMMON)

MODELS = {"biped": BIPED, "pvpdw_law": PVPDW_LAW, "stepcontrol": STEP_CONTROL, "energytrack": ENERGY_TRACK}


def fmu_path(name: str, fmi_version: str | int = FMI_VERSION) -> Path:
    """The cached FMU of `name` (biped, pvpdw_law, stepcontrol,
    energytrack) for `fmi_version` (2 or 3),
    built on first use."""
    return ensure_fmu(MODELS[name], fmi_version)
