"""Plot of a sequential calibration: predicted accuracy bound per batch (io/plots.py)."""
import os

from rps_calib.io.plots import figure, save


def plot_predicted_bounds(batches, target, path, title='Calibrating to a target'):
    """Predicted p50 and bound (p95 by default) of each plane against poses measured.

    Parameters
    ----------
    batches : list of dict
        :meth:`rps_calib.calibration.planning.sequential.BatchReport.to_dict` of every batch.
    target : float
        Required grid maximum, mm (a horizontal line).
    path : str
        PNG file to write (its directory is created).

    Returns
    -------
    str
        ``path``.
    """
    fig, ax = figure(figsize=(7, 4.2))
    poses = [b['poses'] for b in batches]
    for k, plane in enumerate(batches[0]['planes']):
        bound = [b['planes'][k]['bound'] for b in batches]
        p50 = [b['planes'][k]['p50'] for b in batches]
        line, = ax.plot(poses, bound, 'o-',
                        label=f'{plane["plane_z"]:g} mm: predicted p{100 * plane["confidence"]:g}')
        ax.plot(poses, p50, 's--', color=line.get_color(), alpha=0.6,
                label=f'{plane["plane_z"]:g} mm: predicted p50')
    ax.axhline(target, color='k', lw=1, label=f'target {target:g} mm')
    ax.set_xlabel('pose records measured')
    ax.set_ylabel('grid maximum focus error, mm')
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    directory = os.path.dirname(os.path.abspath(path))
    os.makedirs(directory, exist_ok=True)
    fig.tight_layout()
    return save(fig, path)
