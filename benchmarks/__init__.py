"""Benchmarks (not tests): env speed, training speed, agents against peers."""
