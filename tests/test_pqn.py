"""PQN: lambda-returns, the learning phase, the chain it must learn, checkpoints and the agent kind."""

import numpy as np
import pandas as pd
import pytest
import torch
import torch.nn.functional as F

from hcdqn.agents.dqn import DQNAgent, make_vector_env
from hcdqn.agents.pqn import PQNAgent, PQNConfig, Rollout, lambda_returns, train
from hcdqn.engines import run_experiment
from hcdqn.errors import ConfigError
from hcdqn.experiment import ExperimentSpec
from helpers import cell_dir
from test_agents import FLAT, Chain, greedy_moves_to_the_end


def chain_config(**overrides) -> PQNConfig:
    values = dict(total_steps=4000, num_envs=4, rollout_steps=16, hidden_sizes=(32,), learning_rate=2e-3, gamma=0.9,
                  exploration_fraction=0.5, seed=1)  # fmt: skip
    return PQNConfig(**(values | FLAT | overrides))


def written_out(rewards, terminated, done, next_value, gamma, lam):
    """Lambda-returns by their definition, one env at a time: G_t = r_t + gamma (1 - term_t) B_t with
    B_t = V(s'_t) at an episode end or the rollout's last step, else (1 - lam) V(s'_t) + lam G_{t+1}."""
    steps, envs = rewards.shape
    out = np.zeros((steps, envs))
    for e in range(envs):
        for t in reversed(range(steps)):
            if done[t, e] or t == steps - 1:
                bootstrap = next_value[t, e]
            else:
                bootstrap = (1 - lam) * next_value[t, e] + lam * out[t + 1, e]
            out[t, e] = rewards[t, e] + gamma * (1 - terminated[t, e]) * bootstrap
    return out


@pytest.mark.parametrize("lam", [0.0, 0.65, 1.0])
def test_lambda_returns_match_their_definition_across_episode_ends(lam):
    rng = np.random.default_rng(0)
    rewards, next_value = rng.normal(size=(7, 3)), rng.normal(size=(7, 3))
    done = np.zeros((7, 3), dtype=bool)
    done[2, 0] = done[4, 1] = done[6, 2] = True
    terminated = np.zeros((7, 3))
    terminated[2, 0] = 1.0  # env 1's episode is truncated at step 4: it bootstraps from its final observation
    got = lambda_returns(*(torch.as_tensor(a) for a in (rewards, terminated, done, next_value)), 0.9, lam)
    assert np.allclose(got.numpy(), written_out(rewards, terminated, done, next_value, 0.9, lam))
    if lam == 0.0:  # one-step Q-learning targets
        assert np.allclose(got.numpy(), rewards + 0.9 * (1 - terminated) * next_value)


def test_a_learning_phase_is_adam_on_the_squared_error_to_the_lambda_returns():
    cfg = chain_config(epochs=1, minibatches=1, max_grad_norm=1e9)
    agent = PQNAgent(Chain().observation_space, Chain().action_space, cfg)
    rollout = Rollout(3, 2, 6)
    rollout.obs[:] = np.eye(6, dtype=np.float32)[:6].reshape(3, 2, 6)
    rollout.next_obs[:] = np.roll(rollout.obs, 1, axis=2)
    rollout.actions[:] = [[1, 0], [0, 1], [1, 1]]
    rollout.rewards[:] = [[1.0, -0.5], [0.0, 2.0], [0.5, 0.5]]
    rollout.done[1, 0] = True
    rollout.terminated[1, 0] = 1.0
    reference = PQNAgent(Chain().observation_space, Chain().action_space, cfg)  # the same seed: the same weights
    optimizer = torch.optim.Adam(reference.q.parameters(), lr=cfg.learning_rate)
    with torch.no_grad():
        next_value = reference.q(torch.as_tensor(rollout.next_obs).flatten(0, 1)).amax(1).view(3, 2)
    targets = torch.as_tensor(written_out(rollout.rewards, rollout.terminated, rollout.done, next_value.numpy(), cfg.gamma,
                                          cfg.td_lambda), dtype=torch.float32).flatten()  # fmt: skip
    obs, actions = torch.as_tensor(rollout.obs).flatten(0, 1), torch.as_tensor(rollout.actions).flatten()
    order = torch.as_tensor(np.random.default_rng(cfg.seed).permutation(6))  # the agent's generator, as seeded
    loss = F.mse_loss(reference.q(obs[order]).gather(1, actions[order].unsqueeze(1)).squeeze(1), targets[order])
    loss.backward()
    optimizer.step()
    got_loss, _ = agent.learn(rollout)
    assert got_loss == pytest.approx(loss.item(), rel=1e-5) and agent.updates == 1
    assert all(torch.allclose(a, b, atol=1e-6) for a, b in zip(agent.q.parameters(), reference.q.parameters()))


def test_validation_counts_every_learning_phase_and_ends_on_the_last():
    seen = []
    cfg = chain_config(total_steps=128)
    train(make_vector_env([Chain] * 4), cfg, validate=lambda a, n: seen.append((a.updates, n)) or 0.0, validation_interval=64)
    # at steps 64 and 128 (the ends of rollouts, before their updates), then the final network; from
    # the second on, each plays the network and the best one so far on the same episode set
    phase = cfg.epochs * cfg.minibatches  # the updates of one learning phase
    assert seen == [(0, 0), (phase, 1), (phase, 1), (2 * phase, 2), (2 * phase, 2)]


def test_pqn_learns_a_short_chain_without_a_buffer_or_a_target():
    cfg = chain_config()
    agent = train(make_vector_env([Chain] * 4), cfg)
    assert greedy_moves_to_the_end(agent) == 5
    assert agent.buffer is None and agent.target is None
    assert agent.step >= 4000 and agent.updates == (agent.step // (4 * 16)) * cfg.epochs * cfg.minibatches  # rollouts x epochs x minibatches


def test_the_same_seed_gives_the_same_network_and_a_checkpoint_resumes_it(tmp_path):
    cfg = chain_config(total_steps=640)
    first = train(make_vector_env([Chain] * 4), cfg, checkpoint_path=tmp_path / "p.pt", checkpoint_interval=256)
    again = train(make_vector_env([Chain] * 4), cfg)
    assert all(torch.equal(a, b) for a, b in zip(first.q.state_dict().values(), again.q.state_dict().values()))
    loaded = PQNAgent.load(tmp_path / "p.pt")
    assert loaded.step == first.step and loaded.updates == first.updates and loaded.buffer is None
    probes = np.eye(6, dtype=np.float32)
    assert np.array_equal(loaded.act(probes), first.act(probes))
    longer, updates = chain_config(total_steps=960), first.updates
    resumed = train(make_vector_env([Chain] * 4), longer, agent=loaded)
    continued = train(make_vector_env([Chain] * 4), longer, agent=first)  # in memory, uninterrupted
    assert resumed.step == 960 and resumed.updates > updates
    assert all(torch.equal(a, b) for a, b in zip(resumed.q.state_dict().values(), continued.q.state_dict().values()))
    with pytest.raises(ConfigError, match="holds a 'pqn' agent; allowed: a 'dqn' checkpoint here"):
        DQNAgent.load(tmp_path / "p.pt")


def test_config_errors_name_the_key():
    with pytest.raises(ConfigError, match=r"pqn.minibatches = 100 is invalid; allowed: at most pqn.num_envs \* pqn.rollout_steps \(64\)"):
        PQNConfig(num_envs=4, rollout_steps=16, minibatches=100)
    with pytest.raises(ConfigError, match="pqn.td_lambda"):
        PQNConfig(td_lambda=1.5)
    with pytest.raises(ConfigError, match="unknown key 'pqn.buffer_size'"):
        ExperimentSpec(agents=["pqn"], pqn={"buffer_size": 10})


def test_pqn_is_an_agent_kind_of_experiments_on_both_backends(tmp_path):
    pqn = {"num_envs": 2, "rollout_steps": 16, "hidden_sizes": [16]}
    spec = ExperimentSpec(envs=["crosswalk-v0", "sumo-crosswalk-v0"], agents=["pqn"], svo=[45.0], train_steps=512,
                          eval_episodes=2, validation_episodes=2, validation_interval=256, pqn=pqn)  # fmt: skip
    run_experiment(spec, tmp_path / "run", show_progress=False)
    rows = pd.read_csv(tmp_path / "run" / "episodes.csv")
    assert sorted(set(rows["env_id"])) == ["crosswalk-v0", "sumo-crosswalk-v0"] and set(rows["agent"]) == {"pqn"}
    folder = cell_dir(tmp_path / "run", "crosswalk-v0__pqn__svo45__seed0")
    info = pd.read_json(folder / "run.json", typ="series")
    assert info["pqn"]["num_envs"] == 2 and "dqn" not in info
    # validated at 256 steps and after the last learning phase (its step, 512, ends a rollout)
    assert len(info["best_validation_score"]) == 1 and (folder / "agent_best.pt").exists()
    training = pd.read_csv(folder / "training.csv")
    assert len(training) >= 2 and training["step"].max() <= 512  # episodes of up to 200 steps, on 2 envs


def test_validation_episodes_on_several_envs_are_the_episodes_one_env_plays_in_order():
    from hcdqn.agents.rules import YieldPolicy
    from hcdqn.experiment import env_config, make_env, play_episodes, run_episode
    from hcdqn.scenario import resolve_config

    config = env_config("crosswalk-v0", {}, 45.0)
    rule = YieldPolicy(resolve_config(config))
    one = make_env("crosswalk-v0", config)
    alone = [run_episode(one, rule, 500 + i) for i in range(7)]
    envs = [make_env("crosswalk-v0", config) for _ in range(3)]
    calls = []

    def act(playing, obs):
        calls.append(list(playing))
        return [rule.act(o) for o in obs]

    together = play_episodes(act, envs, 7, seed_base=500)
    assert together == alone
    assert calls[0] == [0, 1, 2] and max(len(c) for c in calls) == 3  # three envs at once, episode indices passed
    assert sorted({i for c in calls for i in c}) == list(range(7))
    assert play_episodes(act, envs, 2, seed_base=500) == alone[:2]  # fewer episodes than envs
