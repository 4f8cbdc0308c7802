"""The Coupling interface: the registry, the Protocol, a scheme plugged in from outside,
and no scheme known by name in the filter loop."""
from __future__ import annotations

import re
import sys
from pathlib import Path

import numpy as np
import pytest

from harness.config import load_aircraft
from harness.nav import coupling
from harness.nav.coupling.loose import LooseCoupling
from harness.nav.error_model import StateLayout, layout
from harness.nav.measurements import Measurement
from harness.nav.navigate import navigate
from harness.nav.schemes import SCHEMES, check_scheme
from harness.pipeline import emulate_sensors
from harness.sensors.gnss_config import GnssConfig

sys.path.insert(0, str(Path(__file__).parents[1] / "flight"))
from flight_cache import flown  # noqa: E402

NAV = Path(__file__).parents[2] / "harness" / "nav"


def test_registry_is_the_one_table():
    assert SCHEMES == tuple(coupling.COUPLINGS) == ("free", "loose", "tight", "deep")
    for name, cls in coupling.COUPLINGS.items():
        assert isinstance(cls(), coupling.Coupling) and cls.name == name
        assert check_scheme(name) == name
    with pytest.raises(ValueError, match="ultra.*free, loose, tight, deep"):
        check_scheme("ultra")


def test_filter_loop_knows_no_scheme_by_name():
    for f in ("filter.py", "error_model.py", "navigate.py", "integrity.py"):
        src = (NAV / f).read_text()
        assert not re.search(r"['\"](loose|tight|free|deep)['\"]", src), f


def test_no_literal_state_slices():
    """P[9:12, 9:12]-style indexing of the state is gone from harness/nav."""
    pat = re.compile(r"\b(P|Pn|x|kf\.P|Q|F|H|err)\[[^\]]*\b\d+\s*:\s*\d+")
    for f in list(NAV.glob("*.py")) + list((NAV / "coupling").glob("*.py")):
        for i, line in enumerate(f.read_text().splitlines(), 1):
            assert not pat.search(line), f"{f.name}:{i}: {line.strip()}"


@pytest.mark.parametrize("scale_factors", [False, True])
def test_layouts_name_every_block(scale_factors):
    lay = layout("loose", scale_factors)
    n_ins = 21 if scale_factors else 15
    assert (lay.POS, lay.VEL, lay.ATT, lay.BA, lay.BG) == tuple(
        slice(i, i + 3) for i in (0, 3, 6, 9, 12))
    assert lay.GM == slice(n_ins, n_ins + 3) and lay.n == n_ins + 3
    tight = layout("tight", scale_factors)
    assert tight.CLOCK == slice(n_ins, n_ins + 2) and tight.MP.stop == tight.n
    assert tight.feedback_mask.sum() == n_ins
    if scale_factors:
        assert (lay.SA, lay.SG) == (slice(15, 18), slice(18, 21))
    assert layout("free", scale_factors) == StateLayout(n_ins, scale_factors, -1, -1)


class PositionOnly(LooseCoupling):
    """A scheme from outside the package: the loose fixes' position rows only."""

    name = "position_only"

    def measurements(self, filt, ep):
        out = []
        for mz in super().measurements(filt, ep):
            out.append(Measurement(mz.dz[:3], mz.H[:3], mz.R[:3], mz.kind[:3],
                                   mz.channel[:3], mz.gate_dof))
        return out


def test_a_scheme_plugs_in_without_touching_the_filter():
    tr = flown("level_short", "c172x").truth
    ac = load_aircraft("c172x")
    s = emulate_sensors(tr, ac, "tactical", GnssConfig(), 1, 100.0)
    res = navigate(PositionOnly(), tr, s, ac)
    assert res.scheme == "position_only"
    assert set(res.innovations.kind) == {"pos"}
    assert res.info["gnss"]["fixes_used"] == len(res.innovations) // 3
    assert "sigma_gnss_err_n_m" in res.sigma
    assert np.isfinite(res.nav["lat_rad"]).all()
