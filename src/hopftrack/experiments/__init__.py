"""Experiments built on the learner and the evaluation: the four-method ablation on Ray."""
