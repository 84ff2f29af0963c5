"""MCAP logs in rosbag2's ros2 profile: writer, reader, and the record/replay/info/plot tools."""
from .errors import (BagDamagedError, BagError, BagFormatError, BagSchemaError,  # noqa: F401
                     BagTopicError)
from .reader import BagMessage, BagReader, TopicInfo  # noqa: F401
from .writer import DEFAULT_CHUNK_SIZE, BagWriter  # noqa: F401
