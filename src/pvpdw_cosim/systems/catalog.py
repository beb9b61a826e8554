"""The systems the package writes as .ssp files.

pvpdw       the biped with pvpdw_on = false, driven by the PVPDW-law controller FMU
            (biped.thetaH -> law.thetaH, law.u1 -> biped.u1_ext, law.u2 -> biped.u2_ext)
stabilized  the biped with its own law, and the step-to-step controller FMU acting on its
            slope-angle offset (biped.step_count, theta1_plus, dtheta1_plus, dtheta2_plus ->
            stepcontrol; stepcontrol.dphi -> biped.dphi), gains for the given parameters
energy      the biped with its own law and the energy-tracking controller FMU on its
            slope-angle offset (biped.thetaH, E -> energytrack; energytrack.dphi -> biped.dphi),
            the reference from the given parameters' gait (systems/energy_track.py)

Both start the biped on the 1-period gait of the given parameters (its post-impact state is
the biped's start state, which the archive binds through theta1_start ... dtheta2_start).
Each component declares its outputs and the inputs a connection feeds, nothing else (the
biped's other inputs keep their start value 0).

pvpdw also carries every preset (model/presets.toml) as a named parameter set of its own
(`preset_sets`): the preset's robot and start state on the biped and the law, complete, so an
importer that applies that set alone (ecos: init(parameter_set=NAME)) runs the preset's
walker. stabilized carries none: its controller's gains hold its own gait only.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace

from pvpdw_cosim import params as parameters
from pvpdw_cosim.errors import InputError
from pvpdw_cosim.fmu.build import ensure_fmu
from pvpdw_cosim.model.variables import load
from pvpdw_cosim.params import STATES
from pvpdw_cosim.systems import controllers
from pvpdw_cosim.systems.ssp import Component, System, fmu_connectors
from pvpdw_cosim.systems.ssp import step_size as checked_step

SYSTEMS = ("pvpdw", "stabilized", "energy")
PLANT = "biped"
STEP_SIGNALS = ("step_count", "theta1_plus", "dtheta1_plus", "dtheta2_plus")


def _biped_values(checked: Mapping[str, object], state) -> dict:
    """The biped's bound values: the (checked) parameters given and the start state."""
    return {**checked, **{n: float(x) for n, x in zip(STATES, state, strict=False)}}


def make_system(name: str, overrides: Mapping[str, object] | None = None,
                dphi_max: float | None = None, step_size: float = 1e-3,
                fmi_version: int = 2) -> tuple[System, dict]:
    """The system `name` for the parameters `overrides`; (System, info about the gait).
    `fmi_version` 3 makes the biped component the FMI 3.0 biped (early return at each heel
    strike, for the package's master); the controllers are FMI 2.0."""
    from pvpdw_cosim.periodic import solve_periodic_gait
    from pvpdw_cosim.systems.master import MAX_COMM_STEP
    from pvpdw_cosim.systems.stepcontrol import check_dphi_max
    if not isinstance(name, str) or name not in SYSTEMS:
        raise InputError(f"unknown system {name!r}; systems are: {', '.join(SYSTEMS)}")
    if fmi_version not in (2, 3) or isinstance(fmi_version, bool):
        raise InputError(f"fmi_version must be 2 or 3, got {fmi_version!r}")
    over = dict(parameters.check(overrides))
    if "pvpdw_on" in over:
        on = bool(over["pvpdw_on"])
        raise InputError(f"the system {name!r} sets pvpdw_on itself (it walks by the PVPDW law and its "
                         f"controllers act through it); these parameters set pvpdw_on = {str(on).lower()}"
                         + ("" if on else " (a passive preset turns the law off)"))
    if dphi_max is not None:
        if name != "stabilized":
            raise InputError(f"dphi_max bounds the step-to-step controller: the system {name!r} has none")
        check_dphi_max(dphi_max)   # before the gait is solved
    h = checked_step(step_size, "step_size")
    if not 1e-9 <= h <= MAX_COMM_STEP:
        raise InputError(f"step_size = {h:g} s must be from 1 ns (libcosim steps in whole ns) to "
                         f"{MAX_COMM_STEP:g} s (the longest communication step)")
    gait = solve_periodic_gait(1, over)
    info = {"params": over, "state_plus": gait.state_plus.tolist(), "cycle_SR": gait.cycle_SR,
            "multipliers": [[float(m.real), float(m.imag)] for m in gait.multipliers]}
    biped_fmu = controllers.fmu_path("biped") if fmi_version == 2 else ensure_fmu(fmi_version=3)
    if name == "pvpdw":
        law_fmu = controllers.fmu_path("pvpdw_law")
        law_names = load(controllers.PVPDW_LAW.table_path).names("parameter")
        p = parameters.full(over)
        biped = Component(PLANT, biped_fmu, {**_biped_values(over, gait.state_plus), "pvpdw_on": False},
                          fmu_connectors(biped_fmu))
        law = Component("law", law_fmu, {n: float(p[n]) for n in law_names}, fmu_connectors(law_fmu))
        conns = [(PLANT, "thetaH", "law", "thetaH"), ("law", "u1", PLANT, "u1_ext"),
                 ("law", "u2", PLANT, "u2_ext")]
        desc = "The PVPDW biped driven by the PVPDW law as a controller FMU of its own"
        system = System(name, [biped, law], conns, desc, h, parameter_sets=preset_sets(over, law_names))
        return _starts(system), info
    if name == "energy":
        from pvpdw_cosim.systems.energy_track import parts
        comps, conns = parts(over, gait.state_plus, _biped_values(over, gait.state_plus))
        desc = "The PVPDW biped with the energy-tracking controller holding E on its gait's reference"
        return _starts(System(name, comps, conns, desc, h)), info
    from pvpdw_cosim.systems.stepcontrol import design
    ctrl = design(over, dphi_max, gait=gait)
    info |= {"controller": ctrl.to_dict()}
    sc_fmu = controllers.fmu_path("stepcontrol")
    biped = Component(PLANT, biped_fmu, _biped_values(over, gait.state_plus), fmu_connectors(biped_fmu))
    sc = Component("stepcontrol", sc_fmu, ctrl.fmu_parameters(), fmu_connectors(sc_fmu))
    conns = [(PLANT, s, "stepcontrol", s) for s in STEP_SIGNALS] + [("stepcontrol", "dphi", PLANT, "dphi")]
    desc = ("The PVPDW biped with the step-to-step controller holding its 1-period gait "
            "(deadbeat gain on the post-impact section state, acting on dphi)")
    return _starts(System(name, [biped, sc], conns, desc, h)), info


def preset_sets(over: Mapping[str, object], law_names: list[str]) -> dict[str, dict[str, dict]]:
    """The pvpdw system's values for each preset: the settings given (`over` less the robot),
    the preset's robot and start state on the biped (its own law off), the law's parameters
    (at phi = 0, no torque, for a preset without the law)."""
    from pvpdw_cosim import presets
    robot = set(parameters.robot_names())
    out = {}
    for pname in presets.names():
        pre = presets.get(pname)
        given = {k: v for k, v in over.items() if k not in robot} | {
            k: v for k, v in pre.params.items() if k != "pvpdw_on"}
        p = parameters.full(given | ({} if pre.params["pvpdw_on"] else {"phi": 0.0}))
        out[pname] = {PLANT: {**_biped_values(given, pre.state), "pvpdw_on": False},
                      "law": {n: float(p[n]) for n in law_names}}
    return out


def _wired(system: System) -> System:
    """`system` with each component's input connectors cut to those a connection feeds: an
    input declared but not connected is wired to some other signal by fmpy's simulate_ssp,
    or crashes it."""
    fed = {(b, cb) for _, _, b, cb in system.connections}
    for c in system.components:
        c.connectors = {n: kt for n, kt in c.connectors.items() if kt[0] != "input" or (c.name, n) in fed}
    return system


def _starts(system: System) -> System:
    """`system` (wired), once its FMUs have accepted its values and start state (an
    initialization by the package's master): an archive the biped would refuse is not
    written (a y_hip_min above the gait's hip height, say)."""
    from pvpdw_cosim.systems.master import Master
    _wired(system)
    with Master(system) as m:
        m.initialize()
    for sets in system.parameter_sets.values():   # each preset's values, alone, too
        one = replace(system, components=[replace(c, parameters=dict(sets.get(c.name, {})))
                                          for c in system.components], parameter_sets={})
        with Master(one) as m:
            m.initialize()
    return system
