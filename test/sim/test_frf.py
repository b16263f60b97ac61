"""Frequency-response estimate of the discretized reset elements vs the DF (cglp_core.sim.frf)."""
from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from cglp_core.sim.frf import DF_TOLERANCE, estimate_frf, make_element

FS = 10e3
ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
FREQS = np.geomspace(2.0, 500.0, 9)      # up to fs/20


@pytest.mark.parametrize('name,gamma', [('cglp-gfore', 0.0), ('cglp-gsore', 0.3),
                                        ('cglp-gsore', 0.0), ('gci', 0.5), ('gfore', 0.2),
                                        ('ci', 0.0), ('cglp-gfore', 1.0)])
def test_stepped_sine_estimate_matches_df(name, gamma):
    res = estimate_frf(make_element(name, gamma), FREQS, FS)
    good = res.coherence >= 0.99
    assert good.all()
    gain_tol, phase_tol = DF_TOLERANCE
    np.testing.assert_array_less(np.abs(res.gain_error_db()[good]), gain_tol)
    np.testing.assert_array_less(np.abs(res.phase_error_deg()[good]), phase_tol)


def test_clegg_integrator_known_values():
    # SPEC section 2: phase -38.1 deg at every frequency, gain 1.62 / w
    res = estimate_frf(make_element('ci'), [5.0, 20.0, 80.0], FS)
    w = 2 * np.pi * res.freq_hz
    np.testing.assert_allclose(np.degrees(np.angle(res.h1)), -38.1, atol=0.3)
    np.testing.assert_allclose(np.abs(res.h1) * w, 1.62, rtol=5e-3)


def test_cglp_is_flat_in_gain_with_phase_lead():
    # gamma = 0 CgLp-GFORE: gain within 2 dB (the DF dips 1.6 dB at wr), phase lead at wr
    res = estimate_frf(make_element('cglp-gfore', 0.0), [5.0, 100.0, 400.0], FS)
    assert np.all(np.abs(20 * np.log10(np.abs(res.h1))) < 2.0)
    lead = np.degrees(np.angle(res.h1))
    assert lead[1] > 5.0 and lead[2] > 15.0     # lead grows from wr toward wf


def test_amplitude_independence():
    system = make_element('cglp-gsore', 0.3)
    a = estimate_frf(system, [30.0, 200.0], FS, amplitude=1.0)
    b = estimate_frf(system, [30.0, 200.0], FS, amplitude=1e-6)
    np.testing.assert_allclose(a.h1, b.h1, rtol=1e-9)


def test_broadband_noise_is_not_the_sine_df():
    # documented limitation: a noise-driven reset element is not described by the DF
    system = make_element('gfore', 0.0)
    res = estimate_frf(system, [20.0, 50.0], FS, excitation='noise', duration=10.0)
    assert np.all(np.abs(res.gain_error_db()) > 3.0)
    assert np.all(res.coherence < 0.95)


def test_bad_arguments():
    system = make_element('gfore', 0.0)
    with pytest.raises(ValueError, match='freqs_hz'):
        estimate_frf(system, [6000.0], FS)
    with pytest.raises(ValueError, match='excitation'):
        estimate_frf(system, [10.0], FS, excitation='sweep')
    with pytest.raises(ValueError, match='element'):
        make_element('pid')


def _cli(*args):
    env = dict(os.environ, PYTHONPATH=ROOT + os.pathsep + os.environ.get('PYTHONPATH', ''))
    return subprocess.run([sys.executable, '-m', 'cglp_ros.cli', 'frf', *args],
                          capture_output=True, text=True, env=env, cwd=ROOT, timeout=300)


def test_cli_frf_json_and_plot(tmp_path):
    png = tmp_path / 'frf.png'
    out = _cli('cglp-gsore', '--gamma', '0.3', '--points', '5', '--f-max-hz', '400',
               '--plot', str(png))
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    rows = data['rows']
    assert len(rows) == 5
    assert {'freq_hz', 'h1_gain_db', 'h1_phase_deg', 'df_gain_db', 'df_phase_deg',
            'coherence'} <= set(rows[0])
    for row in rows:
        assert abs(row['h1_gain_db'] - row['df_gain_db']) < DF_TOLERANCE[0]
        assert abs(row['h1_phase_deg'] - row['df_phase_deg']) < DF_TOLERANCE[1]
    assert png.stat().st_size > 1000


@pytest.mark.parametrize('args,flag', [(['gfore', '--gamma', '3'], '--gamma'),
                                       (['gfore', '--f-max-hz', '9000'], '--f-max-hz')])
def test_cli_frf_bad_arguments(args, flag):
    out = _cli(*args)
    assert out.returncode == 2 and flag in out.stderr
