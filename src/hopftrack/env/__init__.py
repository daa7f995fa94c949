"""The environment: batched MuJoCo physics, observations, rewards, episodes, mirror maps."""
