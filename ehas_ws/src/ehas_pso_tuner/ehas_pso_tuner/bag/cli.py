"""Shared command-line helpers of the bag tools."""


def split_ros_args(argv):
    """Split ``argv`` at ``--ros-args``: ``(tool arguments, ROS arguments)``.

    rclpy's ``remove_ros_args`` also strips bare ``old:=new`` words (deprecated ROS remaps), which
    would eat ``--remap`` values, so only an explicit ``--ros-args`` section goes to rclpy.
    """
    argv = list(argv)
    if '--ros-args' in argv:
        index = argv.index('--ros-args')
        return argv[:index], argv[index:]
    return argv, []
