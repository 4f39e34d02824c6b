"""A traced copy of a Q-network acts as the network does, and greedy episodes shared out over
processes are the episodes one env in this process gives."""

import functools

import numpy as np
import pandas as pd
import pytest
import torch

import hcdqn  # noqa: F401
from hcdqn.agents.dqn import DQNConfig, make_q_network
from hcdqn.agents.inference import GreedyQ, traced_copy
from hcdqn.agents.pedestrian_encoders import ENCODERS
from hcdqn.experiment import env_config, make_env, play_episodes
from hcdqn.experiment.parallel_play import ParallelPlayer


def observations(env_id: str, n: int, config: dict | None = None) -> np.ndarray:
    """`n` observations of real episodes (random actions), pedestrians in view and not."""
    env, rows = make_env(env_id, env_config(env_id, config or {}, 45.0)), []
    obs, _ = env.reset(seed=3)
    while len(rows) < n:
        rows.append(obs)
        obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            obs, _ = env.reset(seed=len(rows))
    env.close()
    return np.stack(rows)


@pytest.mark.parametrize("pedestrians", [1, None])  # K = 1, and the default
@pytest.mark.parametrize("encoder", ENCODERS)
@pytest.mark.parametrize("dueling", [False, True])
def test_traced_copy_gives_the_networks_q_values_bit_for_bit(encoder, dueling, pedestrians):
    torch.manual_seed(0)
    config = {"observation": {"pedestrians": pedestrians}} if pedestrians else {}
    obs = torch.as_tensor(observations("crosswalk-v0", 200, config))
    assert obs[:, 9].any() and not obs[:, 9].all()  # rows with the nearest pedestrian in view and without
    net = make_q_network(obs.shape[1], 6, DQNConfig(encoder=encoder, dueling=dueling))
    net.train()
    traced = traced_copy(net, obs.shape[1])
    assert net.training  # the original is left as it was
    with torch.no_grad():
        for n in [*range(1, 17), 100, 200]:  # every batch lockstep play gives, and larger ones
            for start in (0, 50):
                rows = obs[start:start + n]
                assert torch.equal(traced(rows), net(rows)), f"{encoder}, dueling {dueling}: {len(rows)} rows"
        next(net.parameters()).add_(1.0)
        assert not torch.equal(traced(obs), net(obs))  # a copy: later updates do not reach it


def test_greedy_q_acts_on_one_observation_or_a_batch():
    obs = observations("crosswalk-v0", 8)
    net = make_q_network(obs.shape[1], 6, DQNConfig())
    greedy = GreedyQ(net, obs.shape[1])
    with torch.no_grad():
        expected = net(torch.as_tensor(obs)).argmax(dim=1).numpy()
    assert isinstance(greedy.act(obs[0]), int) and greedy.act(obs[0]) == expected[0]
    np.testing.assert_array_equal(greedy.act(obs), expected)


@pytest.mark.parametrize("env_id", ["crosswalk-v0", "sumo-crosswalk-v0"])
def test_parallel_player_plays_the_episodes_of_one_env_here(env_id):
    torch.manual_seed(1)
    config = env_config(env_id, {}, 45.0)
    env = make_env(env_id, config)
    greedy = GreedyQ(make_q_network(env.observation_space.shape[0], env.action_space.n, DQNConfig()), env.observation_space.shape[0])
    here = play_episodes(lambda _, obs: greedy.act(obs), [env], 5, 3_000_000)
    env.close()
    player = ParallelPlayer(functools.partial(make_env, env_id, config), workers=2)
    try:
        shared = player.play(greedy.net, 5, 3_000_000)
        again = player.play(greedy.net, 5, 3_000_000)  # the workers' envs, reused
    finally:
        player.close()
    assert len({repr(sorted(m.items())) for m in here}) == 5  # five different episodes, so their order is checked
    pd.testing.assert_frame_equal(pd.DataFrame(shared), pd.DataFrame(here))
    pd.testing.assert_frame_equal(pd.DataFrame(again), pd.DataFrame(here))


@pytest.mark.parametrize("name", ["dqn", "pqn", "dqn-svo"])
def test_an_agent_kind_validates_and_evaluates_with_its_agents_greedy_actions(name):
    from hcdqn.experiment.kinds import agent_kind

    kind = agent_kind(name)
    env = make_env("crosswalk-v0", env_config("crosswalk-v0", {}, 45.0))
    agent = kind.agent_class(env.observation_space, env.action_space, kind.config_class())
    env.close()
    obs = observations("crosswalk-v0", 64)
    actor = kind.policy_in(agent, {})
    assert (actor is agent) == (name == "dqn-svo")  # dqn-svo's network takes the angle as well
    if name != "dqn-svo":  # a traced copy of its network, acting as the agent does
        np.testing.assert_array_equal(kind.act(actor, obs, np.full(len(obs), 45.0)), agent.act(obs))


def test_a_parallel_player_whose_env_cannot_be_built_raises_its_error():
    from hcdqn.errors import ConfigError

    env = make_env("crosswalk-v0", env_config("crosswalk-v0", {}, 45.0))
    greedy = GreedyQ(make_q_network(env.observation_space.shape[0], env.action_space.n, DQNConfig()), env.observation_space.shape[0])
    env.close()
    player = ParallelPlayer(functools.partial(make_env, "crosswalk-v0", {"road": {"length_m": -5.0}}), workers=1)
    try:
        with pytest.raises(ConfigError, match="road.length_m"):
            player.play(greedy.net, 2, 0)
    finally:
        player.close()
