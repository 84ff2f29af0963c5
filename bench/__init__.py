"""Benchmarks run by scripts/bench.sh that are not part of any package."""
