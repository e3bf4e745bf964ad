"""Property-based checks (hypothesis) of invariants that must hold for any input."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import swarm_env as se
from swarm_env import controllers as ctl
from swarm_env.dynamics import body_to_wheel, coriolis_matrix
from swarm_env.sensing import sense

finite = st.floats(-50, 50, allow_nan=False, allow_infinity=False)


@settings(max_examples=60, deadline=None)
@given(arrays(np.float64, st.tuples(st.integers(2, 25), st.just(2)), elements=st.floats(-4, 4)),
       st.floats(0.2, 2.0), st.floats(1.01, 1.7))
def test_all_pairs_and_grid_sensing_agree(pos, delta, ratio):
    sr = delta * ratio
    a = sense(pos, delta, sr, k=4, diameter=0.15, method="all_pairs")
    b = sense(pos, delta, sr, k=4, diameter=0.15, method="grid")
    np.testing.assert_allclose(a.e_vec, b.e_vec, atol=1e-9)
    np.testing.assert_array_equal(a.count, b.count)
    np.testing.assert_array_equal(a.contacts, b.contacts)
    np.testing.assert_array_equal(a.onsets, b.onsets)
    assert np.all(np.isfinite(a.e_vec))


@settings(max_examples=100, deadline=None)
@given(arrays(np.float64, (8, 2), elements=finite), arrays(np.float64, (8, 2), elements=finite))
def test_command_shaping_always_respects_its_limits(raw, prev_raw):
    p = se.DPDParams()
    r, l, period = 0.025, 0.06, 0.01
    prev = ctl.shape_command(prev_raw, np.zeros((8, 2)), p, r, l, 1e6)  # any admissible command
    out = ctl.shape_command(raw, prev, p, r, l, period)
    assert np.all(np.abs(out[:, 0]) <= p.v_max + 1e-12)
    assert np.all(np.abs(out[:, 0] - prev[:, 0]) <= p.accel_max * period + 1e-12)
    assert np.all(np.abs(body_to_wheel(out[:, 0], out[:, 1], r, l)) <= p.wheel_speed_max + 1e-9)


@settings(max_examples=100, deadline=None)
@given(arrays(np.float64, (16, 2), elements=finite))
def test_coriolis_does_no_work(q_dot):
    C = coriolis_matrix(q_dot, se.RobotParams().a4)
    work = np.einsum("ni,nij,nj->n", q_dot, C, q_dot)
    np.testing.assert_allclose(work, 0.0, atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(st.floats(0.0, 10.0), st.floats(-np.pi, np.pi))
def test_dpd_lyapunov_rate_is_negative(e_delta, psi):
    """Eq. (19) along the kinematic loop (8) under the commands (14), (16)."""
    p = se.DPDParams(eps_p=0.0)
    u_v, u_b = ctl.dpd_command(np.array(e_delta), np.array(psi), p)
    if e_delta == 0:
        return
    e_dot = -u_v * np.cos(psi)
    psi_dot = u_v * np.sin(psi) / e_delta - u_b
    v_dot = e_delta * e_dot + psi * psi_dot
    assert v_dot <= 1e-9
