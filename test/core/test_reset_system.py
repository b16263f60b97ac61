# Copyright 2026 cglp developers
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""Reset-system constructors and validation, including property-based tests."""
from __future__ import annotations

from cglp_core.model import elements as el
from cglp_core.model.describing_function import describing_function
from cglp_core.model.reset_system import as_state_space, ResetSystem, series
import control
from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)
gammas = st.floats(-1.0, 1.0, allow_nan=False)
corners = st.floats(1e-2, 1e5, allow_nan=False)


@given(n=st.integers(1, 4), data=st.data())
@settings(max_examples=60, deadline=None)
def test_valid_matrices_are_stored_read_only(n, data):
    A = np.array(data.draw(st.lists(st.lists(finite, min_size=n, max_size=n), min_size=n,
                                    max_size=n)))
    B = np.array(data.draw(st.lists(finite, min_size=n, max_size=n)))
    C = np.array(data.draw(st.lists(finite, min_size=n, max_size=n)))
    rho = np.array(data.draw(st.lists(gammas, min_size=n, max_size=n)))
    sys = ResetSystem(A, B, C, 0.0, rho)
    assert sys.A.shape == (n, n) and sys.B.shape == (n, 1) and sys.C.shape == (1, n)
    np.testing.assert_array_equal(sys.reset_vector, rho)
    with pytest.raises(ValueError):
        sys.A[0, 0] = 1.0


@given(rho=st.floats(allow_nan=True, allow_infinity=True).filter(
    lambda g: not (-1.0 <= g <= 1.0)))
def test_reset_values_outside_unit_interval_are_rejected(rho):
    with pytest.raises(ValueError, match='A_rho'):
        ResetSystem([[-1.0]], [1.0], [1.0], 0.0, [rho])


@given(gamma=st.floats(allow_nan=True, allow_infinity=True).filter(
    lambda g: not (-1.0 <= g <= 1.0)))
def test_element_constructors_reject_gamma_outside_range(gamma):
    for make in (lambda: el.generalized_ci(gamma), lambda: el.gfore(1.0, gamma),
                 lambda: el.gsore(1.0, 1.0, gamma), lambda: el.cglp_gfore(1.0, 10.0, gamma),
                 lambda: el.cglp_gsore(1.0, 10.0, gamma)):
        with pytest.raises(ValueError, match=r'gamma must lie in \[-1, 1\]'):
            make()


@given(wr=corners, ratio=st.floats(1.001, 1e3), gamma=st.floats(-0.95, 1.0))
@settings(max_examples=40, deadline=None)
def test_cglp_constructors_build_valid_systems(wr, ratio, gamma):
    wf = wr * ratio
    for sys in (el.cglp_gfore(wr, wf, gamma), el.cglp_gsore(wr, wf, gamma)):
        assert np.all(np.isfinite(sys.A))
        assert sys.reset_vector[0] == gamma
        h = describing_function(sys, [wr])
        assert np.all(np.isfinite(h))


@given(wr=st.floats(-1e3, 0.0, allow_nan=False))
def test_non_positive_corner_is_rejected(wr):
    with pytest.raises(ValueError, match='wr must be a finite number > 0'):
        el.gfore(wr, 0.5)


@given(wr=corners, factor=st.floats(0.01, 1.0))
def test_lead_pole_must_exceed_corner(wr, factor):
    with pytest.raises(ValueError, match='wf must be greater than wr'):
        el.cglp_gfore(wr, wr * factor, 0.0)


@pytest.mark.parametrize('kwargs,match', [
    ({'A': [[1.0, 2.0]]}, 'A must be a non-empty square'),
    ({'B': [1.0, 2.0]}, 'B must have shape'),
    ({'C': [[1.0], [1.0]]}, 'C must have shape'),
    ({'D': [1.0, 2.0]}, 'D must have shape'),
    ({'A': [[np.nan]]}, 'A must be finite'),
    ({'A_rho': [[0.5, 0.1], [0.0, 1.0]], 'A': np.eye(2), 'B': [1, 0], 'C': [1, 0]},
     'A_rho must be diagonal'),
    ({'A_rho': [0.5, 0.5]}, 'one entry per state'),
    ({'A_rho': None}, 'A_rho is required'),
    ({'A': 'abc'}, 'A must be a real numeric array'),
])
def test_bad_matrices_name_the_argument(kwargs, match):
    args = {'A': [[-1.0]], 'B': [1.0], 'C': [1.0], 'D': 0.0, 'A_rho': [0.0]}
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        ResetSystem(**args)


def test_series_accepts_python_control_and_scipy_blocks():
    from scipy import signal
    r = el.gfore(2.0, 0.3)
    tf = control.tf([1.0, 3.0], [1.0, 30.0])
    ss = control.tf2ss(control.tf([5.0], [1.0, 7.0]))
    sp = signal.lti([1.0], [1.0, 11.0])
    c = series(r, tf, ss, sp, 4.0, ([1.0], [1.0, 2.0]))
    w = np.geomspace(0.1, 100, 17)
    expected = (describing_function(r, w) * tf(1j * w) * ss(1j * w).reshape(-1)
                * sp.freqresp(w)[1] * 4.0 / (1j * w + 2.0))
    # six factors, each evaluated to a few eps (their poles stay well apart from
    # j w: condition <= 2), by four different codes: 128 eps (measured 8)
    np.testing.assert_allclose(describing_function(c, w), expected,
                               rtol=128 * np.finfo(float).eps)
    flat = c.as_reset_system()
    np.testing.assert_allclose(describing_function(flat, w), expected, rtol=1e-8)


def test_gains_fold_into_their_neighbours_and_leave_the_states_as_they_were():
    """
    Memoryless blocks join the next block's input (or the last one's output).

    The flattened system equals the series interconnection written out by hand
    with the gains where they stand: x1' = A1 x1 + B1 g1 (Cr xr + Dr e),
    u = g2 (C1 x1 + D1 g1 (Cr xr + Dr e)).  A few products of floats each: 4 eps.
    No memoryless StateSpace is built on the way (NumPy 2.5 deprecates how
    python-control builds one).
    """
    import warnings
    from cglp_core.model.reset_system import ResetController
    r = el.gfore(2.0, 0.3)
    g1, g2 = 4.0, -0.5
    pi = control.tf2ss(control.tf([1.0, 3.0], [1.0, 0.0]))
    with warnings.catch_warnings():
        warnings.simplefilter('error', DeprecationWarning)
        c = ResetController(r, [g1, pi, g2], integrator_block=1)
        flat = c.as_reset_system()
    assert len(c.linear_blocks) == 1 and c.integrator_block == 0
    A1, B1, C1, D1 = (np.asarray(m, dtype=float) for m in (pi.A, pi.B, pi.C, pi.D))
    Ar, Br, Cr, Dr = r.A, r.B, r.C, r.D
    A = np.block([[Ar, np.zeros((Ar.shape[0], 1))], [g1 * B1 @ Cr, A1]])
    B = np.vstack([Br, g1 * B1 @ Dr])
    C = np.hstack([g2 * g1 * D1 @ Cr, g2 * C1])
    D = g2 * g1 * D1 @ Dr
    # g1 = 4 and g2 = -0.5 scale exactly and D1, B1 are 1 x 1: every entry is one
    # product in either code, <= 2 roundings: 4 eps (measured 0)
    for got, want in ((flat.A, A), (flat.B, B), (flat.C, C), (flat.D, D)):
        np.testing.assert_allclose(got, want, rtol=4 * np.finfo(float).eps, atol=0)
    # gains only: into the reset element's output
    with warnings.catch_warnings():
        warnings.simplefilter('error', DeprecationWarning)
        only = series(r, g1, g2)
        tail = only.linear_tail()
    assert only.linear_blocks == ()
    np.testing.assert_array_equal(only.as_reset_system().C, g1 * g2 * r.C)
    # no blocks left: the tail is exactly unity, at every frequency
    np.testing.assert_array_equal(tail(1j * np.geomspace(0.1, 1e4, 5)), np.ones(5))
    np.testing.assert_array_equal(only.linear_tail_response([1.0, 1e3]), [1.0, 1.0])
    with pytest.raises(ValueError, match='integrator_block 0 is a static gain'):
        ResetController(r, [g1, pi], integrator_block=0)


def test_bad_linear_blocks_are_rejected():
    with pytest.raises(ValueError, match='cannot use'):
        as_state_space('x')
    with pytest.raises(ValueError, match='continuous-time'):
        as_state_space(control.tf([1.0], [1.0, 0.5], dt=0.1))
    with pytest.raises(ValueError, match='finite'):
        as_state_space(float('nan'))
