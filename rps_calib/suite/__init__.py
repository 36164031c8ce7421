"""The node suite as operating-system processes (``rps-calib up``, the demo, the tests)."""
