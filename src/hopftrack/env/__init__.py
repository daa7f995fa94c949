"""The environment: batched MuJoCo physics, observations, rewards, episodes, mirror maps.

Importing this package registers the Gymnasium id ``hopftrack/Go1Speed-v0``
(:mod:`hopftrack.env.gym_env`; single env via ``gymnasium.make``, vector env via
``gymnasium.make_vec``). The registration needs only the entry-point strings, so it does not
import the environment itself.
"""

ENV_ID = "hopftrack/Go1Speed-v0"


def register() -> None:
    """Registers ``hopftrack/Go1Speed-v0`` (single and vector entry points), once."""
    try:
        import gymnasium
    except ImportError:  # pragma: no cover - gymnasium is a dependency
        return
    if ENV_ID in gymnasium.registry:
        return
    gymnasium.register(
        id=ENV_ID,
        entry_point="hopftrack.env.gym_env:Go1SpeedEnv",
        vector_entry_point="hopftrack.env.gym_env:Go1SpeedVectorEnv",
        max_episode_steps=None,  # the env truncates after EnvConfig.episode_length itself
    )


register()
