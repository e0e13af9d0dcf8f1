"""Benchmarks of rgocp: scripts that print tables with ratios against baselines run alongside."""
