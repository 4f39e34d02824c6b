"""Video of episodes through gymnasium's RecordVideo (needs the video extra: moviepy)."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym

from hcdqn.errors import ConfigError, require_extra


def record_video(env: gym.Env, folder: str | Path, episodes: int = 1, name_prefix: str = "hcdqn") -> gym.Env:
    """Wrap an env made with ``render_mode="rgb_array"`` to save its first `episodes` episodes as MP4."""
    require_extra("moviepy", "video")
    if env.render_mode != "rgb_array":
        raise ConfigError(f"render_mode = {env.render_mode!r} is invalid for video; allowed: 'rgb_array' (crosswalk-v0)")
    return gym.wrappers.RecordVideo(env, str(folder), episode_trigger=lambda i: i < episodes, name_prefix=name_prefix)
