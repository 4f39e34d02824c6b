"""Gymnasium registration. Entry points are strings, so importing hcdqn imports no simulator."""

from __future__ import annotations

from gymnasium.envs.registration import load_env_creator, register, registry

ENV_IDS = {
    "crosswalk-v0": "hcdqn.backends.highway_crosswalk:CrosswalkEnv",
    "sumo-crosswalk-v0": "hcdqn.backends.sumo_env:SumoCrosswalkEnv",
    "sumo-intersection-v0": "hcdqn.backends.sumo_env:SumoIntersectionEnv",
}
BACKENDS = {"crosswalk-v0": "highway", "sumo-crosswalk-v0": "sumo", "sumo-intersection-v0": "sumo"}


def register_envs() -> None:
    for env_id, entry_point in ENV_IDS.items():
        if env_id not in registry:
            register(id=env_id, entry_point=entry_point)


def env_class(env_id: str):
    """The class of a registered hcdqn env (imports its backend), a ``hcdqn.task.CrossingEnv``."""
    return load_env_creator(ENV_IDS[env_id])
