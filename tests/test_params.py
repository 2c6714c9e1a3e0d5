"""Parameter containers: paper values, replace, validation at the boundary."""

import numpy as np
import pytest

import jaxhoist as jh


def test_paper_values_and_replace():
    p = jh.HoistParams.paper()
    assert p.n_ropes == 2 and p.Qa.shape == (2,)
    # Figure 5(b): the static top torque T_c(0) Qc / Qa runs 0.46 -> 1.25 kN m (rho = 11.5 kg/m);
    # 1% tolerance: the figure is read to two or three digits.
    for l, torque in ((30.0, 460.0), (1566.0, 1250.0)):
        T0 = float(p.rho[0] * p.g * l + p.m_c * p.g / 2)
        np.testing.assert_allclose(T0 * float(p.Qc[0] / p.Qa[0]), torque, rtol=1e-2)
    q = p.replace(m_c=25e3)
    assert float(q.m_c) == 25e3 and float(p.m_c) == 20e3
    p3 = jh.HoistParams.paper(n_ropes=3)
    np.testing.assert_allclose(np.asarray(p3.offsets), [1.0, 0.0, -1.0])


@pytest.mark.parametrize(
    "field,value,match",
    [
        ("rho", -1.0, "rho"),
        ("Qa", 0.0, "Qa"),
        ("m_c", float("nan"), "m_c"),
        ("d", -0.1, "d"),
        ("Qb", 1e12, "Qa\\*Qd"),
        ("Qa", [1.0, 2.0, 3.0], "Qa"),
        ("m_c", [1.0, 2.0], "m_c"),
        ("rho", "heavy", "rho"),
    ],
)
def test_bad_params_name_the_field(field, value, match):
    with pytest.raises(ValueError, match=match):
        jh.HoistParams.paper(**{field: value})


@pytest.mark.parametrize(
    "kwargs,match",
    [
        (dict(n_elements=0), "n_elements"),
        (dict(dt=-1e-3), "dt"),
        (dict(slack="soft"), "slack"),
        (dict(record_every=0), "record_every"),
        (dict(t_end=float("inf")), "t_end"),
        (dict(initial="rest"), "initial"),
        (dict(checkpoint="sqrt"), "checkpoint.*'auto', 'records', 'segments'"),
    ],
)
def test_bad_config(kwargs, match):
    with pytest.raises(ValueError, match=match):
        jh.SolverConfig(**kwargs)


def test_bad_profile_and_steps():
    with pytest.raises(ValueError, match="l_max"):
        jh.TrapezoidalProfile(l0=100.0, l_max=50.0)
    with pytest.raises(ValueError, match="v_max"):
        jh.TrapezoidalProfile(v_max=0.0)
    with pytest.raises(ValueError, match="record_every"):
        jh.simulate(
            jh.HoistParams.paper(),
            jh.TrapezoidalProfile(),
            jh.DriveDeviation(),
            jh.SolverConfig(t_end=1.0, record_every=7),
        )
    with pytest.raises(ValueError, match="t_end"):
        jh.simulate(
            jh.HoistParams.paper(), jh.TrapezoidalProfile(), jh.DriveDeviation(), jh.SolverConfig(t_end=1.00005)
        )
