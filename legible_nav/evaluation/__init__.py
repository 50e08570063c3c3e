"""Evaluation: metrics, batch experiments, figures, the reference planner, the benchmark."""
