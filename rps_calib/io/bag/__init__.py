"""rosbag2-compatible MCAP bags (ROS 2 Jazzy, storage ``mcap``), without ROS.

- :class:`BagWriter` writes a bag directory ``NAME/`` (``NAME_0.mcap`` and a
  version-9 ``metadata.yaml``) from serialized CDR messages.
- :class:`BagReader` reads and checks one; :func:`read_measurements` returns
  its measurement records as a
  :class:`~rps_calib.calibration.campaign.measurements.MeasurementSet`.
- :func:`recover_bag` rebuilds a bag from a recording killed before it closed.
- :func:`bag_info` / :func:`format_info` summarise a bag; :func:`export_csv`
  writes its records as a measurement-set CSV.
"""
from rps_calib.io.bag.campaign import (export_csv, measurement_messages,
                                       measurement_set_from_messages, read_measurements)
from rps_calib.io.bag.errors import BagError, DefinitionNotFoundError
from rps_calib.io.bag.info import bag_info, format_info
from rps_calib.io.bag.metadata import TopicInfo
from rps_calib.io.bag.qos import DEFAULT, LATCHED, SENSOR_DATA, QosProfile
from rps_calib.io.bag.reader import BagMessage, BagReader, is_bag_dir
from rps_calib.io.bag.recover import RecoveryReport, recover_bag
from rps_calib.io.bag.writer import BagWriter

__all__ = [
    'BagError', 'BagMessage', 'BagReader', 'BagWriter', 'DEFAULT', 'DefinitionNotFoundError',
    'LATCHED', 'QosProfile', 'RecoveryReport', 'SENSOR_DATA', 'TopicInfo', 'bag_info',
    'export_csv', 'format_info', 'is_bag_dir', 'measurement_messages',
    'measurement_set_from_messages', 'read_measurements', 'recover_bag',
]
