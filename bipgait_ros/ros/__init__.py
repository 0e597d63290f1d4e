"""The ROS 2 layer: the ``bipgait`` node and its client. Thin: it calls the library.

Importing this package does not import rclpy; its modules do.
"""
