"""The elbow as ROS tools see it: its URDF (``urdf``), the parts drawn (``scene``), and
the marker node (``visualizer_node``)."""
