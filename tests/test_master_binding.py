"""The master's FMUs are instances of the one FMI binding (issue 18): a connection between an
FMI 2.0 and an FMI 3.0 FMU copies Booleans between their C types (int, bool), one of the
same version shares its buffer; early return is allowed only where the master asks."""
from __future__ import annotations

import pytest

from pvpdw_cosim.fmu.build import ensure_fmu
from pvpdw_cosim.systems import controllers
from pvpdw_cosim.systems.master import _Link, _Unit

FLAGS = [("pvpdw_on", "pvpdw_on"), ("dop853", "dop853")]   # the biped's two Booleans


@pytest.fixture(scope="module")
def bipeds():
    messages: list = []
    units = {2: _Unit("b2", controllers.fmu_path("biped"), messages),
             3: _Unit("b3", ensure_fmu(fmi_version=3), messages, early_return=True),
             "3 without": _Unit("b3n", ensure_fmu(fmi_version=3), messages)}
    for u in units.values():
        u.inst.reset()
        u.inst.enter_initialization(0.0)
    yield units
    for u in units.values():
        u.close()


@pytest.mark.parametrize("src, dst", [(3, 2), (2, 3)])
def test_booleans_cross_between_fmi_versions(bipeds, src, dst):
    """(False, True) is (0, 0) if a C int buffer were read as bools: the copy is needed."""
    a, b = bipeds[src], bipeds[dst]
    assert a.set_value("pvpdw_on", False) and a.set_value("dop853", True)
    assert b.set_value("pvpdw_on", True) and b.set_value("dop853", False)
    link = _Link(a, b, FLAGS)
    assert link.ins.buf is not link.outs.buf
    assert link.read() == 0 and link.write() == 0
    assert b.inst.get(["pvpdw_on", "dop853"]) == [False, True]


def test_one_version_shares_the_buffer(bipeds):
    link = _Link(bipeds[3], bipeds["3 without"], [("theta1", "theta1"), ("dtheta1", "dtheta1")])
    assert link.ins.buf is link.outs.buf


def test_early_return_only_where_asked(bipeds):
    assert bipeds[3].inst.early_return
    assert not bipeds["3 without"].inst.early_return and not bipeds[2].inst.early_return
