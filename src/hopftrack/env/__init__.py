"""The environment: batched MuJoCo physics, observations, rewards, episodes, mirror maps.

Importing this package (``import hopftrack`` does) registers the Gymnasium id
``hopftrack/Go1Speed-v0`` (:mod:`hopftrack.env.gym_env`; single env via ``gymnasium.make``,
vector env via ``gymnasium.make_vec``). The registration needs only the entry-point strings, so
it does not import the environment (nor MuJoCo) itself.

``max_episode_steps`` in the spec is ``EPISODE_STEPS`` = 1000, the env's default episode length
(tests/test_gym_interop.py checks the two agree). ``gymnasium.make`` therefore wraps the env in
``TimeLimit(1000)``, which truncates on the same step as the env's own truncation: it changes
nothing (tested). ``gymnasium.make_vec`` passes that 1000 to the vector env as
``max_episode_steps``, which the vector env ignores in favour of its configured length.
"""

ENV_ID = "hopftrack/Go1Speed-v0"
#: The registered ``max_episode_steps``: EnvConfig's default episode length (10 s at 100 Hz).
EPISODE_STEPS = 1000


def register() -> None:
    """Registers ``hopftrack/Go1Speed-v0`` (single and vector entry points), once: calling it
    again (or importing hopftrack twice) neither re-registers nor warns."""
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
        max_episode_steps=EPISODE_STEPS,
    )


register()
