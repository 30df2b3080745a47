"""swg_actuator: a strain-wave gear actuator simulated inside a ROS 2 servo loop.

The physics and analysis core (``model``, ``control``, ``analysis``, ``bag``)
imports no ROS module; ``nodes`` wires it to rclpy and ``cli`` to the shell.
"""

__version__ = '0.1.0'
