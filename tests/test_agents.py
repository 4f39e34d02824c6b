import random

import gymnasium as gym
import numpy as np
import pytest
import torch
import torch.nn.functional as F
from torch import nn

from hcdqn.agents.dqn import (
    DQNAgent,
    DQNConfig,
    DuelingQNetwork,
    QNetwork,
    ReplayBuffer,
    as_score,
    best_checkpoint,
    make_q_network,
    make_vector_env,
    train,
)
from hcdqn.agents.qlearning import QLearningConfig, TabularQAgent
from hcdqn.agents.replay import Batch, NStepWindow
from hcdqn.agents.rules import ConstantSpeedPolicy, CrosswalkModulePolicy, TTCPolicy, YieldPolicy
from hcdqn.errors import ConfigError
from hcdqn.interface import ObservationLayout
from hcdqn.scenario import default_config
from helpers import CROSSING, DONE, WAITING, ped, snapshot

CONFIG = default_config()
FLAT = {"encoder": "mlp", "dueling": False}  # a plain MLP: the chain's observations are not hcdqn's layout


class Chain(gym.Env):
    """A deterministic chain: action 1 moves right, 0 stays; +1 at the end (terminal), -0.01 per step."""

    def __init__(self, n=6):
        self.n = n
        self.observation_space = gym.spaces.Box(0.0, 1.0, shape=(n,), dtype=np.float32)
        self.action_space = gym.spaces.Discrete(2)

    def _obs(self):
        o = np.zeros(self.n, dtype=np.float32)
        o[self.pos] = 1.0
        return o

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.pos, self.t = 0, 0
        return self._obs(), {}

    def step(self, action):
        self.pos = min(self.n - 1, self.pos + int(action))
        self.t += 1
        done = self.pos == self.n - 1
        return self._obs(), 1.0 if done else -0.01, done, self.t >= 30, {}


def train_on_the_chain(**overrides) -> DQNAgent:
    cfg = DQNConfig(total_steps=2500, learning_starts=200, hidden_sizes=(32,), target_update_interval=100,
                    exploration_fraction=0.5, learning_rate=2e-3, gamma=0.9, seed=1, **(FLAT | overrides))  # fmt: skip
    return train(make_vector_env([Chain]), cfg)


def greedy_moves_to_the_end(agent: DQNAgent, limit: int = 7) -> int | None:
    """Greedy steps from the chain's start to its (terminal, rewarded) end, or None within `limit`."""
    env = Chain()
    obs, _ = env.reset()
    for steps in range(1, limit + 1):
        obs, reward, terminated, _, _ = env.step(agent.act(obs))
        if terminated:
            return steps if reward == 1.0 else None
    return None


def td_target(agent: DQNAgent, batch: Batch) -> torch.Tensor:
    """The DQN target, written out: r + gamma^h (1 - terminated) Q_target(s', a*), a* greedy for the
    online network (double DQN) or the target."""
    with torch.no_grad():
        next_q = agent.target(batch.next_obs)
        best = (agent.q(batch.next_obs) if agent.cfg.double_dqn else next_q).argmax(1, keepdim=True)
        bootstrap = agent.cfg.gamma**batch.horizon * (1 - batch.terminated) * next_q.gather(1, best).squeeze(1)
        return batch.rewards + bootstrap


def peek(buffer: ReplayBuffer, draw):
    """What `draw` samples from `buffer`, leaving its generator as it was (the next update draws the same)."""
    state = buffer.generator.get_state()
    drawn = draw()
    buffer.generator.set_state(state)
    return drawn


def test_dqn_learns_a_short_chain():
    agent = train_on_the_chain()
    assert greedy_moves_to_the_end(agent) == 5
    assert agent.step >= 2500 and agent.updates > 0


@pytest.mark.parametrize("double_dqn", [True, False])
def test_the_update_bootstraps_on_truncation_but_not_termination(double_dqn):
    """The update's Huber loss is on the target 1 (terminated) and 1 + 0.9 Q_target(s', a*) (truncated:
    stored with terminated = 0), a* the online network's greedy action (double DQN) or the target's."""
    cfg = DQNConfig(hidden_sizes=(8,), gamma=0.9, batch_size=2, double_dqn=double_dqn, **FLAT)
    agent = DQNAgent(Chain().observation_space, Chain().action_space, cfg)
    with torch.no_grad():
        agent.q[-1].bias += torch.tensor([10.0, 0.0])  # online: action 0
        agent.target[-1].bias += torch.tensor([0.0, 10.0])  # target: action 1
    s = torch.eye(6)
    batch = Batch(s[:2], torch.tensor([1, 1]), torch.tensor([1.0, 1.0]), s[2:4], torch.tensor([1.0, 0.0]), torch.ones(2))
    with torch.no_grad():
        q_taken = agent.q(batch.obs)[:, 1]
        next_q = agent.target(s[3])
    bootstrap = next_q[0] if double_dqn else next_q.max()
    assert bootstrap == next_q[1 - int(double_dqn)]
    loss, q = agent.update(batch)
    assert torch.equal(q, q_taken) and agent.updates == 1
    expected = F.smooth_l1_loss(q_taken, torch.stack((torch.tensor(1.0), 1.0 + 0.9 * bootstrap)))
    assert float(loss) == pytest.approx(expected.item(), rel=1e-6)


def test_trainer_stores_the_final_observation_and_only_termination():
    class Stub(Chain):
        def step(self, action):
            obs, r, term, trunc, info = super().step(1)
            return obs, r, term, self.t >= 2, info  # truncates after 2 steps, before the chain's end

    cfg = DQNConfig(total_steps=6, learning_starts=100, buffer_size=16, batch_size=8, seed=0, **FLAT)
    agent = train(make_vector_env([lambda: Stub(n=10)]), cfg)
    buf = agent.buffer
    assert buf.size == 6 and not buf.terminated[:6].any()  # truncation is not termination
    # the second transition of each episode ends in the true last state (pos 2), not the reset state
    assert buf.next_obs[1].argmax() == 2 and buf.obs[2].argmax() == 0


def test_n_step_window_sums_rewards_and_releases_what_is_left_at_an_episode_end():
    gamma, n = 0.5, 3
    window = NStepWindow(2, n, gamma)
    out = []
    # env 0 runs 4 steps and terminates; env 1 runs 2 steps and is truncated, then starts again
    for t in range(4):
        obs = np.array([[t, 0.0], [t, 1.0]], dtype=np.float32)
        done = np.array([t == 3, t == 1])
        step = Batch(obs, np.array([t, 10 + t]), np.array([1.0, 2.0]) * (t + 1), obs + 1, done & [True, False], 1.0)
        released = window.push(step, done)
        out += list(zip(*released)) if released is not None else []
    by_env = {0: [], 1: []}
    for obs, action, ret, next_obs, terminated, horizon in out:
        by_env[int(obs[1])].append((float(obs[0]), float(next_obs[0]), int(action), float(ret), bool(terminated), horizon))
    assert by_env[0] == [  # rewards 1, 2, 3, 4; the last two are what is left at the termination
        (0.0, 3.0, 0, 1 + gamma * 2 + gamma**2 * 3, False, 3.0),
        (1.0, 4.0, 1, 2 + gamma * 3 + gamma**2 * 4, True, 3.0),
        (2.0, 4.0, 2, 3 + gamma * 4, True, 2.0),
        (3.0, 4.0, 3, 4.0, True, 1.0),
    ]
    assert by_env[1] == [  # truncated after 2 steps: bootstraps from its final observation
        (0.0, 2.0, 10, 2 + gamma * 4, False, 2.0),
        (1.0, 2.0, 11, 4.0, False, 1.0),
    ]


def test_n_step_dqn_bootstraps_with_gamma_to_the_horizon_and_learns_the_chain():
    agent = train_on_the_chain(n_steps=3)
    buf = agent.buffer
    assert set(buf.horizon[: buf.size].tolist()) == {1.0, 2.0, 3.0}
    assert greedy_moves_to_the_end(agent) == 5
    batch = peek(buf, agent.sample)
    expected = td_target(agent, batch)
    with torch.no_grad():
        q_taken = agent.q(batch.obs).gather(1, batch.actions[:, None]).squeeze(1)
    loss, _ = agent.update(agent.sample())
    assert float(loss) == pytest.approx(F.smooth_l1_loss(q_taken, expected).item(), rel=1e-5)


def test_checkpoint_round_trip_and_exact_resume(tmp_path):
    cfg = DQNConfig(total_steps=600, learning_starts=100, hidden_sizes=(16,), seed=3, **FLAT)
    agent = train(make_vector_env([Chain]), cfg, checkpoint_path=tmp_path / "a.pt", checkpoint_interval=250)
    loaded = DQNAgent.load(tmp_path / "a.pt")
    probes = np.eye(6, dtype=np.float32)
    assert np.array_equal(agent.act(probes), loaded.act(probes))
    assert loaded.step == agent.step == 600 and loaded.epsilon == pytest.approx(agent.epsilon)
    assert loaded.buffer.size == agent.buffer.size  # the checkpoint holds the replay buffer
    longer = DQNConfig(**{**cfg.__dict__, "total_steps": 900})
    updates = agent.updates
    resumed = train(make_vector_env([Chain]), longer, agent=loaded)
    continued = train(make_vector_env([Chain]), longer, agent=agent)  # in memory, uninterrupted
    assert resumed.step == 900 and resumed.updates > updates
    assert all(torch.equal(a, b) for a, b in zip(resumed.q.state_dict().values(), continued.q.state_dict().values()))
    assert resumed.rng.bit_generator.state == continued.rng.bit_generator.state


def test_the_agent_leaves_the_global_rngs_alone_and_initialises_from_its_seed():
    random.seed(5), np.random.seed(5), torch.manual_seed(5)
    states, threads = (random.getstate(), np.random.get_state()[1].copy(), torch.get_rng_state()), torch.get_num_threads()
    cfg = DQNConfig(hidden_sizes=(16,), seed=7, **FLAT)
    agent = DQNAgent(Chain().observation_space, Chain().action_space, cfg)
    assert random.getstate() == states[0] and np.array_equal(np.random.get_state()[1], states[1])
    assert torch.equal(torch.get_rng_state(), states[2]) and torch.get_num_threads() == threads
    torch.manual_seed(7)  # what seeding the global RNG right before building the network gave
    reference = make_q_network(6, 2, cfg)
    assert all(torch.equal(a, b) for a, b in zip(agent.q.parameters(), reference.parameters()))
    assert all(torch.equal(a, b) for a, b in zip(agent.target.parameters(), reference.parameters()))


def test_checkpoint_errors(tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(ConfigError, match="corrupt or unreadable"):
        DQNAgent.load(bad)
    agent = DQNAgent(Chain().observation_space, Chain().action_space, DQNConfig(hidden_sizes=(8,), **FLAT))
    agent.save(tmp_path / "ok.pt")
    with pytest.raises(ConfigError, match=r"observation shape \(6,\) \(not an hcdqn layout\) does not match the env's \(45,\) \(observation.layout = 3, observation.pedestrians = 4\)"):
        DQNAgent.load(tmp_path / "ok.pt", gym.spaces.Box(-1, 1, (45,), np.float32), gym.spaces.Discrete(2))
    with pytest.raises(ConfigError, match="file not found"):
        DQNAgent.load(tmp_path / "missing.pt")
    state = torch.load(tmp_path / "ok.pt", weights_only=False)
    torch.save({**state, "format": "hcdqn-dqn-2"}, tmp_path / "old.pt")  # two formats back: not read
    with pytest.raises(ConfigError, match=r"format hcdqn-dqn-2 is from another hcdqn version; allowed: hcdqn-dqn-4 \(retrain\)"):
        DQNAgent.load(tmp_path / "old.pt")


def test_config_validation_and_schedules():
    with pytest.raises(ConfigError, match="dqn.activation = 'gelu' is invalid"):
        DQNConfig.from_dict({"activation": "gelu"})
    with pytest.raises(ConfigError, match="unknown key 'dqn.lr'"):
        DQNConfig.from_dict({"lr": 1e-3})
    for removed in ("prioritized_replay", "svo_q", "svo_range_deg", "target_update", "optimizer", "epsilon_schedule", "device"):
        with pytest.raises(ConfigError, match=f"unknown key 'dqn.{removed}'"):
            DQNConfig.from_dict({removed: 1})
    recipe = DQNConfig()
    assert (recipe.encoder, recipe.dueling, recipe.double_dqn, recipe.train_freq) == ("deep-sets", True, True, 2)
    cfg = DQNConfig(total_steps=1000, exploration_fraction=0.5, **FLAT)
    agent = DQNAgent(Chain().observation_space, Chain().action_space, cfg)
    epsilons = []
    for step in (0, 250, 900):
        agent.step = step
        epsilons.append(agent.epsilon)
    assert epsilons == pytest.approx([1.0, 0.525, 0.05])
    sig = DQNAgent(Chain().observation_space, Chain().action_space, DQNConfig(activation="sigmoid", **FLAT))
    assert isinstance(sig.optimizer, torch.optim.Adam) and sig.optimizer.defaults["fused"] and isinstance(sig.q[1], nn.Sigmoid)


def test_checkpoint_networks_are_plain_torch_modules(tmp_path):
    agent = DQNAgent(Chain().observation_space, Chain().action_space, DQNConfig(hidden_sizes=(16, 8), activation="tanh", **FLAT))
    agent.save(tmp_path / "a.pt")
    state = torch.load(tmp_path / "a.pt", weights_only=False)
    plain = nn.Sequential(nn.Linear(6, 16), nn.Tanh(), nn.Linear(16, 8), nn.Tanh(), nn.Linear(8, 2))
    plain.load_state_dict(state["q"])
    probes = torch.eye(6)
    assert torch.equal(plain(probes), agent.q(probes)) and isinstance(agent.q, nn.Sequential)
    assert set(state["optimizer"]) == {"state", "param_groups"}  # torch.optim.Adam's own state_dict


def test_update_is_torch_optim_adam_on_the_huber_td_loss():
    """One update equals a hand-made step of torch.optim.Adam on the same batch and Huber TD loss."""
    cfg = DQNConfig(hidden_sizes=(16,), batch_size=32, double_dqn=True, **FLAT)
    agent = DQNAgent(Chain().observation_space, Chain().action_space, cfg)
    rng = np.random.default_rng(0)
    n = 200
    obs, next_obs = rng.random((n, 6), dtype=np.float32), rng.random((n, 6), dtype=np.float32)
    agent.buffer.add(obs, rng.integers(0, 2, n), rng.normal(size=n), next_obs, rng.random(n) < 0.2)
    reference = QNetwork(6, 2, (16,))
    reference.load_state_dict(agent.q.state_dict())
    reference_opt = torch.optim.Adam(reference.parameters(), lr=cfg.learning_rate)
    b_obs, b_actions, b_rewards, b_next, b_terminated, _ = peek(agent.buffer, agent.sample)
    with torch.no_grad():
        best = reference(b_next).argmax(1, keepdim=True)
        target = b_rewards + cfg.gamma * (1 - b_terminated) * agent.target(b_next).gather(1, best).squeeze(1)
    loss = F.smooth_l1_loss(reference(b_obs).gather(1, b_actions[:, None]).squeeze(1), target)
    loss.backward()
    nn.utils.clip_grad_norm_(reference.parameters(), cfg.max_grad_norm)
    reference_opt.step()
    agent_loss, _ = agent.update(agent.sample())
    assert float(agent_loss) == pytest.approx(loss.item(), rel=1e-6)
    for ours, theirs in zip(agent.q.parameters(), reference.parameters()):
        assert torch.allclose(ours, theirs, atol=1e-6)
    assert not torch.equal(agent.q[0].weight, agent.target[0].weight)  # the target net is not stepped


@pytest.mark.slow
def test_dueling_network_learns_the_chain_like_a_plain_one():
    """The same chain and budget: both reach the end greedily, and the dueling Q-values have the
    form V + A - mean(A)."""
    results = {}
    for dueling in (False, True):
        agent = train_on_the_chain(dueling=dueling)
        results[dueling] = (greedy_moves_to_the_end(agent), agent.q_values(np.eye(6, dtype=np.float32)))
    assert results[False][0] == results[True][0] == 5  # five moves right, no wasted step
    plain, dueling_q = results[False][1], results[True][1]
    assert np.all(dueling_q[:5, 1] > dueling_q[:5, 0]) and np.all(plain[:5, 1] > plain[:5, 0])
    net = DuelingQNetwork(6, 2, (32,))
    x = torch.eye(6)
    h = net.body(x)
    assert torch.allclose(net(x), net.value(h) + net.advantage(h) - net.advantage(h).mean(1, keepdim=True))


def test_replay_buffer_ring_and_sampling():
    buf = ReplayBuffer(4, 2, seed=0)
    for i in range(6):
        buf.add(np.full((1, 2), i), [i % 2], [float(i)], np.full((1, 2), i + 1), [0.0])
    assert buf.size == 4 and sorted(buf.rewards.tolist()) == [2.0, 3.0, 4.0, 5.0]
    buf.add(np.full((3, 2), 9), [0, 1, 0], [9.0] * 3, np.full((3, 2), 10), [1.0] * 3)  # a vector env's step
    assert buf.size == 4 and buf.pos == 1 and sorted(buf.rewards.tolist()) == [5.0, 9.0, 9.0, 9.0]
    batch = buf.sample(32)
    obs, next_obs = batch.obs, batch.next_obs
    assert isinstance(batch, Batch) and isinstance(obs, torch.Tensor) and obs.device == buf.device and obs.shape == (32, 2)
    assert torch.all(next_obs[:, 0] == obs[:, 0] + 1)
    restored = ReplayBuffer(4, 2, seed=1)
    restored.load_state_dict(buf.state_dict())
    assert all(torch.equal(a, b) for a, b in zip(restored.sample(8), buf.sample(8)))  # same contents, same draws


def test_qlearning_converges_on_a_tiny_mdp():
    """Two states; in state 0 action 1 pays 1 and ends; action 0 pays 0 and stays. Optimal: action 1."""
    agent = TabularQAgent(CONFIG, 2, QLearningConfig(learning_rate=0.5, gamma=0.9))
    s0 = ObservationLayout(CONFIG).encode(snapshot([]))
    rng = np.random.default_rng(0)
    for _ in range(200):
        a = int(rng.integers(2))
        agent.learn(s0, a, 1.0 if a == 1 else 0.0, s0, terminated=a == 1)
    state = agent.state(s0)
    assert agent.act(s0) == 1
    assert agent.q[state, 1] == pytest.approx(1.0, abs=1e-3)
    assert agent.q[state, 0] == pytest.approx(0.9, abs=0.05)
    assert agent.visits[state].sum() == 200


def test_discretisation_separates_situations():
    agent = TabularQAgent(CONFIG, 6, QLearningConfig())
    states = {
        agent.state(ObservationLayout(CONFIG).encode(snapshot([], speed=s, s=pos)))
        for s in (0.0, 12.0)
        for pos in (20.0, 110.0)
    }
    assert len(states) == 4
    assert 0 <= max(states) < agent.n_states


def obs_of(*peds, speed=10.0, s=100.0):
    return ObservationLayout(CONFIG).encode(snapshot(list(peds), speed=speed, s=s))


def test_constant_rule_never_yields():
    rule = ConstantSpeedPolicy(CONFIG)
    assert CONFIG["action"]["accelerations_mps2"][rule.act(obs_of(ped(lon=5.0)))] == 0.0


def test_ttc_rule():
    rule = TTCPolicy(CONFIG, ttc_threshold_s=3.0)
    accel = CONFIG["action"]["accelerations_mps2"]
    assert accel[rule.act(obs_of(ped(lon=20.0, lat=0.0)))] == -6.0  # 2 s to collision
    assert accel[rule.act(obs_of(ped(lon=50.0, lat=0.0)))] > 0  # 5 s: drive on toward the target speed
    assert accel[rule.act(obs_of(ped(lon=20.0, lat=5.0, v_lat=1.3, heading=1.57, state=DONE)))] >= 0  # walking away


def test_yield_rule():
    rule = YieldPolicy(CONFIG)
    accel = CONFIG["action"]["accelerations_mps2"]
    on_crosswalk = ped(lon=20.0, lat=0.0, state=CROSSING)
    assert accel[rule.act(obs_of(on_crosswalk, s=100.0))] < 0  # 18 m to the near edge at 10 m/s: brake
    assert accel[rule.act(obs_of(ped(lon=80.0, lat=0.0, state=CROSSING), s=40.0))] >= 0  # far away: no need to brake yet
    jaywalking = ped(lon=20.0, lat=0.0, state=CROSSING)
    assert accel[rule.act(obs_of(jaywalking, s=40.0))] < 0  # crossing the road 20 m ahead, away from the crosswalk
    assert accel[rule.act(obs_of(ped(lon=20.0, lat=-2.35, v_lat=0.0, state=WAITING), s=40.0))] >= 0  # at a curb away from it
    waiting = ped(lon=20.0, lat=-2.35, v_lat=0.0, state=WAITING)
    assert accel[rule.act(obs_of(waiting, s=100.0))] < 0  # about to step on
    along = ped(lon=20.0, lat=-2.35, v_lon=1.3, v_lat=0.0, heading=0.0, state=DONE)
    assert accel[rule.act(obs_of(along, s=100.0))] >= 0  # walking along the sidewalk: proceed
    assert accel[rule.act(obs_of(on_crosswalk, s=100.0, speed=0.0))] == 1.0  # standing far from the line: creep up
    assert accel[rule.act(obs_of(ped(lon=3.0), s=116.0, speed=0.0))] == 0.0  # at the line: stay
    assert accel[rule.act(obs_of(s=100.0))] >= 0  # nobody there


def test_autoware_rule_compares_the_times_to_the_conflict_point():
    rule = CrosswalkModulePolicy(CONFIG, pass_first_margin_s=2.0, pass_later_margin_s=1.0)
    accel = CONFIG["action"]["accelerations_mps2"]
    stepping_in = ped(lon=20.0, lat=-3.5, v_lat=1.3, state=CROSSING)  # in the 1.4 m half-corridor after 1.6 s, out after 3.8 s
    enter, leave = rule.corridor_times(ObservationLayout(CONFIG).decode(obs_of(stepping_in)).pedestrians[0])
    assert enter == pytest.approx(2.1 / 1.3, abs=0.01) and leave == pytest.approx(4.9 / 1.3, abs=0.01)
    assert accel[rule.act(obs_of(stepping_in, s=100.0))] < 0  # the car would arrive at 1.9 s: stop before the crosswalk
    assert accel[rule.act(obs_of(ped(lon=80.0, lat=-3.5, v_lat=1.3, state=CROSSING), s=40.0))] >= 0  # it has crossed before the car comes
    assert accel[rule.act(obs_of(ped(lon=10.0, lat=-9.0, v_lat=1.0, state=CROSSING), s=100.0))] >= 0  # the car clears 2 s before it enters
    assert accel[rule.act(obs_of(ped(lon=20.0, lat=2.5, v_lat=1.3, state=CROSSING), s=100.0))] >= 0  # walking away
    assert accel[rule.act(obs_of(ped(lon=20.0, lat=-2.35, v_lat=0.0, state=WAITING), s=100.0))] < 0  # intent: standing at the curb
    assert accel[rule.act(obs_of(ped(lon=20.0, lat=0.0, v_lat=0.0, state=CROSSING), s=100.0))] < 0  # standing in the car's path


def test_autoware_rule_treats_a_full_observation_as_an_occluded_crosswalk():
    rule = CrosswalkModulePolicy(CONFIG)
    accel = CONFIG["action"]["accelerations_mps2"]
    leaving = ped("a", lon=20.0, lat=2.5, v_lat=1.3, state=CROSSING)  # on the crosswalk, walking away
    sidewalk = [ped(f"s{i}", lon=-10.0 - i, lat=-2.35, v_lon=1.3, v_lat=0.0, heading=0.0, state=DONE) for i in range(3)]
    assert accel[rule.act(obs_of(leaving, *sidewalk[:2], s=100.0))] >= 0  # a free slot: everyone is seen
    assert accel[rule.act(obs_of(leaving, *sidewalk, s=100.0))] < 0  # all 4 slots taken: more may be on it


def test_dqn_trains_on_a_vector_env_of_subprocess_sumo_workers():
    import hcdqn  # noqa: F401

    envs = make_vector_env([lambda: gym.make("hcdqn:sumo-crosswalk-v0")] * 2, asynchronous=True)
    logs = []
    try:
        agent = train(envs, DQNConfig(total_steps=600, learning_starts=100, hidden_sizes=(16,), seed=0), on_episode=logs.append)
    finally:
        envs.close()
    assert agent.step == 600 and agent.updates > 0 and agent.buffer.size == 600
    assert logs and all(log.length > 0 for log in logs)


def test_replay_buffer_device_path_stores_the_same_as_the_host_path():
    """The cuda path (torch writes, no numpy views), exercised on the CPU."""
    host, device = ReplayBuffer(8, 3, seed=0), ReplayBuffer(8, 3, seed=0)
    device._host = None
    rng = np.random.default_rng(1)
    for n in (1, 3, 5, 2):
        batch = (rng.random((n, 3), dtype=np.float32), rng.integers(0, 4, n), rng.normal(size=n),
                 rng.random((n, 3), dtype=np.float32), rng.random(n) < 0.5)  # fmt: skip
        host.add(*batch)
        device.add(*batch)
    assert host.size == device.size == 8 and host.pos == device.pos == 3
    assert all(torch.equal(a, b) for a, b in zip(host.sample(16), device.sample(16)))


def test_auto_device_and_validation_once_per_interval():
    calls = []
    cfg = DQNConfig(total_steps=1000, learning_starts=100, hidden_sizes=(8,), **FLAT)
    agent = DQNAgent(Chain().observation_space, Chain().action_space, cfg, device="auto")
    agent = train(make_vector_env([Chain]), cfg, agent, validate=lambda a, n: calls.append((a.step, n)) or 0.0, validation_interval=500)
    expected = "cuda" if torch.cuda.is_available() else "cpu"
    assert agent.device.type == agent.buffer.device.type == next(agent.q.parameters()).device.type == expected
    # episode set 1 plays the network and the best one so far; the final network is not validated again
    assert calls == [(500, 0), (1000, 1), (1000, 1)] and agent.validations == 2


def test_validation_keeps_the_best_score_compared_element_by_element(tmp_path):
    scores = iter([(1.0, -0.02, 3.0), (1.0, 0.0, 2.0), (0.0, 0.0, 9.0), (1.0, 0.0, 2.5)])
    seen = []
    cfg = DQNConfig(total_steps=2000, learning_starts=100, hidden_sizes=(8,), **FLAT)

    def validate(agent, episode_set):
        seen.append((agent.step, episode_set))
        return next(scores)

    agent = train(make_vector_env([Chain]), cfg, checkpoint_path=tmp_path / "a.pt", validate=validate, validation_interval=500,
                  paired_validation=False)  # fmt: skip
    assert seen == [(500, 0), (1000, 0), (1500, 0), (2000, 0)] and agent.best_score == (1.0, 0.0, 2.5)
    assert best_checkpoint(tmp_path / "a.pt").name == "a_best.pt"
    best, last = (torch.load(tmp_path / name, weights_only=False) for name in ("a_best.pt", "a.pt"))
    assert best["step"] == 2000 and best["buffer"] is None and last["buffer"]["size"] == 2000  # the resumable one has the buffer
    assert DQNAgent.load(tmp_path / "a_best.pt").step == 2000


def fingerprint(net: torch.nn.Module) -> float:
    return float(sum(p.detach().double().sum() for p in net.parameters()))


@pytest.mark.parametrize("paired", [True, False])
def test_paired_validation_replaces_a_network_that_was_lucky_on_its_episodes(tmp_path, paired):
    # the network of step 500 scores 5 on episode set 0 and 1 on every other; those of later steps
    # score 3 everywhere: paired, step 1000's replaces it; fixed (set 0 every time), it stays best
    born: dict[float, int] = {}  # a network's fingerprint -> the step it was validated first at

    def validate(agent, episode_set):
        step = born.setdefault(fingerprint(agent.q), agent.step)
        return (5.0 if episode_set == 0 else 1.0) if step == 500 else 3.0

    cfg = DQNConfig(total_steps=2000, learning_starts=100, hidden_sizes=(8,), **FLAT)
    path = tmp_path / "a.pt"
    agent = train(make_vector_env([Chain]), cfg, checkpoint_path=path, validate=validate, validation_interval=500, paired_validation=paired)
    best = DQNAgent.load(best_checkpoint(path))
    assert best.step == (1000 if paired else 500) and agent.best_score == ((3.0,) if paired else (5.0,))
    assert fingerprint(agent.best_q) == fingerprint(best.q) != fingerprint(agent.q)
    resumed = DQNAgent.load(path)  # the checkpoint keeps the best network and the episode sets used
    assert fingerprint(resumed.best_q) == fingerprint(best.q) and resumed.validations == agent.validations == 4
    assert as_score(None) is None and as_score(3) == (3.0,) and as_score([1, 2]) == (1.0, 2.0)


def test_a_checkpoint_of_the_previous_format_loads_with_its_removed_options_dropped(tmp_path):
    from hcdqn.agents.dqn import DQNAgent, DQNConfig

    cfg = DQNConfig(encoder="mlp", dueling=False, hidden_sizes=(8,), buffer_size=64, batch_size=8)
    env = Chain()
    agent = DQNAgent(env.observation_space, env.action_space, cfg)
    agent.save(tmp_path / "new.pt")
    state = torch.load(tmp_path / "new.pt", weights_only=False)
    old = {**state, "format": "hcdqn-dqn-3", "rng": {"agent": state["rng"], "python": random.getstate()},
           "config": {**state["config"], "optimizer": "sgd", "prioritized_replay": True, "svo_q": "mixed", "compile": False}}  # fmt: skip
    torch.save(old, tmp_path / "old.pt")
    loaded = DQNAgent.load(tmp_path / "old.pt")
    obs = np.eye(env.n, dtype=np.float32)
    assert np.array_equal(loaded.q_values(obs), agent.q_values(obs)) and loaded.cfg == cfg
    torch.save({**old, "config": {**old["config"], "svo_q": "per-term"}}, tmp_path / "per_term.pt")
    with pytest.raises(ConfigError, match=r"per-term Q-values \(svo_q = 'per-term'\) were removed from hcdqn; allowed: retrain"):
        DQNAgent.load(tmp_path / "per_term.pt")


def test_each_training_episode_names_the_vector_env_it_ran_in(tmp_path):
    """Two envs whose episodes last 10 and 20 policy steps: each logged episode has its env's length,
    and the training log names the env that ran it (index i: the cell's i-th env, in turn)."""
    from hcdqn.experiment import make_env
    from hcdqn.experiment.folder import TrainingLog

    envs = make_vector_env([lambda: make_env("crosswalk-v0", {"duration_s": 2.0}), lambda: make_env("crosswalk-v0", {"duration_s": 4.0})])
    logs = []
    train(envs, DQNConfig(total_steps=120, learning_starts=20, seed=0), on_episode=logs.append)
    envs.close()
    assert {(log.env_index, log.length) for log in logs} == {(0, 10), (1, 20)}
    training = TrainingLog("run", 45.0, ("short", "long"), tmp_path / "training.csv")
    for log in logs:
        training(log)
    training.close()
    assert [row["env_id"] for row in training.rows] == ["short" if log.length == 10 else "long" for log in logs]
