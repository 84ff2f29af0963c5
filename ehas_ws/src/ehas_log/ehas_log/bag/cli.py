"""Shared command-line helpers of the bag tools."""
import argparse

from .writer import MAX_CHUNK_SIZE, MIN_CHUNK_SIZE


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


def chunk_size_argument(text):
    """argparse type of ``--chunk-size``: integer bytes within the writer's limits."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if not MIN_CHUNK_SIZE <= value <= MAX_CHUNK_SIZE:
        raise argparse.ArgumentTypeError(f'--chunk-size {text!r} is not allowed; use an integer '
                                         f'number of bytes in [{MIN_CHUNK_SIZE}, {MAX_CHUNK_SIZE}]')
    return value
