"""The vector env a training run flies, by course name: the one place both backends build it from.

``course == PROCGEN`` ("procgen") gives :class:`~scannav.env.procgen_env.ProcgenVectorEnv` (generated
courses, configured by a :class:`~scannav.env.procgen_env.ProcgenEnvConfig`); any other name or YAML path
gives :class:`~scannav.env.vector_env.ScanNavVectorEnv` on that course.
"""

from __future__ import annotations

PROCGEN = "procgen"
"""The ``course`` name of a run on generated courses."""


def make_vector_env(course: str, env_cfg, num_envs: int, procgen=None):
    """The native vector env of ``num_envs`` envs on ``course`` (see module doc)."""
    if course == PROCGEN:
        from .procgen_env import ProcgenVectorEnv

        return ProcgenVectorEnv(num_envs, config=env_cfg, procgen=procgen)
    from .vector_env import ScanNavVectorEnv

    return ScanNavVectorEnv(course, num_envs=num_envs, config=env_cfg)
