"""scannav: SCAN, a self-trained controller for autonomous navigation (deep RL on RGB-D), with an embedded simulator.

Importing the package registers the Gymnasium ids ``ScanNav-Static-v0``,
``ScanNav-Dynamic-v0``, ``ScanNav-Unknown-v0``, ``ScanNav-Tiny-v0``,
``ScanNav-Corridor-v0`` and ``ScanNav-Slalom-v0`` (:data:`COURSE_IDS`), and
``ScanNav-Procgen-v0`` (a new generated course every episode, :mod:`scannav.env.procgen_env`);
``gymnasium.make_vec(id, num_envs)`` builds the native batched vector env.

Layout: ``world/`` → ``sensors/`` → ``perception/`` → ``env/`` → ``agent/`` →
``eval/`` is the library, ``ros/`` adapts it to ROS 1, ``reproduce/`` is the
train → watch → ship → ablate → report → demo pipeline and ``cli/`` the
``scannav`` command; the modules at this level are used across them.
"""

__version__ = "0.1.0"

COURSE_IDS = {
    "ScanNav-Static-v0": "static",
    "ScanNav-Dynamic-v0": "dynamic",
    "ScanNav-Unknown-v0": "unknown",
    "ScanNav-Tiny-v0": "tiny",
    "ScanNav-Corridor-v0": "corridor",
    "ScanNav-Slalom-v0": "slalom",
}
"""Registered Gymnasium ids and the shipped course each one flies."""


def _register() -> None:
    import gymnasium

    for env_id, course in COURSE_IDS.items():
        if env_id in gymnasium.registry:
            continue
        gymnasium.register(
            id=env_id,
            entry_point="scannav.env.scan_env:ScanNavEnv",
            vector_entry_point="scannav.env.vector_env:ScanNavVectorEnv",
            kwargs={"course": course},
            disable_env_checker=False,
        )
    if PROCGEN_ID not in gymnasium.registry:
        gymnasium.register(id=PROCGEN_ID, entry_point="scannav.env.procgen_env:ProcgenEnv",
                           vector_entry_point="scannav.env.procgen_env:ProcgenVectorEnv", disable_env_checker=False)


PROCGEN_ID = "ScanNav-Procgen-v0"
"""Gymnasium id of the env on generated courses."""

_register()
