"""What the controller's action modules share: one motion goal at a time on one node.

:class:`ControllerActions` is the base of :mod:`~rps_calib.nodes.focus_action`,
:mod:`~rps_calib.nodes.campaign_action` and :mod:`~rps_calib.nodes.quality_actions`:
their action servers run on the :class:`~rps_calib.nodes.controller.ControllerNode` under
its single-goal policy (a goal while another motion goal runs is rejected; cancel is
honoured between driver motions), and a goal ends through the node's ``_end``.
"""
from rps_calib.nodes.common import serve_action


class ControllerActions:
    """Action servers on a controller node ``node`` (see the module docstring).

    Parameters
    ----------
    node : ControllerNode
    """

    def __init__(self, node):
        self.node = node

    @property
    def context(self):
        """The node's context (for :func:`~rps_calib.nodes.common.quiet_on_shutdown`)."""
        return self.node.context

    def get_logger(self):
        """The node's logger."""
        return self.node.get_logger()

    def serve(self, action_type, name, execute, callback_group):
        """An action server of ``action_type`` on ``name`` running ``execute`` under the
        node's single-goal policy (:func:`~rps_calib.nodes.common.serve_action`: whatever
        ``execute`` raises, the goal ends with a failure code and the reason)."""
        node = self.node
        return serve_action(node, action_type, name, execute, node.single_goal,
                            goal_callback=node.goal_callback,
                            cancel_callback=node.cancel_callback,
                            callback_group=callback_group)
