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

"""Block-wise discretization of the designed controllers (cglp_core.runtime.discretize)."""
from __future__ import annotations

from cglp_core.design import design_from_params
from cglp_core.runtime.discretize import discretize, discretize_block
import control
import numpy as np
import pytest

FS = 10e3
DT = 1.0 / FS
ELEMENTS = [('linear', None), ('ri', 0.3), ('cglp-gfore', 0.2), ('cglp-gsore', 0.4)]


@pytest.fixture(scope='module')
def designs():
    return {el: design_from_params(el, g) for el, g in ELEMENTS}


def _blocks(design):
    c = design.controller
    r = c.reset_element
    return [control.ss(r.A, r.B, r.C, r.D)] + list(c.linear_blocks)


def _dresp(sys_tuple, z):
    A, B, C, D = sys_tuple
    n = A.shape[0]
    if n == 0:
        return np.full(z.shape, D[0, 0], dtype=complex)
    return np.array([(C @ np.linalg.solve(zi * np.eye(n) - A, B))[0, 0] + D[0, 0] for zi in z])


W = 2 * np.pi * np.array([1.0, 10.0, 100.0, 700.0, 3000.0])
Z = np.exp(1j * W * DT)
# Both sides hold the same discrete matrices (to the bit: both run scipy's
# cont2discrete) and evaluate C (zI - A)^-1 B + D by an LU solve, a few roundings
# each in every entry. The componentwise condition of that value with respect to
# the entries of A, B, C, D is <= 1.6e3 on these blocks (at 1 Hz, next to an
# integrator's pole z = 1), so 2 sides x 8 roundings x 1.6e3: 2^15 eps relative
# (measured 8 eps); a wrong method, prewarp or block is off by far more
RESP_RTOL = 2 ** 15 * np.finfo(float).eps


@pytest.mark.parametrize('method', ['tustin', 'zoh'])
@pytest.mark.parametrize('element', [e for e, _ in ELEMENTS])
def test_each_block_matches_python_control_sample_system(designs, element, method):
    design = designs[element]
    dc = discretize(design, FS, method)
    for block, mine in zip(_blocks(design), dc.blocks):
        ref = control.sample_system(block, DT, method=method)
        expected = np.asarray(ref(Z)).reshape(-1)
        np.testing.assert_allclose(_dresp(mine, Z), expected, rtol=RESP_RTOL, atol=0)


def test_prewarp_matches_python_control(designs):
    design = designs['cglp-gsore']
    dc = discretize(design, FS, 'tustin', prewarp=True)
    assert dc.prewarp == pytest.approx(design.wc)
    for block, mine in zip(_blocks(design), dc.blocks):
        ref = control.sample_system(block, DT, method='tustin', prewarp_frequency=design.wc)
        np.testing.assert_allclose(_dresp(mine, Z), np.asarray(ref(Z)).reshape(-1),
                                   rtol=RESP_RTOL, atol=0)
    # prewarped Tustin is exact at the prewarp frequency
    zc = np.exp(1j * design.wc * DT)
    for block, mine in zip(_blocks(design), dc.blocks):
        cont = np.asarray(block(1j * design.wc)).reshape(-1)
        np.testing.assert_allclose(_dresp(mine, np.array([zc])), cont, rtol=1e-9)


# the whole PID is ill-conditioned
@pytest.mark.filterwarnings('ignore::scipy.linalg.LinAlgWarning')
@pytest.mark.parametrize('element', ['linear', 'cglp-gfore', 'cglp-gsore', 'ri'])
def test_combined_tustin_equals_sampled_linear_controller(element):
    # at gamma = 1 the controller is the linear PID; Tustin is a substitution, so
    # the series of Tustin blocks equals Tustin of the whole transfer function
    design = design_from_params(element, 1.0)
    dc = discretize(design, FS, 'tustin')
    whole = control.sample_system(design.controller.base(), DT, method='tustin')
    np.testing.assert_allclose(np.asarray(dc.base()(Z)).reshape(-1),
                               np.asarray(whole(Z)).reshape(-1), rtol=1e-8)
    # and the continuous PID at low frequency
    w_low = 2 * np.pi * 20.0
    np.testing.assert_allclose(dc.base()(np.exp(1j * w_low * DT)),
                               design.controller.base()(1j * w_low), rtol=2e-3)


@pytest.mark.parametrize('element,gamma', ELEMENTS)
def test_reset_vector_and_integrator_index(designs, element, gamma):
    design = designs[element]
    dc = discretize(design, FS)
    nr = design.controller.reset_element.n_states
    assert dc.n_reset == nr
    g = 1.0 if element == 'linear' else gamma
    np.testing.assert_array_equal(dc.reset_vector[:nr], np.full(nr, g))
    np.testing.assert_array_equal(dc.reset_vector[nr:], np.ones(dc.n_states - nr))
    # the integrator is the state with the discrete pole at z = 1 whose row is
    # otherwise fed only by earlier states: A[i, i] == 1 and it integrates
    i = dc.integrator_index
    assert i is not None
    # Tustin maps the integrator's a = 0 to (1 + 0) / (1 - 0) = 1; only the block's
    # solve can round it, a few eps of |A_d| <= 1: 16 eps (measured 0)
    assert dc.A[i, i] == pytest.approx(1.0, abs=16 * np.finfo(float).eps)
    assert np.all(dc.A[i, i + 1:] == 0.0)
    poles = np.linalg.eigvals(dc.A)
    assert np.sum(np.abs(poles - 1.0) < 1e-9) == 1


def test_block_lower_triangular_state_order(designs):
    dc = discretize(designs['cglp-gsore'], FS)
    for k, sl in enumerate(dc.block_slices):
        # block k's states depend on no later block
        assert np.all(dc.A[sl, sl.stop:] == 0.0)
    assert [sl.stop - sl.start for sl in dc.block_slices] == [2, 2, 1, 1]


def test_zoh_block_is_exact_sampling():
    # ZOH of 1/(s + a): exp(-a T) pole, (1 - exp(-a T))/a input gain
    a = 300.0
    Ad, Bd, Cd, Dd = discretize_block([[-a]], [[1.0]], [[1.0]], [[0.0]], DT, 'zoh')
    eps = np.finfo(float).eps
    # expm's Pade approximant has a backward error of ~eps
    assert Ad[0, 0] == pytest.approx(np.exp(-a * DT), rel=16 * eps)
    # 1 - exp(-a T) cancels: the formula itself loses 1 / (a T) = 33 eps
    assert (Bd * Cd)[0, 0] == pytest.approx((1 - np.exp(-a * DT)) / a, rel=16 * eps / (a * DT))


@pytest.mark.parametrize('kwargs,match', [
    ({'fs': 0.0}, 'fs'), ({'fs': float('nan')}, 'fs'), ({'method': 'euler'}, 'method'),
    ({'method': 'zoh', 'prewarp': True}, 'prewarp'), ({'prewarp': 1e9}, 'prewarp'),
])
def test_bad_arguments(designs, kwargs, match):
    with pytest.raises(ValueError, match=match):
        discretize(designs['linear'], **kwargs)


def test_prewarp_true_needs_a_design(designs):
    with pytest.raises(ValueError, match='prewarp'):
        discretize(designs['linear'].controller, FS, prewarp=True)
