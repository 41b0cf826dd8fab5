"""Status levels of the ROS-free cores, the values diagnostic_msgs/DiagnosticStatus uses."""

OK, WARN, ERROR = 0, 1, 2
LEVEL_NAMES = {OK: 'OK', WARN: 'WARN', ERROR: 'ERROR'}


def level_of(value) -> int:
    """A DiagnosticStatus level as an int (rclpy gives the octet field as bytes)."""
    return value[0] if isinstance(value, (bytes, bytearray)) else int(value)
