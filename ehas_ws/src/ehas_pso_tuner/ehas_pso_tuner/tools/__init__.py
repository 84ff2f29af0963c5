"""Command-line tools for machines without the ros2 CLI: ``param`` and ``topic_echo``."""
