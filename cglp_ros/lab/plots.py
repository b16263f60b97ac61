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

"""PNG plots shared by the CLI commands (matplotlib, Agg backend)."""
from __future__ import annotations

import numpy as np


def _pyplot():
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    return plt


def save_figure(fig, path, dpi: int = 110) -> None:
    """Lay out ``fig``, write it to ``path`` and close it (every PNG of the lab tools)."""
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    _pyplot().close(fig)


def bode_df(system, freqs_hz, harmonics_n, path: str) -> None:
    """Bode plot of a reset system's DF and harmonics, base linear response dashed."""
    from cglp_core.model.describing_function import harmonics
    plt = _pyplot()
    lo, hi = float(np.min(freqs_hz)), float(np.max(freqs_hz))
    f = np.geomspace(min(lo, hi / 100) / 3, max(hi, lo * 100) * 3, 600)
    w = 2 * np.pi * f
    result = harmonics(system, w, sorted(set(harmonics_n) | {1}))
    base = system.linear_response(w)
    fig, (ax_mag, ax_ph) = plt.subplots(2, 1, sharex=True, figsize=(7, 6))
    ax_mag.semilogx(f, 20 * np.log10(np.abs(base)), 'k--', label='base linear')
    ax_ph.semilogx(f, np.angle(base, deg=True), 'k--')
    for n in sorted(set(harmonics_n)):
        h = result[n]
        if not np.any(h):
            continue
        label = 'DF' if n == 1 else f'H{n}'
        ax_mag.semilogx(f, 20 * np.log10(np.abs(h)), label=label)
        ax_ph.semilogx(f, np.angle(h, deg=True))
    for fi in freqs_hz:
        ax_mag.axvline(fi, color='0.85', lw=0.8)
    ax_mag.set_ylabel('gain [dB]')
    ax_ph.set_ylabel('phase [deg]')
    ax_ph.set_xlabel('frequency [Hz]')
    ax_mag.set_title(f'{system.name}: describing function')
    ax_mag.legend()
    ax_mag.grid(True, which='both', alpha=0.3)
    ax_ph.grid(True, which='both', alpha=0.3)
    save_figure(fig, path)
