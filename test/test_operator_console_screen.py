"""The operator console's screen (no ROS graph): a home is shown as the home of its plane,
not as a pose (issue 22, item 7: the home mark read "Pose 1 of 2")."""
import io
from types import SimpleNamespace

from rps_calib.nodes.operator_console import Console


def _screen(**goal):
    out = io.StringIO()
    Console(out).draw(SimpleNamespace(**goal), (1.5, -2.0))
    return out.getvalue()


def test_a_home_mark_is_shown_as_the_home_of_its_plane():
    screen = _screen(plane_z=1.215, pose_index=3, pose_count=8, mark=True)
    assert 'Home of plane 1215 mm   (before pose 4 of 8)' in screen
    assert 'HOME: mark the touch point' in screen
    assert 'Pose 4 of 8' not in screen


def test_a_pose_is_shown_with_its_number():
    screen = _screen(plane_z=1.015, pose_index=0, pose_count=2, mark=False)
    assert 'Pose 1 of 2   plane 1015 mm' in screen and 'MEASURE: jog the table' in screen
    assert 'x    +1.5000 mm   y    -2.0000 mm' in screen
