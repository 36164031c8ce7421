"""The suite's QoS profiles (``rps_calib.nodes.qos``), without DDS: what each promises, and
that the bag format's profiles of the same name convert to them."""
from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy

from rps_calib.io import bag
from rps_calib.nodes import qos


def _policies(profile):
    return (profile.reliability, profile.durability, profile.history, profile.depth)


def test_each_profile_is_what_its_topics_need():
    R, K = ReliabilityPolicy.RELIABLE, HistoryPolicy.KEEP_LAST
    V, T = DurabilityPolicy.VOLATILE, DurabilityPolicy.TRANSIENT_LOCAL
    assert _policies(qos.LATCHED) == (R, T, K, 1)
    assert _policies(qos.RELIABLE) == (R, V, K, 100)
    assert _policies(qos.RECORDS) == (R, V, K, 1000)
    assert _policies(qos.reliable(10000)) == (R, V, K, 10000)
    assert qos.SENSOR.reliability == ReliabilityPolicy.BEST_EFFORT
    assert _policies(qos.request(True, True)) == (R, T, K, qos.DEFAULT_DEPTH)
    assert _policies(qos.request(False, False))[:2] == (ReliabilityPolicy.BEST_EFFORT, V)


def test_the_bag_format_profiles_convert_to_the_same_policies():
    for recorded, live in ((bag.LATCHED, qos.LATCHED), (bag.SENSOR_DATA, qos.SENSOR)):
        assert _policies(qos.to_rclpy_qos(recorded)) == _policies(live)
        back = qos.from_rclpy_qos(live)
        assert (back.reliability, back.durability, back.history, back.depth) == (
            recorded.reliability, recorded.durability, recorded.history, recorded.depth)
