"""Benchmarks of vompc-edu: one robot's control step, scaling, closed loop and accuracy.

Run `python benchmarks/bench_step.py --quick` for the headline summary (under a minute),
or without `--quick` for the full tables of `docs/benchmarks.md`.
"""
