"""bipgait_ros: globally optimised sagittal gait cycles for the BIP biped.

Layers, dependencies pointing one way (see docs/ARCHITECTURE.md):
``model`` (physics) <- ``gait`` (the paper's parametric optimisation) <- ``export``
(files, bags) <- ``cli`` and ``ros`` (thin layers). Nothing below ``ros`` imports rclpy.
"""
