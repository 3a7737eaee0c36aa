"""Parameters (seed Tables 1-3) and derived constants (2.2), (2.4), (2.7)."""

import math

import numpy as np
import pytest

from eagle_tuner.core.params import (
    MOTOR_MIX,
    MOTOR_SPIN,
    AirframeParams,
    Motor,
    ParameterError,
    Parameters,
    Propeller,
    derive,
)


def test_defaults_are_the_seed_tables_and_field_notes():
    p = Parameters()
    assert (p.airframe.mass, p.airframe.arm_length, p.airframe.rho, p.airframe.g) == (1.85, 0.27, 1.225, 9.81)
    assert 0.032 <= p.airframe.Ixx <= 0.034 and 0.032 <= p.airframe.Iyy <= 0.034
    assert p.airframe.Izz == 0.0575
    assert p.propeller.diameter == pytest.approx(12 * 0.0254)
    assert p.motor.tau == 0.035 and p.motor.Kv == 700.0


def test_derived_constants_follow_the_seed_equations():
    p = Parameters()
    d = derive(p)
    a, pr, m = p.airframe, p.propeller, p.motor
    D = pr.diameter
    # (2.2a) with V_min = 0.1 V_max gives the team's k1 = 116.55
    assert d.k1 == pytest.approx(116.55)
    assert d.k2 == pytest.approx(1 / 0.035)  # (2.2b)
    n_h = math.sqrt(a.mass * a.g / (4 * pr.CT * a.rho * D**4))  # (2.4)
    assert d.n_h == pytest.approx(n_h)
    # hover thrust balances weight (2.3), (2.4)
    assert 4 * pr.CT * a.rho * d.n_h**2 * D**4 == pytest.approx(a.mass * a.g)
    # (2.2c-e): derivatives at n_h, checked by finite differences of (2.3) and the torque of (2.2e)
    h = 1e-4
    dT = (pr.CT * a.rho * (n_h + h) ** 2 * D**4 - pr.CT * a.rho * (n_h - h) ** 2 * D**4) / (2 * h)
    dQ = (
        (pr.CP * a.rho * (n_h + h) ** 2 * D**5 - pr.CP * a.rho * (n_h - h) ** 2 * D**5)
        / (2 * h)
        / (2 * math.pi)
    )
    assert d.k3[0] == pytest.approx(dT * 4 * a.arm_length / (math.sqrt(2) * a.Ixx), rel=1e-8)
    assert d.k3[1] == pytest.approx(dT * 4 * a.arm_length / (math.sqrt(2) * a.Iyy), rel=1e-8)
    assert d.k3[2] == pytest.approx(dQ * 4 / a.Izz, rel=1e-8)
    # (2.2f-g) with I_prop = m_p D^2 / 12 and I_m = m_r R_r^2
    i_prop, i_m = pr.mass * D**2 / 12, m.rotor_mass * m.rotor_radius**2
    assert d.k4[:2].tolist() == [0.0, 0.0]
    assert d.k4[2] == pytest.approx(2 * math.pi * 4 * (i_prop + i_m) / a.Izz)
    # (2.7) with the sign of (2.6b)/Figure 1: Gamma_n = diag(k3 - k4 k2)
    np.testing.assert_allclose(d.Gamma_n, d.k3 - d.k4 * d.k2)
    np.testing.assert_allclose(d.Gamma_u, d.k4 * d.k2 * d.k1)
    assert d.Gamma_u[0] == d.Gamma_u[1] == 0.0
    assert 0.0 < d.u_hover < 1.0


def test_explicit_inertia_models_override_the_modelled_ones():
    p = Parameters(propeller=Propeller(inertia=2e-4), motor=Motor(rotor_inertia=1e-5))
    assert p.derived.k4[2] == pytest.approx(2 * math.pi * 4 * (2e-4 + 1e-5) / p.airframe.Izz)


@pytest.mark.parametrize(
    "section,field,value",
    [
        ("airframe", "mass", 0.0),
        ("airframe", "mass", -1.0),
        ("airframe", "Ixx", float("nan")),
        ("airframe", "Izz", float("inf")),
        ("motor", "tau", 0.0),
        ("motor", "tau", -0.01),
        ("propeller", "CT", float("nan")),
        ("propeller", "diameter", 0.0),
        ("motor", "Kv", "700"),
        ("airframe", "g", True),
    ],
)
def test_invalid_values_name_field_value_and_range(section, field, value):
    with pytest.raises(ParameterError) as e:
        Parameters().replace(f"{section}.{field}", value)
    assert e.value.field == f"{section}.{field}"
    assert e.value.value is value or (isinstance(value, float) and math.isnan(value))
    assert "expected" in str(e.value) and e.value.expected


def test_voltage_range_and_triangle_inequality():
    with pytest.raises(ParameterError) as e:
        Motor(V_min=11.1, V_max=11.1)
    assert e.value.field == "motor.V_min"
    with pytest.raises(ParameterError) as e:
        AirframeParams(Ixx=0.01, Iyy=0.01, Izz=0.05)
    assert e.value.field == "airframe.Izz" and "triangle" in e.value.expected
    AirframeParams(Ixx=0.01, Iyy=0.04, Izz=0.05)  # a flat plate is fine


def test_too_heavy_to_hover_is_refused():
    with pytest.raises(ParameterError) as e:
        Parameters(airframe=AirframeParams(mass=50.0))
    assert e.value.field == "airframe.mass"


def test_replace_and_dict_round_trip():
    p = Parameters().replace("motor.tau", 0.045)
    assert p.motor.tau == 0.045 and p.derived.k2 == pytest.approx(1 / 0.045)
    assert Parameters.from_dict(p.as_dict()) == p
    with pytest.raises(ParameterError):
        Parameters().replace("motor.nope", 1.0)
    with pytest.raises(ParameterError) as e:
        Parameters.from_dict({"motor": {"tau": 0.03, "colour": "red"}})
    assert e.value.field == "motor.colour"


def test_motor_mix_gives_the_signed_torques_of_the_x_layout():
    # motor positions: front-left, rear-left, rear-right, front-right
    pos = np.array([[1, 1], [-1, 1], [-1, -1], [1, -1]], dtype=float)
    # roll torque = sum y_i T_i, pitch torque = -sum x_i T_i: the mix columns must match those signs
    np.testing.assert_array_equal(MOTOR_MIX[:, 0], np.sign(pos[:, 1]))
    np.testing.assert_array_equal(MOTOR_MIX[:, 1], -np.sign(pos[:, 0]))
    # diagonal motors spin the same way, neighbours opposite; the mix is orthogonal per column
    assert MOTOR_SPIN[0] == MOTOR_SPIN[2] == -MOTOR_SPIN[1] == -MOTOR_SPIN[3]
    np.testing.assert_array_equal(MOTOR_MIX.T @ MOTOR_MIX, 4 * np.eye(3))
