"""Benchmarks (``clothcap bench``): seconds per frame, throughput and memory, medians, over
the stages' and the store's public API."""
