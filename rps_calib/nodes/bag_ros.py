"""Between bags and rclpy: message classes by type name (the QoS profiles both ways are in
:mod:`rps_calib.nodes.qos`).

Shared by the ``recorder`` and ``replay`` nodes (:mod:`rps_calib.io.bag` stays free of
rclpy).
"""
import importlib

from rps_calib.io.bag import BagError
from rps_calib.io.bag.definitions import split_type_name


def message_class(type_name):
    """Import the Python message class of ``pkg/msg/Type``.

    Raises
    ------
    BagError
        If the interface package is not installed, or the type is not a ``msg`` type (an
        action's feedback message, a service request).
    """
    package, namespace, name = split_type_name(type_name)
    if namespace != 'msg':
        # An action's or service's internal type (pkg/action/Qualify_FeedbackMessage): it
        # has no .msg file, so neither its class by this name nor a bag definition exists.
        raise BagError(f'message type {type_name} is an {namespace} type, not a message with '
                       'a .msg definition: bags here hold pkg/msg types only (an action\'s '
                       'status topic is action_msgs/msg/GoalStatusArray)')
    try:
        return getattr(importlib.import_module(f'{package}.{namespace}'), name)
    except (ImportError, AttributeError):
        raise BagError(f'message type {type_name} is not installed here (build the interface '
                       'package and source env.sh)') from None
