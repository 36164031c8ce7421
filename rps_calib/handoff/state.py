"""Where the suite keeps its state on this host: the XDG state directory."""
import os


def state_dir(namespace='/', env=None):
    """``$XDG_STATE_HOME/rps_calib`` (default ``~/.local/state/rps_calib``) for namespace ``/``.

    A machine in ROS namespace ``/NS`` keeps its state in
    ``$XDG_STATE_HOME/rps_calib/namespaces/NS`` (a nested namespace gives nested
    directories), so two machines never share a key or a parameter store. The hand-off key
    (``handoff.key``), the controller's parameter store (``controller/``) and
    ``rps-calib up``'s bags and logs live below it. ``env`` defaults to ``os.environ``.
    """
    env = os.environ if env is None else env
    state = env.get('XDG_STATE_HOME') or os.path.join(os.path.expanduser('~'), '.local',
                                                      'state')
    root = os.path.join(state, 'rps_calib')
    ns = namespace.strip('/')
    return os.path.join(root, 'namespaces', *ns.split('/')) if ns else root
