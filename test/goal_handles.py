"""A stand-in for rclpy's ``ServerGoalHandle``, for calling execute callbacks without DDS."""


class FakeGoalHandle:
    """Holds the goal ``request`` and records how the callback ended the goal (``state``)."""

    def __init__(self, request):
        self.request = request
        self.state = None
        self.is_cancel_requested = False
        self.feedback = []

    def abort(self):
        self.state = 'aborted'

    def succeed(self):
        self.state = 'succeeded'

    def canceled(self):
        self.state = 'canceled'

    def publish_feedback(self, feedback):
        self.feedback.append(feedback)
