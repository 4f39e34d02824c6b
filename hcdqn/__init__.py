"""hcdqn: SVO-shaped DQN driving decisions at pedestrian crossings, on highway-env and SUMO."""

from hcdqn.registration import register_envs

__version__ = "0.1.0"

register_envs()
