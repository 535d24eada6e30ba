"""Method parameter dataclasses: thesis defaults, ranges, file-table conversion."""

from __future__ import annotations

import dataclasses
import math
import os
import re
from pathlib import Path

import numpy as np
import pytest

from optformation.errors import ValidationError
from optformation.params import (
    KIND_MAPPINGS,
    KIND_METHODS,
    MAPPING_NAMES,
    METHODS,
    Ch2Params,
    Ch3Params,
    Ch4Params,
    MappingParams,
    ProportionalParams,
    SafetyFilterParams,
    SpecialNLPParams,
    SpecialThesisParams,
    StopParams,
    file_keys,
    from_file_table,
    method_params,
    to_file_table,
)

ALL = [Ch2Params, Ch3Params, ProportionalParams, SafetyFilterParams, Ch4Params, SpecialNLPParams,
       SpecialThesisParams, MappingParams, StopParams]
THESIS_TEXT = Path(os.environ.get("OPTFORMATION_THESIS", "/work/shared/seed/000_8dbaa42999852e9d.txt"))


@pytest.fixture(scope="module")
def text():
    if not THESIS_TEXT.exists():
        pytest.skip("thesis text not available (set OPTFORMATION_THESIS)")
    return THESIS_TEXT.read_text()


def _num(section: str, pattern: str) -> float:
    return float(re.search(pattern, section).group(1).rstrip("."))


def test_defaults_are_the_thesis_values(text):
    s2 = text[text.index("## 2.4 Simulation examples"):text.index("## 2.5 Conclusion")]
    p = Ch2Params()
    assert p.R_sen == _num(s2, r"R_\{sen\} = ([\d.]+)")
    assert p.R_avo == _num(s2, r"R_\{avo\} = ([\d.]+)")
    assert p.zeta == _num(s2, r"\\zeta = ([\d.]+)")
    assert p.d_stop == _num(s2, r"d_\{stop\} = ([\d.]+)")
    assert p.delta == _num(s2, r"is given as (\d+(?:\.\d+)?)")
    rot = text[text.index("### 2.3.5"):text.index("### 2.3.6")]
    assert math.isclose(p.gamma, math.radians(_num(rot, r"value of\s+\$\\gamma = (\d+)\^\\circ")))
    s3 = text[text.index("### 3.5 Simulation results"):text.index("### 3.6 Conclusion")]
    q = Ch3Params()
    assert (q.R_sen, q.R_avo) == (_num(s3, r"R_\{sen\} = ([\d.]+)"), _num(s3, r"R_\{avo\} = ([\d.]+)"))
    assert q.sigma == _num(s3, r"\\sigma = ([\d.]+)")
    assert q.d_stop == _num(s3, r"is (\d+\.\d+)\. The parameter")
    assert q.epsilon == _num(s3, r"\\varepsilon = ([\d.]+)")
    assert q.lam == _num(s3, r"\\lambda = ([\d.]+)")
    assert MappingParams(name="adaptive").kappa == int(_num(s3, r"\\kappa = (\d+)"))
    s4 = text[text.index("## 4.4 Simulation examples"):text.index("## 4.5 Conclusion")]
    c = Ch4Params()
    assert (c.alpha, c.beta, c.gamma) == tuple(_num(s4, rf"\\{k} = ([\d.]+)") for k in ("alpha", "beta", "gamma"))
    rho = text[text.index("(4.31)"):text.index("(4.31)") + 300]
    vals = [float(v) for v in re.search(r"\\rho = \[([-\d \\]+)\]", rho).group(1).replace("\\", " ").split()]
    np.testing.assert_allclose(c.rho, np.radians(vals))
    s5 = text[text.index("## 5.5 Simulation results"):text.index("## 5.6 Conclusion")]
    t = SpecialThesisParams()
    assert (t.kappa, t.eta) == (int(_num(s5, r"\\kappa = (\d+)")), int(_num(s5, r"\\eta = (\d+)")))
    assert (t.epsilon, t.mu) == (_num(s5, r"\\varepsilon = ([\d.]+)"), _num(s5, r"\\mu = ([\d.]+)"))
    assert MappingParams(name="ch5-random").kappa == t.kappa


def test_defaults_spot_values():
    """Values re-read from the thesis by hand (Sections 2.4, 3.5, 4.4, 5.5)."""
    assert (Ch2Params().R_sen, Ch2Params().R_avo, Ch2Params().zeta) == (9.0, 5.0, 0.3)
    assert (Ch3Params().R_sen, Ch3Params().R_avo, Ch3Params().sigma) == (4.0, 2.0, 0.1)
    assert (Ch4Params().alpha, Ch4Params().beta, Ch4Params().gamma) == (0.8, 0.6, 0.5)
    assert Ch4Params().theta_max == math.pi / 2
    assert (SpecialThesisParams().mu, SpecialThesisParams().epsilon) == (0.3, 0.2)
    assert MappingParams(name="random").eta == 5


@pytest.mark.parametrize(
    "cls,field,value",
    [
        (Ch2Params, "R_sen", 0.0),
        (Ch2Params, "R_sen", float("nan")),
        (Ch2Params, "R_sen", "9"),
        (Ch2Params, "R_avo", 10.0),  # > R_sen
        (Ch2Params, "R_avo", -1.0),
        (Ch2Params, "zeta", 0.0),
        (Ch2Params, "zeta", 1.01),
        (Ch2Params, "d_stop", 0.0),
        (Ch2Params, "d_stop", 5.0),  # not < R_avo
        (Ch2Params, "delta", 0.0),
        (Ch2Params, "delta", math.pi),
        (Ch2Params, "gamma", 0.0),
        (Ch2Params, "gamma", math.pi),
        (Ch2Params, "rotation", 1),
        (Ch2Params, "dt", 0.0),
        (Ch2Params, "distance", "exact"),
        (Ch3Params, "sigma", 0.0),
        (Ch3Params, "sigma", 1.5),
        (Ch3Params, "epsilon", 0.1),  # not > d_stop
        (Ch3Params, "lam", 0.0),
        (Ch3Params, "R_avo", 5.0),
        (ProportionalParams, "gain", 0.0),
        (SafetyFilterParams, "nominal", "pid"),
        (SafetyFilterParams, "nominal_params", Ch2Params()),  # does not match "proportional"
        (SafetyFilterParams, "d_safe", 0.0),
        (SafetyFilterParams, "gamma", 0.0),
        (SafetyFilterParams, "gamma", 11.0),  # gamma * dt > 1
        (SafetyFilterParams, "u_max", 0.0),
        (SafetyFilterParams, "omega_max", -0.1),
        (Ch4Params, "alpha", 0.5),
        (Ch4Params, "alpha", 1.0),
        (Ch4Params, "beta", 0.0),
        (Ch4Params, "beta", 1.0),
        (Ch4Params, "gamma", -0.5),
        (Ch4Params, "T_ref", (0.5, 0.0)),
        (Ch4Params, "T_ref", 0.5),
        (Ch4Params, "T_ref", ()),
        (Ch4Params, "dt", 0.0),
        (Ch4Params, "timer_decrement", 0.0),
        (Ch4Params, "rho", ()),
        (Ch4Params, "rho", (4.0,)),
        (Ch4Params, "theta_max", 2.0),
        (Ch4Params, "theta_max", -0.1),
        (Ch4Params, "collision_time", "later"),
        (SpecialNLPParams, "objective", "mean"),
        (SpecialNLPParams, "clearance", -1.0),
        (SpecialNLPParams, "free_headings", "no"),
        (SpecialNLPParams, "n_starts", 0),
        (SpecialNLPParams, "n_starts", 1.5),
        (SpecialNLPParams, "max_iter", 0),
        (SpecialNLPParams, "tol", 0.0),
        (SpecialThesisParams, "kappa", 0),
        (SpecialThesisParams, "eta", 0),
        (SpecialThesisParams, "mu", 0.0),
        (SpecialThesisParams, "mu", 1.0),
        (SpecialThesisParams, "epsilon", 0.0),
        (SpecialThesisParams, "max_iter", 0),
        (MappingParams, "name", "greedy"),
        (MappingParams, "initial", (0, 0, 1)),
        (MappingParams, "initial", (1, 2, 3)),
        (MappingParams, "initial", "012"),
        (MappingParams, "eta", 3),  # not used by "fixed"
        (MappingParams, "kappa", 3),
        (StopParams, "max_steps", 0),
        (StopParams, "tol", 0.0),
        (StopParams, "max_time", -1.0),
    ],
)
def test_range_checks_name_the_parameter(cls, field, value):
    with pytest.raises(ValidationError) as info:
        cls(**{field: value})
    assert isinstance(info.value, ValueError)
    assert info.value.field.split("[")[0] == field


@pytest.mark.parametrize(
    "cls,values",
    [
        (Ch2Params, {"zeta": 1.0}),
        (Ch2Params, {"R_avo": 9.0}),
        (Ch3Params, {"sigma": 1.0, "epsilon": 0.11}),
        (Ch4Params, {"alpha": 0.51, "beta": 0.99, "theta_max": 0.0, "T_ref": [0.1, 2.0]}),
        (SafetyFilterParams, {"gamma": 10.0, "omega_max": 0.0}),
        (SpecialNLPParams, {"d_safe": 0.0, "objective": "bottleneck"}),
        (MappingParams, {"name": "adaptive", "eta": 1, "kappa": 1, "initial": [2, 0, 1]}),
    ],
)
def test_boundary_values_accepted(cls, values):
    p = cls(**values)
    for k, v in values.items():
        got = getattr(p, k)
        assert (tuple(v) if isinstance(v, list) else v) == got


def test_frozen_and_normalised():
    p = Ch2Params(R_sen=9, zeta=np.float64(0.3))
    assert isinstance(p.R_sen, float) and type(p.zeta) is float
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.zeta = 0.4
    c = Ch4Params(T_ref=[0.5, 0.25], rho=[0.1, -0.1])
    assert c.T_ref == (0.5, 0.25) and c.rho == (0.1, -0.1)
    assert c.timer_decrement == c.dt
    assert Ch4Params(dt=0.1, timer_decrement=0.05).timer_decrement == 0.05
    assert Ch4Params().replace(dt=0.1).timer_decrement == 0.1  # follows dt
    assert Ch4Params(timer_decrement=0.5).replace(dt=0.1).timer_decrement == 0.5
    assert hash(Ch2Params()) == hash(Ch2Params())
    assert p.replace(zeta=0.4).zeta == 0.4
    with pytest.raises(ValidationError):
        p.replace(zeta=2.0)


def test_mapping_params():
    assert MappingParams().name == "fixed" and MappingParams().eta is None
    assert (MappingParams(name="adaptive").eta, MappingParams(name="adaptive").kappa) == (5, 6)
    assert (MappingParams(name="ch5-random").eta, MappingParams(name="ch5-random").kappa) == (5, 10)
    for name in ("fixed", "nearest", "exact"):
        with pytest.raises(ValidationError):
            MappingParams(name=name, eta=5)
    m = MappingParams(name="fixed", initial=np.array([2, 0, 1]))
    assert m.initial == (2, 0, 1)
    np.testing.assert_array_equal(m.initial_array(3), [2, 0, 1])
    np.testing.assert_array_equal(MappingParams().initial_array(4), np.arange(4))
    with pytest.raises(ValidationError):
        m.initial_array(4)


def test_t_ref_array():
    c = Ch4Params()
    t1, t2 = c.T_ref_array(6, seed=3), c.T_ref_array(6, seed=3)
    np.testing.assert_array_equal(t1, t2)
    assert np.all((t1 > 0) & (t1 < 1))
    assert not np.array_equal(t1, c.T_ref_array(6, seed=4))
    np.testing.assert_array_equal(Ch4Params(T_ref=[0.2, 0.3]).T_ref_array(2), [0.2, 0.3])
    with pytest.raises(ValidationError):
        Ch4Params(T_ref=[0.2, 0.3]).T_ref_array(3)


def test_safety_filter_nominal_params():
    s = SafetyFilterParams()
    assert s.nominal_params == ProportionalParams()
    s3 = SafetyFilterParams(nominal="thesis-ch3")
    assert s3.nominal_params == Ch3Params()
    s2 = SafetyFilterParams(nominal="thesis-ch2", nominal_params=Ch2Params(zeta=0.2))
    assert s2.nominal_params.zeta == 0.2


def test_registries_are_consistent():
    for name, cls in METHODS.items():
        assert cls.method_name == name
        assert dataclasses.is_dataclass(cls)
        cls()  # defaults are valid
    assert set(KIND_METHODS) == set(KIND_MAPPINGS) == {"formation", "event_triggered", "special_formation"}
    assert sorted(m for ms in KIND_METHODS.values() for m in ms) == sorted(METHODS)
    assert set(m for ms in KIND_MAPPINGS.values() for m in ms) == set(MAPPING_NAMES)
    assert isinstance(method_params("thesis-ch4", alpha=0.7), Ch4Params)
    with pytest.raises(ValidationError):
        method_params("thesis-ch9")


def test_file_keys_use_degrees_and_thesis_names():
    assert file_keys(Ch2Params)["gamma"] == "gamma_deg"
    assert file_keys(Ch3Params)["lam"] == "lambda"
    assert file_keys(Ch4Params)["rho"] == "rho_deg"
    assert file_keys(Ch4Params)["theta_max"] == "theta_max_deg"
    assert file_keys(SafetyFilterParams)["omega_max"] == "omega_max_deg"
    assert file_keys(SafetyFilterParams)["gamma"] == "gamma"  # a rate, not an angle
    p = from_file_table(Ch2Params, {"gamma_deg": 2, "R_sen": 7}, where="method")
    assert math.isclose(p.gamma, 2 * math.pi / 180) and p.R_sen == 7.0
    c = from_file_table(Ch4Params, {"rho_deg": [2, -2], "theta_max_deg": 45}, where="method")
    np.testing.assert_allclose(c.rho, [math.radians(2), math.radians(-2)])
    assert math.isclose(c.theta_max, math.pi / 4)
    assert from_file_table(Ch3Params, {"lambda": 0.7}, where="method").lam == 0.7


@pytest.mark.parametrize(
    "cls,table,key,value",
    [
        (Ch2Params, {"gamma": 0.1}, "method.gamma", 0.1),
        (Ch2Params, {"gamma_deg": 200}, "method.gamma_deg", 200),
        (Ch2Params, {"gamma_deg": "one"}, "method.gamma_deg", "one"),
        (Ch3Params, {"lam": 0.5}, "method.lam", 0.5),
        (Ch3Params, {"lambda": -1}, "method.lambda", -1),
        (Ch4Params, {"rho_deg": [1, 0, 270]}, "method.rho_deg[2]", 270),
        (Ch4Params, {"T_ref": [1, -1]}, "method.T_ref[1]", -1),
        (SafetyFilterParams, {"nominal_params": {"gain": 0}}, "method.nominal_params.gain", 0),
        (SafetyFilterParams, {"nominal": "thesis-ch2", "nominal_params": {"zeta": 3}}, "method.nominal_params.zeta", 3),
        (SafetyFilterParams, {"nominal": "thesis-ch2", "nominal_params": {"gain": 1}}, "method.nominal_params.gain", 1),
        (SafetyFilterParams, {"omega_max_deg": -5}, "method.omega_max_deg", -5),
    ],
)
def test_file_table_errors_use_file_keys_and_file_values(cls, table, key, value):
    with pytest.raises(ValidationError) as info:
        from_file_table(cls, table, where="method")
    assert info.value.field == key
    assert info.value.value == value


def test_lam_hint():
    with pytest.raises(ValidationError, match="'lambda'"):
        from_file_table(Ch3Params, {"lam": 0.5}, where="method")


@pytest.mark.parametrize(
    "params",
    [
        Ch2Params(),
        Ch2Params(zeta=0.5, gamma=math.radians(2.5), rotation=False, distance="fast"),
        Ch3Params(lam=0.25),
        SafetyFilterParams(nominal="thesis-ch3", nominal_params=Ch3Params(sigma=0.2)),
        Ch4Params(T_ref=(0.5, 0.25), rho=(math.radians(2), 0.0)),
        SpecialNLPParams(objective="sumsq", free_headings=True),
        SpecialThesisParams(kappa=3),
        StopParams(max_time=5.0),
    ],
)
def test_file_table_round_trip(params):
    table = to_file_table(params)
    assert all(not k.endswith("_deg") or not isinstance(v, float) or abs(v) > 1e-3 for k, v in table.items())
    back = from_file_table(type(params), table, where="method")
    assert back == params
    short = to_file_table(params, defaults=False)
    assert from_file_table(type(params), short, where="method") == params
    assert len(short) <= len(table)


def test_to_file_table_writes_degrees():
    t = to_file_table(Ch2Params())
    assert t["gamma_deg"] == 1 and "gamma" not in t
    assert to_file_table(Ch4Params())["rho_deg"] == [1, 0, -1]
    assert to_file_table(Ch4Params())["theta_max_deg"] == 90


def test_every_parameter_documented():
    """Each field appears in its class docstring (the NumPy 'Parameters' section)."""
    for cls in ALL:
        doc = cls.__doc__ or ""
        for f in dataclasses.fields(cls):
            assert re.search(rf"^\s+{f.name} :", doc, flags=re.M), (cls.__name__, f.name)
