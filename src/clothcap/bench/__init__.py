"""Benchmarks (``clothcap bench``): seconds per frame, throughput and memory, medians, over
the stages' and the store's public API. Time and memory are reported, never asserted in
tests.

Each benchmark prepares its synthetic captures once under a cache folder (default
``.cache/bench``; ``clothcap.bench.scenes.prepare_scene``), then times the stage frame by
frame and reports medians:

- ``acquire``: ``bench_acquire``, detection + correspondence + reconstruction, one core
- ``mesh``: ``bench_mesh``, meshing, hole filling and smoothing
- ``long``: ``bench_long``, throughput and peak memory of a long pants-scale capture
"""
