"""Agent kinds: what the experiment code needs to know about each agent, in one class each.

A kind says whether it learns (its seed is then part of its content), whether one cell serves
every angle, whether its actions ignore the angle (one run then gives every angle's rows), which
backends it runs on and which spec tables hold its hyperparameters; and it trains, loads from a
cell folder, is rebuilt for the config it is evaluated in, and acts on a batch of observations
at a batch of angles. A new agent is one class passed to ``register``."""

from __future__ import annotations

import contextlib
import functools
import re
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Callable, ClassVar

import numpy as np

from hcdqn.agents.dqn import DQNAgent, DQNConfig, make_vector_env, resolve_device, train
from hcdqn.agents.dqn_svo import SvoDQNAgent, SvoDQNConfig
from hcdqn.agents.inference import GreedyQ
from hcdqn.agents.pqn import PQNAgent, PQNConfig
from hcdqn.agents.pqn import train as train_pqn
from hcdqn.agents.qlearning import QLearningConfig, TabularQAgent, train_qlearning
from hcdqn.agents.rules import RULES
from hcdqn.errors import ConfigError
from hcdqn.experiment.configs import make_env
from hcdqn.experiment.evaluation import act_in_blocks, play_episodes, split, validation_seed_base
from hcdqn.experiment.folder import CellFolder
from hcdqn.registration import BACKENDS
from hcdqn.scenario import Settings, resolve_config, schema_of
from hcdqn.subprocess_env import SubprocessEnv
from hcdqn.svo import svo_mix

if TYPE_CHECKING:
    from hcdqn.experiment.spec import Cell, ExperimentSpec

SVO_KEYS = [k for k in schema_of(SvoDQNConfig) if k not in schema_of(DQNConfig)]  # dqn-svo's own (its dqn_svo table)
VALIDATION_ENVS = 16  # highway-env validation episodes run on this many envs in lockstep (SUMO: one)


@dataclass
class Training:
    """What a kind's ``train`` gets: the cell, its spec, its env config (``config``) and the config's
    resolved form, its folder, the run.json it fills in, a progress callback, ``resume`` and the
    torch device it trains on."""

    cell: Cell
    spec: ExperimentSpec
    config: dict
    resolved: dict
    folder: CellFolder
    run_info: dict
    progress: Callable[[int], None] | None = None
    resume: bool = False
    device: str = "cpu"
    also_configs: tuple[dict, ...] = ()  # the env config of each env of ``cell.also_train_on``

    def env_factory(self) -> Callable:
        return functools.partial(make_env, self.cell.env_id, self.config)

    def env_factories(self) -> list[Callable]:
        """One env factory per training env: the cell's own, then each of ``also_train_on``."""
        configs = (self.config, *self.also_configs)
        return [functools.partial(make_env, env_id, config) for env_id, config in zip(self.cell.train_envs, configs)]


class AgentKind:
    name: str  # its --agents name
    learns: ClassVar[bool] = False  # trained, once per seed
    all_angles: ClassVar[bool] = False  # one cell serves every angle of the spec
    angle_blind: ClassVar[bool] = False  # acts the same at every angle: one run gives every angle's rows
    backends: ClassVar[tuple[str, ...]] = ("highway", "sumo")
    sections: ClassVar[tuple[str, ...]] = ()  # the spec tables of its hyperparameters, applied in turn
    q_network: ClassVar[bool] = False  # its policy has ``q_values(observations)`` (at its angle: ``at_angle``)
    vector_training: ClassVar[bool] = False  # trains on a vector env, which may mix envs (spec ``also_train_on``)

    def config(self, spec: ExperimentSpec, cell: Cell) -> Settings | None:
        """Its resolved hyperparameters for `cell` (None for a kind without any)."""
        return None

    def content(self, spec: ExperimentSpec, cell: Cell) -> dict:
        """What of `spec` defines a cell of this kind, beside its env, angles, seed and scene."""
        return {}

    def env_config(self, config: dict) -> dict:
        """The env config it runs in, from the scene's."""
        return config

    def check(self, spec: ExperimentSpec, cell: Cell) -> None:
        """Refuse a cell this kind cannot run (one line)."""
        for env_id in (*cell.train_envs, *cell.eval_envs):
            self.check_env(env_id)
        if cell.also_train_on and not self.vector_training:
            kinds = ", ".join(vector_training_kinds())
            raise ConfigError(f"also_train_on is invalid for agent {self.name!r}; allowed: it with {kinds} only, or an experiment without it")

    def check_env(self, env_id: str) -> None:
        if BACKENDS[env_id] not in self.backends:
            envs = ", ".join(e for e, b in BACKENDS.items() if b in self.backends)
            raise ConfigError(f"agent = {self.name!r} is invalid on {env_id}; allowed: {envs} only")

    def train(self, job: Training) -> tuple[object, list[dict]]:
        """(its policy, its training log's rows)."""
        raise NotImplementedError

    def load(self, folder: CellFolder, info: dict, observation_space=None, action_space=None):
        """Its policy, saved in `folder` (whose run.json is `info`)."""
        raise NotImplementedError

    def saved_files(self, folder: CellFolder) -> list:
        """The files its trained policy is saved in (none yet: not trained)."""
        return [f for f in (folder.evaluated_checkpoint, folder.qtable) if f.exists()]

    def policy_in(self, policy, resolved: dict):
        """`policy` reading the env config `resolved` it is evaluated in."""
        return policy

    def act(self, policy, obs: np.ndarray, angles: np.ndarray) -> np.ndarray:
        """Greedy actions for a batch of observations, row i at `angles[i]` degrees."""
        return policy.act(obs)

    def at_angle(self, policy, angle_deg: float):
        """Its greedy policy at one angle."""
        return policy


class RuleKind(AgentKind):
    """A rule of ``hcdqn.agents.rules``, built from the env config."""

    all_angles = angle_blind = True

    def __init__(self, name: str, rule: type) -> None:
        self.name, self.rule = name, rule

    def train(self, job: Training):
        return self.rule(job.resolved), []

    def load(self, folder, info, observation_space=None, action_space=None):
        return self.rule(resolve_config(info["task_config"]))

    def policy_in(self, policy, resolved: dict):
        return self.rule(resolved)


class NativeKind(RuleKind):
    """SUMO's own driver model drives the ego (its actions are ignored)."""

    backends = ("sumo",)

    def __init__(self) -> None:
        super().__init__("native", RULES["constant"])

    def env_config(self, config: dict) -> dict:
        return {**config, "sumo": {**config.get("sumo", {}), "driver": "native"}}


class QLearningKind(AgentKind):
    name, learns, sections = "qlearning", True, ("qlearning",)

    def config(self, spec, cell) -> QLearningConfig:
        return QLearningConfig.from_dict({**spec.overrides(cell, "qlearning"), "total_steps": max(1, spec.train_steps), "seed": cell.seed})

    def content(self, spec, cell) -> dict:
        return {"qlearning": asdict(self.config(spec, cell))}

    def train(self, job: Training):
        cfg = self.config(job.spec, job.cell)
        job.run_info["qlearning"] = asdict(cfg)
        log = job.folder.training_log(job.cell.run_id, job.cell.svo_deg, job.cell.train_envs)
        env = job.env_factory()()
        try:
            policy = train_qlearning(env, job.resolved, cfg, on_episode=log)
        finally:
            env.close()
            log.close()
        np.savez(job.folder.qtable, q=policy.q, visits=policy.visits)
        return policy, log.rows

    def load(self, folder, info, observation_space=None, action_space=None):
        task = resolve_config(info["task_config"])
        n_actions = int(action_space.n) if action_space is not None else len(task["action"]["accelerations_mps2"])
        agent = TabularQAgent(task, n_actions, QLearningConfig.from_dict(info.get("qlearning", {})))
        try:
            with np.load(folder.qtable) as data:
                table, visits = data["q"], data["visits"]
        except FileNotFoundError:
            raise ConfigError(f"run {folder.path}: no qtable.npz; allowed: a Q-learning cell folder that finished training") from None
        except Exception as exc:  # zip, pickle and key errors of a damaged file
            raise ConfigError(f"run {folder.path}: qtable.npz is damaged ({type(exc).__name__}); allowed: one written by hcdqn") from None
        if table.shape != agent.q.shape or visits.shape != agent.q.shape:
            raise ConfigError(f"run {folder.path}: qtable.npz has shape {table.shape}; allowed: {agent.q.shape} for this run's config")
        agent.q, agent.visits = table, visits
        return agent

    def policy_in(self, policy: TabularQAgent, resolved: dict) -> TabularQAgent:
        """The table with its states binned by `resolved`."""
        table = TabularQAgent(resolved, policy.n_actions, policy.cfg)
        if table.q.shape != policy.q.shape:
            raise ConfigError(
                f"a Q-table of {policy.q.shape[0]} states cannot be evaluated where the observation gives {table.q.shape[0]}; "
                "allowed: a scene with the observation keys the cell was trained with"
            )
        table.q, table.visits = policy.q, policy.visits
        return table


class DQNKind(AgentKind):
    name, learns, sections, q_network, vector_training = "dqn", True, ("dqn",), True, True
    agent_class: ClassVar[type[DQNAgent]] = DQNAgent
    config_class: ClassVar[type[DQNConfig]] = DQNConfig
    trainer: ClassVar[Callable] = staticmethod(train)  # hcdqn.agents.dqn.train's signature
    record: ClassVar[str] = "dqn"  # its config's key in run.json and in its content

    def config(self, spec, cell) -> DQNConfig:
        moved = next((k for k in spec.overrides(cell, "dqn") if k in SVO_KEYS), None)
        if moved and "dqn" in self.sections:
            raise ConfigError(f"dqn.{moved} is invalid; allowed: dqn_svo.{moved} (dqn-svo's own keys have their own table)")
        values = {k: v for section in self.sections for k, v in spec.overrides(cell, section).items()}
        return self.config_class.from_dict({**values, "total_steps": max(1, spec.train_steps), "seed": cell.seed})

    def content(self, spec, cell) -> dict:
        validation = [spec.validation_episodes, spec.validation_score, spec.validation_min_success, spec.validation_interval]
        if spec.validation_episodes and spec.validation_selection != "fixed":  # fixed, the rule before, keeps its cells' content
            validation.append(spec.validation_selection)
        return {self.record: asdict(self.config(spec, cell)), "validation": validation}

    def greedy(self, agent: DQNAgent):
        """`agent`'s greedy actor in validation and evaluation: a traced copy of its Q-network
        (``hcdqn.agents.inference``), the same actions in less time."""
        return GreedyQ(agent.q, agent.obs_dim)

    def policy_in(self, policy: DQNAgent, resolved: dict):
        return self.greedy(policy)

    def check(self, spec, cell) -> None:
        super().check(spec, cell)
        num_envs, envs = self.config(spec, cell).num_envs, len(cell.train_envs)
        if 0 < spec.validation_episodes < envs:
            raise ConfigError(
                f"validation_episodes = {spec.validation_episodes} is invalid with also_train_on; allowed: 0 or at least {envs}, "
                "an episode on each env it trains on"
            )
        if num_envs % envs:
            raise ConfigError(
                f"{self.record}.num_envs = {num_envs} is invalid with also_train_on; allowed: a multiple of {envs}, the envs "
                f"it trains on ({', '.join(cell.train_envs)}), so that each takes as many vector envs"
            )

    def train(self, job: Training):
        cell, spec, folder = job.cell, job.spec, job.folder
        cfg = self.config(spec, cell)
        job.run_info[self.record] = asdict(cfg)
        agent = self.agent_class.load(folder.checkpoint, device=job.device) if job.resume and folder.checkpoint.exists() else None
        logged = folder.logged_rows(agent.episodes, cell.train_envs) if agent is not None and agent.episodes else []
        if logged is None:
            agent, logged = None, []  # its training log is gone: start the cell again
        job.run_info["device"] = str(resolve_device(job.device))
        # a resumed cell goes on from its checkpoint: the agent exactly, its envs from new episodes
        job.run_info["resumed_at_step"] = agent.step if agent is not None else None
        if agent is None:
            folder.best_network.unlink(missing_ok=True)  # a fresh run: drop an earlier run's best network
        elif agent.best_q is not None:  # resumed: the best network is the checkpoint's (a later one was lost with the kill)
            agent.acting_with(agent.best_q).save(folder.best_network, include_buffer=False)
        log = folder.training_log(cell.run_id, cell.svo_deg, cell.train_envs, logged)
        if job.progress and agent:
            job.progress(agent.step)
        # libsumo runs one simulation per process: one SUMO training env runs here and the validation
        # envs in subprocesses; several training envs with a SUMO one run in subprocesses, and then
        # the first SUMO validation env here and any other in a subprocess
        makes = job.env_factories()
        vector = [makes[i % len(makes)] for i in range(cfg.num_envs)]
        sumo = any(BACKENDS[env_id] == "sumo" for env_id in cell.train_envs)
        with contextlib.ExitStack() as cleanup:  # every env closed, and the log, whatever fails first
            cleanup.callback(log.close)
            envs = make_vector_env(vector, asynchronous=sumo and cfg.num_envs > 1)
            cleanup.callback(envs.close)
            validate = None
            if spec.validation_episodes:
                in_process = cfg.num_envs > 1
                validation_envs = []
                for env_id, make, episodes in zip(cell.train_envs, makes, split(spec.validation_episodes, len(makes))):
                    if BACKENDS[env_id] == "sumo":
                        validation_envs.append([make() if in_process else SubprocessEnv(make)])
                        in_process = False
                    else:
                        validation_envs.append([make() for _ in range(min(VALIDATION_ENVS, episodes))])
                    for env in validation_envs[-1]:
                        cleanup.callback(env.close)
                validate = functools.partial(self.validate, envs=validation_envs, spec=spec, cell=cell)
            if agent is None:
                agent = self.agent_class(envs.single_observation_space, envs.single_action_space, cfg, job.device)
            policy = self.trainer(envs, cfg, agent=agent, on_episode=log, checkpoint_path=folder.checkpoint,
                           checkpoint_interval=spec.checkpoint_interval, progress=job.progress, validate=validate,
                           validation_interval=spec.validation_interval,
                           paired_validation=spec.validation_selection == "paired")  # fmt: skip
        best = folder.evaluated_checkpoint
        job.run_info["evaluated_checkpoint"] = best.name
        job.run_info["best_validation_score"] = list(policy.best_score or ())
        return (self.agent_class.load(best, device=job.device) if best != folder.checkpoint else policy), log.rows

    def validate(self, agent: DQNAgent, episode_set: int, envs: list[list], spec: ExperimentSpec, cell: Cell) -> tuple:
        """Its score on validation episode set `episode_set`, split over the training envs (one
        list of envs each, played in lockstep); the episodes take the cell's angles in turn."""
        angles = np.array([cell.angles[i % len(cell.angles)] for i in range(spec.validation_episodes)])
        seed_base = validation_seed_base(episode_set, len(angles))
        episodes, first, actor = [], 0, self.greedy(agent)
        for env_envs, count in zip(envs, split(len(angles), len(envs))):
            played = angles[first:first + count]
            episodes += play_episodes(lambda playing, obs: self.act(actor, obs, played[playing]), env_envs, count, seed_base + first)
            first += count
        return spec.score(episodes, [svo_mix(m["return_ego"], m["return_ped"], a) for m, a in zip(episodes, angles)])

    def load(self, folder, info, observation_space=None, action_space=None):
        return self.agent_class.load(folder.evaluated_checkpoint, observation_space, action_space)


class SvoDQNKind(DQNKind):
    """One network for every angle in ``dqn_svo.svo_range_deg``, the angle an input."""

    name, all_angles, sections = "dqn-svo", True, ("dqn", "dqn_svo")
    agent_class, config_class = SvoDQNAgent, SvoDQNConfig
    # the network sees blocks of this many rows (padded): a matrix product's last bits depend on its
    # number of rows (up to 1e-6 on Q here), enough to flip a near-tie, so a fixed block keeps each
    # angle's episodes the same whichever angles are evaluated with it
    BLOCK = 16

    def check(self, spec, cell) -> None:
        super().check(spec, cell)
        low, high = self.config(spec, cell).svo_range_deg
        outside = [a for a in cell.angles if not low <= a <= high]
        if outside:
            raise ConfigError(
                f"svo = {outside[0]:g} is invalid for agent 'dqn-svo'; allowed: angles in dqn_svo.svo_range_deg "
                f"[{low:g}, {high:g}], the angles it learns (widen it to learn more)"
            )

    def act(self, policy: SvoDQNAgent, obs: np.ndarray, angles: np.ndarray) -> np.ndarray:
        obs, angles = np.asarray(obs, dtype=np.float32), np.asarray(angles, dtype=np.float64)
        return act_in_blocks(lambda block, block_angles: policy.at_angle(block_angles).act(block), self.BLOCK, obs, angles)

    def at_angle(self, policy: SvoDQNAgent, angle_deg: float) -> SvoDQNAgent:
        return policy.at_angle(angle_deg)

    def greedy(self, agent: SvoDQNAgent) -> SvoDQNAgent:
        return agent  # its network takes the angle too


class PQNKind(DQNKind):
    """Parallel Q-learning (``hcdqn.agents.pqn``): DQN's network, validation and checkpoints,
    trained on ``pqn.num_envs`` envs without a replay buffer or a target network."""

    name, sections, record = "pqn", ("pqn",), "pqn"
    agent_class, config_class = PQNAgent, PQNConfig
    trainer = staticmethod(train_pqn)


AGENT_KINDS: dict[str, AgentKind] = {}


AGENT_NAME = re.compile(r"[a-z0-9][a-z0-9_.+-]*")  # it names cells and their folders


def register(kind: AgentKind) -> AgentKind:
    """Make `kind` an agent of experiments, the CLI's --agents and run.json files. Register it at
    the top level of a module the run imports: worker processes import the main module, not the
    state of the one that started them."""
    if not isinstance(kind.name, str) or not AGENT_NAME.fullmatch(kind.name):
        raise ConfigError(f"agent name {kind.name!r} is invalid; allowed: lower-case letters, digits and _ . + - (it names folders)")
    if kind.name in AGENT_KINDS and AGENT_KINDS[kind.name] is not kind:
        raise ConfigError(f"agent = {kind.name!r} is registered already; allowed: a new name")
    AGENT_KINDS[kind.name] = kind
    return kind


def vector_training_kinds() -> list[str]:
    """The agents that can train on several envs at once (spec ``also_train_on``)."""
    return [name for name, kind in AGENT_KINDS.items() if kind.vector_training]


def agent_kind(name: str) -> AgentKind:
    if name not in AGENT_KINDS:
        raise ConfigError(
            f"agent = {name!r} is invalid; allowed: one of {', '.join(AGENT_KINDS)} (an agent of your own must be registered "
            "at the top level of a module the run imports)"
        )
    return AGENT_KINDS[name]


for kind in (DQNKind(), SvoDQNKind(), PQNKind(), QLearningKind(), *(RuleKind(n, r) for n, r in RULES.items()), NativeKind()):
    register(kind)
