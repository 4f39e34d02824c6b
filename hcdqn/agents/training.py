"""What every trainer shares: the log of a finished training episode, which its
``on_episode`` callback receives, the validation callback's type and the linear exploration schedule."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any


@dataclass
class EpisodeLog:
    step: int  # env steps so far, when the episode ended
    episode: int
    ret: float  # its (SVO-mixed) return; dqn-svo: at the angle it was played at
    collision: int
    length: int  # policy steps
    epsilon: float
    loss: float  # mean TD loss since the last episode ended (NaN for tabular agents)
    q_mean: float  # mean Q of the taken actions since then (NaN for tabular agents)
    metrics: dict = field(default_factory=dict)  # the episode's metrics (``hcdqn.metrics``)
    svo_deg: float | None = None  # the angle it was played at, where the agent chose one (dqn-svo); else the env's
    env_index: int = 0  # the trainer's vector env it ran in


OnEpisode = Callable[[EpisodeLog], None]
# validate(agent, episode set): the agent's greedy score on validation episodes, a number or a tuple
# compared element by element; episode set n names the episodes (the same n: the same episodes)
Validate = Callable[[Any, int], "float | tuple"]


def linear_epsilon(start: float, end: float, fraction: float, total_steps: int, step: int) -> float:
    """From `start` to `end` over the first `fraction` of `total_steps`, then `end`."""
    span = max(1.0, fraction * total_steps)
    return start + min(1.0, step / span) * (end - start)
