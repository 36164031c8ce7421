"""The package's plots (matplotlib, headless Agg backend): one function per kind of figure.

Used by the calibration report (:mod:`rps_calib.io.report`) and the demo's report
(:mod:`rps_calib.demo.summary`) alike, so that the same quantity looks the same
everywhere. Conventions, stated in every plot: parameters are drawn in units of
their tolerance band (``docs/model.md``) with error bars of **±2 standard
deviations** (about 95 % for a Gaussian estimate); lengths in mm, angles in degrees.
"""
import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)
import numpy as np  # noqa: E402

from rps_calib.model.parameters import PARAM_NAMES, TOLERANCES  # noqa: E402

#: Error bars of parameter plots, in standard deviations.
ERROR_BAR_STDS = 2.0


def save(fig, path, dpi=110):
    """Write ``fig`` to ``path`` (PNG) and close it; return ``path``."""
    fig.savefig(path, dpi=dpi, bbox_inches='tight')
    plt.close(fig)
    return path


def plot_parameters(path, values, std=None, fitted=None, truth=None,
                    title='Identified parameters'):
    """Parameters in units of their tolerance band, with ±2 std error bars.

    Parameters
    ----------
    path : str or Path
        PNG to write.
    values, std, truth : array (21,) in vector units (mm, rad), std and truth optional
    fitted : sequence of str, optional
        Names that were fitted (the others are drawn as not fitted); default all.
    """
    values = np.asarray(values, dtype=float) / TOLERANCES
    x = np.arange(len(PARAM_NAMES))
    fitted = np.isin(PARAM_NAMES, PARAM_NAMES if fitted is None else list(fitted))
    fig, ax = plt.subplots(figsize=(10, 3.6))
    errors = (np.zeros_like(values) if std is None
              else ERROR_BAR_STDS * np.asarray(std, dtype=float) / TOLERANCES)
    ax.errorbar(x[fitted], values[fitted], yerr=errors[fitted], fmt='o', capsize=3,
                label=f'identified ± {ERROR_BAR_STDS:g} std')
    if not fitted.all():
        ax.plot(x[~fitted], values[~fitted], 'x', color='grey', label='not fitted')
    if truth is not None:
        ax.plot(x, np.asarray(truth, dtype=float) / TOLERANCES, 'x', color='C3',
                label='true (simulation)')
    ax.axhspan(-1, 1, color='0.92', zorder=0, label='tolerance band')
    ax.set_xticks(x, PARAM_NAMES, rotation=60, fontsize=8)
    ax.set_ylabel('value / tolerance band')
    ax.set_title(f'{title} (in units of their tolerance band; error bars '
                 f'± {ERROR_BAR_STDS:g} std)')
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return save(fig, path)


def plot_residual_bars(path, series, xlabel, ylabel, title, points=None, log=False):
    """Bars of per-record residuals, mm: one group of bars per series, side by side.

    Parameters
    ----------
    series : list of (label, x (N,), values (N,), colour or None)
    points : (label, x, values) or None
        Drawn as dots over the bars (e.g. the z residuals).
    log : bool
        Logarithmic value axis.
    """
    fig, ax = plt.subplots(figsize=(9, 3.5))
    width = 0.8 / max(len(series), 1)
    for k, (label, x, values, colour) in enumerate(series):
        offset = (k - (len(series) - 1) / 2) * width
        ax.bar(np.asarray(x) + offset, values, width=width, color=colour, label=label)
    if points is not None:
        label, x, values = points
        ax.plot(x, values, 'k.', ms=3, label=label)
    if log:
        ax.set_yscale('log')
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(alpha=0.3, which='both')
    ax.legend(fontsize=8)
    return save(fig, path)


def plot_rings(ax, tilt, azimuth, values, label='tilt {:g}°'):
    """One line per tilt ring of the scoring grid: ``values`` against azimuth (deg).

    ``tilt``, ``azimuth`` in rad (the grid of ``docs/model.md``), ``values`` in mm.
    """
    tilt_deg = np.round(np.degrees(tilt), 6)
    for ring in np.unique(tilt_deg):
        sel = tilt_deg == ring
        ax.plot(np.degrees(azimuth[sel]), values[sel], label=label.format(ring))
    ax.set_xlabel('azimuth (deg)')
    ax.grid(alpha=0.3)


def figure(*args, **kwargs):
    """``matplotlib.pyplot.subplots`` on the package's backend; write it with :func:`save`."""
    return plt.subplots(*args, **kwargs)
