"""The solve stage's own checks of the model tables (a ValueError naming table, row and column)."""

import numpy as np
import pandas as pd
import pytest

from solve.lp import Options, build_layout
from solve.lp.loads import appliance_loads
from tests.lp import synthetic


def _tables():
    bodies, landmarks, muscles, couplings = synthetic.tables()
    for name, frame in (("bodies.csv", bodies), ("landmarks.csv", landmarks), ("muscles.csv", muscles),
                        ("couplings.csv", couplings)):
        frame.attrs["path"] = name
    return bodies, landmarks, muscles, couplings


@pytest.mark.parametrize("column,value,message", [
    ("insertion", "T1.nowhere", "unknown landmark"),
    ("insertion", "T2.SP_tip", "both ends on one body"),
    ("weight", -1.0, "out of range"),
    ("pcsa_mm2", 0.0, "out of range"),
])
def test_bad_strand(column, value, message):
    bodies, landmarks, muscles, couplings = _tables()
    muscles.loc[0, column] = value  # strand mf.T2.L: T2.TP_tip_L -> T1.SP_tip
    with pytest.raises(ValueError, match=rf"muscles.csv: row 1, column '{column}': {message}"):
        build_layout(bodies, landmarks, muscles, couplings)


def test_one_ended_strand_needs_a_unit_direction():
    bodies, landmarks, muscles, couplings = _tables()
    k = int(np.flatnonzero(muscles["strand"] == "sp.ins_T1.L")[0])
    muscles.loc[k, "dir_y"] = np.nan
    with pytest.raises(ValueError, match=rf"row {k + 1}, column 'dir_x': one-ended strand"):
        build_layout(bodies, landmarks, muscles, couplings)


@pytest.mark.parametrize("column,value,message", [
    ("members", "mf.T2.L;nosuch.L", "unknown strand or group"),
    ("kind", "similar", "unknown value"),
])
def test_bad_coupling(column, value, message):
    bodies, landmarks, muscles, couplings = _tables()
    couplings.loc[0, column] = value
    with pytest.raises(ValueError, match=rf"couplings.csv: row 1, column '{column}': {message}"):
        build_layout(bodies, landmarks, muscles, couplings)


def test_band_factors_must_be_ordered():
    bodies, landmarks, muscles, couplings = _tables()
    k = int(np.flatnonzero(couplings["kind"] == "band")[0])
    couplings.loc[k, "low"] = 2.0
    couplings.loc[k, "high"] = 1.0
    with pytest.raises(ValueError, match=rf"row {k + 1}, column 'low'"):
        build_layout(bodies, landmarks, muscles, couplings)


def test_group_names_expand_in_couplings():
    bodies, landmarks, muscles, couplings = _tables()
    couplings.loc[len(couplings)] = ["io.all", "equal", "internal_oblique", "", np.nan, np.nan]
    layout = build_layout(bodies, landmarks, muscles, couplings)
    assert sum(n.startswith("coupling.io.all.") for n in layout.coupling_names) == 3  # 4 strands equal


def test_bad_appliances():
    model = synthetic.model()
    g = synthetic.geometry(model)
    base = dict(appliance="pad", kind="force", point="T1.SP_tip", other="", Fx_N=1.0, Fy_N=0.0, Fz_N=0.0,
                force_N=np.nan)
    for change, message in (({"point": "T9.SP_tip"}, "unknown point"), ({"Fx_N": np.nan}, "not finite"),
                            ({"point": "sacrum.S1_L"}, "point on ground"), ({"kind": "pull"}, "unknown value")):
        table = pd.DataFrame([base | change])
        table.attrs["path"] = "appliances.csv"
        with pytest.raises(ValueError, match=rf"appliances.csv: row 1, column '\w+': {message}"):
            appliance_loads(model.layout, g, table)


def test_bad_options():
    for kwargs in ({"criterion": "fastest"}, {"reaction_weight": -1.0}, {"slack_weight": 0.0},
                   {"max_stress_N_per_mm2": float("nan")}):
        with pytest.raises(ValueError):
            Options(**kwargs)
