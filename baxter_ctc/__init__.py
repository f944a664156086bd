"""baxter_ctc: trajectory tracking for constrained redundant manipulators (Baxter, ROS 2 Jazzy).

The package splits into a plain-Python core (kinematics, constraints, manipulability, trajectories,
methods, metrics, sim) with no ROS imports, and thin ROS 2 adapters under ``baxter_ctc.nodes``.
"""

__version__ = "0.1.0"
