"""Plots of bag analyses: the error against time and its amplitude spectrum.

matplotlib is imported only when a plot is drawn, so the reader and the
analysis work without it.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from cglp_core.errors import InputError

__all__ = ['amplitude_spectrum', 'plot_analysis', 'plot_analyses']


def amplitude_spectrum(e: np.ndarray, fs: float):
    """Compute the single-sided amplitude spectrum with a Hann window, mean removed.

    Returns
    -------
    f : numpy.ndarray
        Frequencies [Hz].
    amplitude : numpy.ndarray
        Amplitudes, in the unit of ``e``.
    """
    n = len(e)
    w = np.hanning(n) if n > 1 else np.ones(1)
    spec = np.fft.rfft((e - e.mean()) * w)
    amp = 2.0 * np.abs(spec) / w.sum()
    return np.fft.rfftfreq(n, 1.0 / fs), amp


def _label(a) -> str:
    return f'{Path(a.path).name}: RMS {a.e_rms_nm:.4g} nm'


def plot_analysis(a, ax_time, ax_spectrum=None) -> None:
    """Draw a :class:`~cglp_ros.bag.analysis.BagAnalysis`'s error and its spectrum.

    The error against time goes into ``ax_time``, the amplitude spectrum
    into ``ax_spectrum`` (if given).  (No type annotation: the analysis
    module imports this one.)
    """
    label = _label(a)
    ax_time.plot(a.t - a.t[0], a.e * 1e9, lw=0.6, label=label)
    ax_time.set_xlabel('time since first sample [s]')
    ax_time.set_ylabel('error e [nm]')
    ax_time.grid(True, alpha=0.3)
    ax_time.legend(fontsize=8)
    if ax_spectrum is not None:
        if a.fs_hz and a.samples > 1:
            f, amp = amplitude_spectrum(a.e, a.fs_hz)
            ax_spectrum.loglog(f[1:], amp[1:] * 1e9, lw=0.6, label=label)
        ax_spectrum.set_xlabel('frequency [Hz]')
        ax_spectrum.set_ylabel('|E(f)| amplitude [nm]')
        ax_spectrum.grid(True, which='both', alpha=0.3)


def plot_analyses(analyses, path=None, axes=None):
    """Plot the error vs time and its amplitude spectrum, one line per bag.

    Parameters
    ----------
    analyses : list of cglp_ros.bag.analysis.BagAnalysis
    path : str or Path, optional
        Write the figure there; a path without suffix gets ``.png`` (what
        matplotlib would add anyway, made visible in the return value).
    axes : pair of matplotlib Axes, optional
        Draw into these (time, spectrum) instead of a new figure.

    Returns
    -------
    matplotlib.figure.Figure or Path
        The figure drawn into, or the file written.

    Raises
    ------
    InputError
        The file cannot be written (missing or read-only directory); the
        message names it.
    """
    if axes is not None:
        fig = axes[0].figure
    elif path is not None:
        # A bare Figure, not pyplot: writing a file needs no GUI backend and leaves
        # no figure open in pyplot's global list.
        from matplotlib.figure import Figure
        fig = Figure(figsize=(9, 7))
        axes = fig.subplots(2, 1)
    else:
        import matplotlib.pyplot as plt
        fig, axes = plt.subplots(2, 1, figsize=(9, 7))
    for a in analyses:
        plot_analysis(a, axes[0], axes[1])
    if path is None:
        return fig
    path = Path(path)
    if not path.suffix:
        path = path.with_suffix('.png')
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=110)
    except OSError as exc:
        raise InputError(f'{path}: cannot write the plot ({exc.strerror or exc})') from None
    return path
