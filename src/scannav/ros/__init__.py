"""ROS 1 adapter: the policy node (``scannav ros node``), the embedded world as a node (``scannav ros sim``)
and learning after deployment (:mod:`scannav.ros.online`); docs/ros.md.

Importing this package needs no ROS: only :mod:`scannav.ros.node`, :mod:`scannav.ros.sim_node` and
:mod:`scannav.ros.msgs` import rospy and the message packages.
"""

INSTALL_HINT = "ROS 1 is not importable from this Python; run: bash scripts/install_ros.sh .venv"


def ros_available() -> bool:
    """True if rospy and the message packages the nodes use can be imported."""
    try:
        import diagnostic_msgs.msg  # noqa: F401
        import geometry_msgs.msg  # noqa: F401
        import nav_msgs.msg  # noqa: F401
        import rospy  # noqa: F401
        import sensor_msgs.msg  # noqa: F401
        import tf2_msgs.msg  # noqa: F401
        import trajectory_msgs.msg  # noqa: F401
    except ImportError:
        return False
    return True
