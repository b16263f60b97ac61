"""Tracking on the Spyder preset is feedforward-limited: the model-based FF is never exact."""
from __future__ import annotations

import numpy as np
import pytest

from cglp_core.design import reference_design
from cglp_core.sim.experiment import ExperimentConfig, experiment_signals
from cglp_ros.lab.experiments import run_experiment
from cglp_core.runtime.controller import RuntimeController
from cglp_core.sim.simulate import simulate
from stage_sim.physics import make_stage

DURATION = 0.6


@pytest.fixture(scope='module')
def design():
    return reference_design()


def tracking(design, stage, feedforward=True):
    cfg = ExperimentConfig('tracking', duration=DURATION, stage='nominal')
    r, u_ff, noise = experiment_signals(cfg)
    rc = RuntimeController(design, fs=cfg.fs)
    res = simulate(rc, r, u_ff if feedforward else np.zeros_like(u_ff), noise, plant=stage,
                   y0=float(r[0]), divergence=cfg.divergence(), skip_s=cfg.skip_s)
    assert not res.diverged
    return res.e_rms_nm


def test_spyder_tracking_error_is_larger_than_nominal(design):
    nominal = run_experiment(design, ExperimentConfig('tracking', duration=DURATION,
                                                      stage='nominal'))
    spyder = run_experiment(design, ExperimentConfig('tracking', duration=DURATION,
                                                     stage='spyder'))
    assert spyder.e_rms_nm > 1.5 * nominal.e_rms_nm


def test_the_increase_comes_from_the_feedforward_mismatch(design):
    fs = 10e3
    nominal = tracking(design, make_stage('nominal', fs))
    # Feedforward does most of the work on the plain model ...
    assert tracking(design, make_stage('nominal', fs), feedforward=False) > 10 * nominal
    # ... and hardening alone (the effect that makes the inverse model wrong)
    # raises the error most of the way to the full Spyder preset's.
    hardening_only = tracking(design, make_stage('nominal', fs, hardening=0.08))
    spyder = tracking(design, make_stage('spyder', fs))
    # (measured: nominal ~105 nm, hardening only ~551 nm, spyder ~552 nm)
    assert hardening_only > 3 * nominal
    assert hardening_only > 0.8 * spyder
