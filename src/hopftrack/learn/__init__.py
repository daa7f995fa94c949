"""The learner: PPO (rsl_rl) with the shaping reward and the mirror-symmetry loss."""
