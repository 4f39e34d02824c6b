import math

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest
import torch

import hcdqn.registration  # noqa: F401  (registers the envs)
from hcdqn.agents.dqn import DQNAgent, make_vector_env, train
from hcdqn.agents.dqn_svo import SvoDQNAgent, SvoDQNConfig, step_reward_terms
from hcdqn.agents.replay import Batch, ReplayBuffer
from hcdqn.errors import ConfigError
from hcdqn.svo import svo_mix
from helpers import cell_dir, run_name

FLAT = {"encoder": "mlp", "dueling": False}  # a plain MLP: for observations that are not hcdqn's layout


def crosswalk(angle_deg: float) -> gym.Env:
    return gym.make("crosswalk-v0", config={"svo": {"angle_deg": angle_deg}})


def td_target(agent: SvoDQNAgent, batch: Batch) -> torch.Tensor:
    """The double-DQN target of `batch`, written out."""
    with torch.no_grad():
        best = agent.q(batch.next_obs).argmax(1, keepdim=True)
        return batch.rewards + agent.cfg.gamma * (1 - batch.terminated) * agent.target(batch.next_obs).gather(1, best).squeeze(1)


class Fork(gym.Env):
    """One decision: action 0 is best for the ego (r_ego 1), 1 for pedestrians (r_ped 1) and 2
    gives 0.6 to both, so the best action is 0 at 0 deg, 2 at 45 deg and 1 at 90 deg."""

    TERMS = [(1.0, 0.0), (0.0, 1.0), (0.6, 0.6)]
    observation_space = gym.spaces.Box(0.0, 1.0, shape=(2,), dtype=np.float32)
    action_space = gym.spaces.Discrete(3)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.ones(2, dtype=np.float32), {"r_ego": 0.0, "r_ped": 0.0}

    def step(self, action):
        r_ego, r_ped = self.TERMS[int(action)]
        metrics = {"return_ego": r_ego, "return_ped": r_ped}
        return np.ones(2, dtype=np.float32), r_ego, True, False, {"r_ego": r_ego, "r_ped": r_ped, "metrics": metrics}


@pytest.mark.slow
def test_one_network_learns_the_best_action_of_each_angle():
    cfg = SvoDQNConfig(total_steps=1500, learning_starts=100, hidden_sizes=(32,), learning_rate=3e-3, train_freq=1,
                       target_update_interval=50, exploration_fraction=0.5, svo_range_deg=[-10.0, 90.0], **FLAT)  # fmt: skip
    envs = make_vector_env([Fork])
    agent = train(envs, cfg, agent=SvoDQNAgent(envs.single_observation_space, envs.single_action_space, cfg))
    obs = np.ones(2, dtype=np.float32)
    assert [agent.at_angle(angle).act(obs) for angle in (0.0, 45.0, 90.0)] == [0, 2, 1]
    q = agent.at_angle(45.0).q_values(obs)[0]
    assert q[2] == pytest.approx(0.6 * math.sqrt(2), abs=0.1)  # the mixed reward, learned


def test_the_training_log_holds_each_episodes_return_at_the_angle_it_was_played_at():
    """An env at 0 deg, its episodes played at angles drawn from [-45, 90]: each logged return is the
    episode's return at the angle it was played at, not the env's return at 0 deg."""
    acted = []

    class Recording(SvoDQNAgent):
        def q_values(self, obs):
            acted.append(float(self.angles_deg[0]))  # one env: its episode's angle
            return super().q_values(obs)

    envs = make_vector_env([lambda: crosswalk(0.0)])
    cfg = SvoDQNConfig(total_steps=700, learning_starts=0, train_freq=10**6, hidden_sizes=(16,), **FLAT)  # acting, no updates
    logs = []
    try:
        train(envs, cfg, agent=Recording(envs.single_observation_space, envs.single_action_space, cfg),
              on_episode=lambda log: logs.append((log, acted[-1])))  # fmt: skip
    finally:
        envs.close()
    assert len(logs) >= 3 and len({angle for _, angle in logs}) == len(logs)
    for log, angle in logs:
        m = log.metrics
        assert log.ret == pytest.approx(svo_mix(m["return_ego"], m["return_ped"], angle), abs=1e-9)
        assert log.svo_deg == angle  # training.csv's svo_deg: the angle it was played at
        assert m["return"] == pytest.approx(m["return_ego"], abs=1e-9)  # the env's own return, at 0 deg
    assert max(abs(log.ret - log.metrics["return"]) for log, _ in logs) > 0.1


def _vector_rollout(angle_deg: float, actions: list[int]):
    envs = make_vector_env([lambda: crosswalk(angle_deg)])
    obs, _ = envs.reset(seed=[5])
    steps = []
    for action in actions:
        next_obs, reward, terminated, truncated, infos = envs.step(np.array([action]))
        done = terminated | truncated
        real_next = next_obs.copy()
        if done[0]:
            real_next[0] = infos["final_obs"][0]
        steps.append((obs, real_next, np.array([action]), reward, terminated, infos, done))
        obs = next_obs
    envs.close()
    return steps


def test_relabelled_targets_equal_the_targets_of_an_env_run_at_that_angle():
    """Transitions stored at 0 deg, relabelled at 60 deg, give the TD targets of the same
    transitions collected from an env run at 60 deg."""
    phi = 60.0
    actions = list(np.random.default_rng(0).choice([0, 3, 4, 5, 5, 5], 200))  # mostly accelerating: episodes end
    stored, reference = _vector_rollout(0.0, actions), _vector_rollout(phi, actions)
    assert any(step[6][0] for step in stored)
    cfg = SvoDQNConfig(batch_size=64, svo_range_deg=[phi, phi], hidden_sizes=(16,))
    space = crosswalk(0.0).observation_space
    agent = SvoDQNAgent(space, gym.spaces.Discrete(6), cfg)
    plain = ReplayBuffer(cfg.buffer_size, agent.obs_dim, cfg.seed)  # the same seed draws the same indices
    for (obs, nxt, act, _, term, infos, done), (ref_obs, ref_nxt, _, ref_reward, ref_term, _, _) in zip(stored, reference):
        assert np.array_equal(obs, ref_obs) and np.array_equal(nxt, ref_nxt) and np.array_equal(term, ref_term)
        agent.remember(Batch(obs, act, None, nxt, term, 1.0), infos, done)
        plain.add(ref_obs, act, ref_reward, ref_nxt, ref_term)
    relabelled = agent.sample()
    inputs, actions_t, rewards, next_inputs, _, _ = relabelled
    ref_obs, ref_actions, ref_rewards, ref_next, ref_terminated, horizon = plain.sample(cfg.batch_size)
    condition = torch.tensor([math.cos(math.radians(phi)), math.sin(math.radians(phi))]).expand(cfg.batch_size, 2)
    assert torch.equal(inputs[:, :-2], ref_obs) and torch.equal(actions_t, ref_actions)
    assert torch.allclose(inputs[:, -2:], condition) and torch.allclose(next_inputs[:, -2:], condition)
    assert torch.allclose(rewards, ref_rewards, atol=1e-5) and rewards.abs().max() > 0
    ref_inputs, ref_next_inputs = torch.cat((ref_obs, condition), 1), torch.cat((ref_next, condition), 1)
    direct = Batch(ref_inputs, ref_actions, ref_rewards, ref_next_inputs, ref_terminated, horizon)
    assert torch.allclose(td_target(agent, relabelled), td_target(agent, direct), atol=1e-5)


@pytest.mark.parametrize("ends", [0.0, 0.2])
def test_a_configured_share_of_drawn_angles_lies_on_the_range_ends(ends):
    cfg = SvoDQNConfig(hidden_sizes=(8,), svo_range_deg=[-45.0, 90.0], svo_range_ends=ends, batch_size=20_000, **FLAT)
    agent = SvoDQNAgent(Fork.observation_space, Fork.action_space, cfg)
    obs = np.ones((1, 2), dtype=np.float32)
    for _ in range(10):
        step = Batch(obs, np.zeros(1, dtype=np.int64), None, obs, np.ones(1), 1.0)
        agent.remember(step, {"r_ego": [1.0], "r_ped": [0.0]}, np.zeros(1, dtype=bool))
    agent.begin(20_000)  # an angle per episode of each of 20,000 envs
    inputs = agent.sample().obs  # an angle per sampled transition
    per_transition = np.degrees(np.arctan2(inputs[:, -1].numpy(), inputs[:, -2].numpy()))
    for angles in (agent.angles_deg, per_transition):
        low, high = np.isclose(angles, -45.0, atol=1e-4), np.isclose(angles, 90.0, atol=1e-4)
        assert low.mean() == pytest.approx(ends / 2, abs=0.01) and high.mean() == pytest.approx(ends / 2, abs=0.01)
        inside = angles[~(low | high)]
        assert inside.min() > -45.0 and inside.max() < 90.0 and inside.mean() == pytest.approx(22.5, abs=1.5)


def test_reward_terms_of_an_ended_episode_come_from_its_final_info():
    infos = {"r_ego": np.array([0.5, 0.0]), "r_ped": np.array([-0.1, 0.0]),
             "final_info": {"r_ego": np.array([0.0, -9.0]), "r_ped": np.array([0.0, -5.0])}}  # fmt: skip
    terms = step_reward_terms(infos, np.array([False, True]))
    assert terms.tolist() == [[0.5, -0.1], [-9.0, -5.0]]


def test_the_return_is_the_sum_of_the_rewards_mixed_from_its_two_terms():
    from hcdqn.agents.rules import YieldPolicy

    env = crosswalk(30.0)
    rule = YieldPolicy(env.unwrapped.config)
    obs, _ = env.reset(seed=11)
    total, done = 0.0, False
    while not done:
        obs, reward, terminated, truncated, info = env.step(rule.act(obs))
        total, done = total + reward, terminated or truncated
    metrics = info["metrics"]
    assert metrics["return_ped"] < 0 < metrics["return_ego"]
    assert metrics["return"] == svo_mix(metrics["return_ego"], metrics["return_ped"], 30.0)
    assert metrics["return"] == pytest.approx(total, abs=1e-9)  # the rewards summed, up to rounding


def test_dqn_svos_keys_are_its_own_config_section():
    with pytest.raises(ConfigError, match=r"dqn_svo.svo_range_ends = 2.0 is invalid"):
        SvoDQNConfig(svo_range_ends=2.0)
    with pytest.raises(ConfigError, match="unknown key 'dqn_svo.svo_q'"):
        SvoDQNConfig.from_dict({"svo_q": "per-term"})


def test_a_conditioned_checkpoint_loads_only_as_one(tmp_path):
    cfg = SvoDQNConfig(hidden_sizes=(8,), svo_range_deg=[0.0, 60.0], **FLAT)
    agent = SvoDQNAgent(Fork.observation_space, Fork.action_space, cfg)
    agent.save(tmp_path / "a.pt")
    loaded = SvoDQNAgent.load(tmp_path / "a.pt")
    assert loaded.q[0].in_features == 4 and loaded.cfg == cfg and isinstance(loaded.cfg, SvoDQNConfig)
    with pytest.raises(ConfigError, match="holds a 'dqn-svo' agent; allowed: a 'dqn' checkpoint"):
        DQNAgent.load(tmp_path / "a.pt")


def test_a_sweep_trains_dqn_svo_once_and_simulates_a_rule_once(tmp_path):
    from hcdqn.engines import run_experiment
    from hcdqn.experiment import ExperimentSpec, evaluate_run

    spec = ExperimentSpec(name="t", agents=["dqn-svo", "yield"], svo=[0.0, 45.0], train_steps=600, eval_episodes=4,
                          validation_episodes=2, validation_interval=300, dqn={"learning_starts": 200})  # fmt: skip
    assert [run_name(c.run_id) for c in spec.expand()] == ["crosswalk-v0__dqn-svo__seed0", "crosswalk-v0__yield__seed0"]
    run_experiment(spec, tmp_path / "run", show_progress=False)
    episodes = pd.read_csv(tmp_path / "run" / "episodes.csv")
    assert episodes.groupby(["agent", "svo_deg"]).size().to_dict() == {
        ("dqn-svo", 0.0): 4, ("dqn-svo", 45.0): 4, ("yield", 0.0): 4, ("yield", 45.0): 4
    }
    training = pd.read_csv(tmp_path / "run" / "training.csv")
    assert set(map(run_name, training["run_id"])) == {"crosswalk-v0__dqn-svo__seed0"}
    assert training["svo_deg"].between(-45.0, 90.0).all() and training["svo_deg"].nunique() == len(training)  # drawn per episode
    cell = cell_dir(tmp_path / "run", "crosswalk-v0__dqn-svo__seed0")
    assert {p.name for p in cell.glob("trajectory_*.csv")} == {"trajectory_crosswalk-v0_svo0.csv", "trajectory_crosswalk-v0_svo45.csv"}
    evaluated = evaluate_run(cell, "sumo-crosswalk-v0", 2, tmp_path / "on_sumo")  # hcdqn evaluate: every angle again
    assert evaluated.set_index("svo_deg")["n"].to_dict() == {0.0: 2, 45.0: 2}
    assert set(evaluated["agent"]) == {"dqn-svo<-crosswalk-v0"}
    # the rule's rows at 45 deg: its 0 deg episodes, return recomputed; the same as a run at 45 deg
    rule = episodes[episodes["agent"] == "yield"].set_index(["svo_deg", "episode"])
    same = [c for c in rule.columns if c not in ("return",)]
    assert rule.loc[0.0, same].equals(rule.loc[45.0, same])
    direct = ExperimentSpec(name="d", agents=["yield"], svo=[45.0], eval_episodes=4)
    run_experiment(direct, tmp_path / "direct", show_progress=False)
    at45 = pd.read_csv(tmp_path / "direct" / "episodes.csv").set_index("episode")
    assert rule.loc[45.0, "return"].equals(at45["return"])  # one SVO mix: the same numbers, not just close
    assert rule.loc[45.0, "collision"].equals(at45["collision"])


def test_an_env_without_the_two_reward_terms_is_refused_in_one_line():
    with pytest.raises(ConfigError, match=r"needs info\['r_ego'\] and info\['r_ped'\]"):
        step_reward_terms({"r_ego": np.zeros(1)}, np.zeros(1, dtype=bool))


def test_evaluating_every_angle_at_once_gives_the_episodes_of_each_angle_on_its_own(tmp_path):
    from hcdqn.experiment import EVAL_SEED_BASE, agent_kind, env_config, evaluate, make_env, run_episode

    env = make_env("crosswalk-v0", {})
    agent = SvoDQNAgent(env.observation_space, env.action_space, SvoDQNConfig(hidden_sizes=(16,), **FLAT))
    env.close()
    with torch.no_grad():  # full throttle while cos phi is large, full brake while sin phi is
        for layer in (agent.q[0], agent.q[2]):
            layer.weight.zero_(), layer.bias.zero_()
        agent.q[0].weight[0, -1] = agent.q[0].weight[1, -2] = 1.0  # hidden units: sin phi, cos phi
        agent.q[2].weight[0, 0] = agent.q[2].weight[5, 1] = 1.0  # -6 m/s^2 on sin phi, +2 m/s^2 on cos phi
    kind, angles = agent_kind("dqn-svo"), np.array([-45.0, 0.0, 90.0])
    tags = [f"crosswalk-v0_svo{angle:g}" for angle in angles]
    for folder in ("together", "alone"):
        (tmp_path / folder).mkdir()
    configs = [env_config("crosswalk-v0", {}, angle) for angle in angles]
    together = evaluate(lambda runs, obs: kind.act(agent, obs, angles[runs]), "crosswalk-v0", configs, tags, 3, cell_dir=tmp_path / "together")
    for i, (angle, results) in enumerate(zip(angles, together)):
        alone = evaluate(lambda runs, obs: kind.act(agent, obs, angles[[i]]), "crosswalk-v0", [configs[i]], [tags[i]], 3,
                         cell_dir=tmp_path / "alone")[0]  # fmt: skip
        assert results == alone
        with make_env("crosswalk-v0", configs[i]) as env:  # one episode at a time
            assert results == [run_episode(env, agent.at_angle(angle), EVAL_SEED_BASE + j) for j in range(3)]
        name = f"trajectory_{tags[i]}.csv"
        assert (tmp_path / "together" / name).read_text() == (tmp_path / "alone" / name).read_text()
    lengths = [m["episode_length_s"] for results in together for m in results]
    assert len(set(lengths)) > 1  # the envs end their episodes at different steps
