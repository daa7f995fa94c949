"""Evaluation: the paper's protocol, tables and plots."""
