"""Where the suite keeps its state on this host: the XDG state directory."""
import os


def state_dir():
    """``$XDG_STATE_HOME/rps_calib`` (default ``~/.local/state/rps_calib``).

    The hand-off key (``handoff.key``), the controller's parameter store
    (``controller/``) and ``rps-calib up``'s bags and logs live below it.
    """
    state = os.environ.get('XDG_STATE_HOME') or os.path.join(
        os.path.expanduser('~'), '.local', 'state')
    return os.path.join(state, 'rps_calib')
