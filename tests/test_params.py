"""Every parameter out of range raises a ValueError naming it, its value and the range."""

import dataclasses
import math

import numpy as np
import pytest

import swarm_env as se

BAD = {
    se.MotorParams: {"K_M": [0.0, -1.0], "K_D": [-0.1], "R": [0.0], "J_k": [-1e-6], "B_k": [-1.0],
                     "r_k": [0.0], "V_max": [0.0, math.inf]},
    se.RobotParams: {"r": [0.0, -0.01, math.nan], "l": [0.0], "m_c": [0.0], "m_w": [-1.0],
                     "d": [-0.01], "body_radius": [0.0], "wheel_width": [-1.0],
                     "rolling_lever": [-1.0], "wheel_load_fraction": [1.5, -0.1], "eps_f": [0.0],
                     "diameter": [0.0], "caster_offset": [0.01, 0.0], "restitution": [-0.1, 1.5, math.nan],
                     "shell_friction": [-0.1, 11.0]},
    se.DPDParams: {"k_dp": [0.0, -2.4], "k_dd": [0.0], "lam": [-10.0], "v_max": [0.0],
                   "wheel_speed_max": [0.0], "accel_max": [0.0, math.nan], "eps_p": [-0.1],
                   "eps_p_exit": [0.5, 11.0], "eps_p_per_delta": [-0.1, 2.0],
                   "beta_acc_max": [0.0, math.nan]},
    se.PDParams: {"k_p": [0.0], "k_d": [-0.2], "e_t_max": [0.0]},
    se.SwarmParams: {"n_robots": [0, -3, 100_001], "delta": [-1.0, math.nan, 1e5],
                     "sensing_range": [0.0, -1.0, 1e5], "init_radius": [0.0, 1e-4, 1e5, 1e7],
                     "init_min_separation": [-0.1, 1e5]},
    se.SimParams: {"dt": [0.0, 0.02, -0.001, 5e-5], "control_period": [0.0, 2.0]},
    se.PhysicsParams: {"mu": [-0.1, 1001.0, math.nan, 1e-9], "contact_iterations": [0, 1001],
                       "position_iterations": [0], "contact_slop": [-0.01, 0.05],
                       "arena_size": [0.0, -1.0, 1e5]},
}
CASES = [(cls, name, v) for cls, fields in BAD.items() for name, vals in fields.items() for v in vals]


@pytest.mark.parametrize("cls, name, value", CASES, ids=[f"{c.__name__}.{n}={v}" for c, n, v in CASES])
def test_out_of_range_parameter_raises_naming_it(cls, name, value):
    with pytest.raises(ValueError) as info:
        cls(**{name: value})
    msg = str(info.value)
    assert f"{cls.__name__}.{name}" in msg
    assert "allowed" in msg or "must" in msg


def test_every_field_is_covered_by_a_bad_value():
    for cls, fields in BAD.items():
        flags = {"motor", "allow_any_range", "contacts", "traction"}
        names = {f.name for f in dataclasses.fields(cls)} - flags
        assert names == set(fields), cls.__name__


def test_sensing_range_outside_eq4_is_refused_unless_allowed():
    with pytest.raises(ValueError, match=r"delta < SR < delta\*sqrt\(3\)"):
        se.SwarmParams(delta=1.5, sensing_range=3.0)
    with pytest.raises(ValueError, match="sensing_range"):
        se.SwarmParams(delta=1.5, sensing_range=1.4)
    assert se.SwarmParams(delta=1.5, sensing_range=3.0, allow_any_range=True).sr == 3.0
    assert se.SwarmParams(delta=1.5).sr == pytest.approx(1.8)


def test_control_period_must_be_a_multiple_of_dt():
    with pytest.raises(ValueError, match="whole multiple"):
        se.SimParams(dt=0.003, control_period=0.01)
    assert se.SimParams(dt=0.0025, control_period=0.01).substeps == 4


def test_wrong_types_and_unknown_names():
    with pytest.raises(ValueError, match="n_robots"):
        se.SwarmParams(n_robots=2.5)
    with pytest.raises(ValueError, match="not a number"):
        se.RobotParams(r="big")
    with pytest.raises(ValueError, match="motor"):
        se.RobotParams(motor={"K_M": 1.0})
    with pytest.raises(TypeError, match="unknown"):
        se.RobotParams().coefficients(colour=2.0)
    with pytest.raises(ValueError, match="scenario"):
        se.SwarmConfig.scenario("flocking")
    with pytest.raises(ValueError, match="sensing_method"):
        se.SwarmConfig(sensing_method="dense")


def test_parameters_are_frozen_and_derived_values_not_stored():
    p = se.RobotParams()
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.r = 1.0  # type: ignore[misc]
    q = dataclasses.replace(p, m_c=2.0)
    assert q.a1 > p.a1 and q.a4 == pytest.approx(2 * p.a4)
    assert "a1" not in {f.name for f in dataclasses.fields(p)}


def test_randomisation_scales_coefficients_per_robot():
    p = se.RobotParams()
    s = np.array([0.5, 1.0, 2.0])
    c = p.coefficients(friction=s, motor=s)
    np.testing.assert_allclose(c.f, p.a5 * s)
    np.testing.assert_allclose(c.u_per_volt, p.motor.u_per_volt * s)
    with pytest.raises(ValueError, match="friction"):
        p.coefficients(friction=np.array([1.0, -1.0]))
