"""The training EBT (docs/design.md#agents): higl_safe's episode-end learning process as a behavior tree of
``ebt_jax.bt`` nodes whose leaves are HIGL's learning steps, ticked once per episode end inside
the compiled training loop.

The tree (``training_tree``; optional leaves follow the agent config, as HIGL's schedule does)::

    Sequence EpisodeEnd
    ├── StoreEpisode                      low transitions + k-step segments into replay
    ├── UpdateNovelty                     RND-scored states into the novelty store (if novelty)
    ├── UpdateLowAndRND | UpdateLow       the controller's TD3 steps (+ RND's when fused)
    ├── Fallback HighLevel
    │   ├── Sequence PlannerHigh [PlannerOn?, UpdateHighWithLandmarks]
    │   └── UpdateHighNoPlanner           manager steps before the planner starts
    ├── AddTrajectories                   adjacency labels of the episode
    ├── Fallback Adjacency [NotAdjacencyTime?, RetrainAdjacency]
    └── UpdateRND                         (if novelty and not fused with the controller loop)

Every leaf calls the one definition of its step in ``ebt_jax.agents.higl.learner``, in the order
``learner.learn`` runs them, with the same keys, so training through the tree gives the same
parameters as the plain higl_safe loop. The tree is memoryless per episode: its state is
re-initialised every tick, so its statuses never carry a seed axis. It is ticked with
``bt.tick_batch`` over a batch of one, where every leaf whose tick status is not static is one
``lax.cond`` (the unbatched ``bt.tick`` of a concrete program evaluates every leaf and selects,
which would retrain the adjacency net every episode); its predicate comes from the condition leaves, which read the unbatched
``global_step``, so under the trainer's seed ``vmap`` the expensive leaves (RetrainAdjacency, the
planner's high update) stay real conditionals and run only on the episodes that tick them.

Per-episode metrics: ``learner.learn``'s, plus ``"tree/<Action>"`` = 1.0 when that learning leaf
ran this episode (the chunk metric, a mean over episodes, is the fraction that ran it).
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
from flax import struct

from ebt_jax import bt
from ebt_jax.agents.higl import HIGLAgent, HIGLState, learner, make_higl
from ebt_jax.agents.types import Episode


def _success() -> jax.Array:
    """SUCCESS as a leaf's int8 status, made when the leaf runs: a module-level array would be a
    tracer of whatever trace was active when this module was first imported (the joint program
    imports it inside its trace), leaked into every later program."""
    return jnp.int8(int(bt.Status.SUCCESS))


@struct.dataclass
class TrainingBlackboard:
    """What the training tree's leaves read and write during one episode end (one seed)."""

    # the agent's learned state (parameters, optimizers, replay buffers)
    state: HIGLState
    # the episode just collected, every leaf [T, N, ...]
    episode: Episode
    # env steps per seed after this episode, int32 [] (unbatched under the seed vmap)
    global_step: jax.Array
    # keys of the controller, manager, adjacency and RND steps (``learner.learn_keys``)
    keys: tuple[jax.Array, jax.Array, jax.Array, jax.Array]
    # StoreEpisode's statistics (scalars)
    stats: dict
    # the controller's metrics, means over its schedule.low steps
    low: dict
    # the manager's metrics, means over its schedule.high steps
    high: dict
    # RetrainAdjacency's last-epoch loss, float32 [] (NaN when it did not run)
    adj_loss: jax.Array
    # RND loss, mean over its schedule.rnd steps (0 without novelty)
    rnd_loss: jax.Array


def _take(old: HIGLState, new: HIGLState, *fields: str) -> HIGLState:
    """``old`` with ``fields`` from ``new``: a leaf writes only the state it updates, so the other
    fields (the replay buffers) pass through the tick untouched."""
    return old.replace(**{f: getattr(new, f) for f in fields})


def training_leaves(agent: HIGLAgent) -> dict[str, bt.Condition | bt.Action]:
    """The training tree's leaves by name, each over a :class:`TrainingBlackboard`."""

    def store_episode(b):
        state, stats = learner.store_episode(agent, b.state, b.episode)
        return _success(), b.replace(
            state=_take(b.state, state, "low_buf", "high_buf"), stats=stats
        )

    def update_novelty(b):
        with jax.named_scope("rnd"):
            obs = b.episode.obs.reshape(-1, b.episode.obs.shape[-1])
            state = learner.update_novel_store(agent, b.state, obs)
        return _success(), b.replace(state=_take(b.state, state, "novel"))

    def update_low(b):
        k_low, _, _, k_rnd = b.keys
        state, low_m, rnd_loss = learner.update_low_and_rnd(agent, b.state, k_low, k_rnd)
        if rnd_loss is None:
            return _success(), b.replace(state=_take(b.state, state, "low"), low=low_m)
        return _success(), b.replace(
            state=_take(b.state, state, "low", "rnd"), low=low_m, rnd_loss=rnd_loss
        )

    def update_high(planner_on: bool):
        def fn(b):
            state, high_m = learner.update_high_steps(agent, b.state, b.keys[1], planner_on)
            return _success(), b.replace(state=_take(b.state, state, "high"), high=high_m)

        return fn

    def add_trajectories(b):
        state = learner.add_trajectories(agent, b.state, b.episode)
        return _success(), b.replace(state=_take(b.state, state, "adj"))

    def retrain_adjacency(b):
        state, loss = learner.retrain_adjacency(agent, b.state, b.keys[2])
        return _success(), b.replace(state=_take(b.state, state, "adj"), adj_loss=loss)

    def update_rnd(b):
        state, losses = learner.update_rnd_steps(agent, b.state, b.keys[3])
        return _success(), b.replace(state=_take(b.state, state, "rnd"), rnd_loss=losses)

    leaves = [
        bt.Action("StoreEpisode", store_episode),
        bt.Action("UpdateNovelty", update_novelty),
        bt.Action("UpdateLowAndRND" if learner.fuses_rnd(agent) else "UpdateLow", update_low),
        bt.Condition("PlannerOn?", lambda b: learner.planner_on(agent, b.global_step)),
        bt.Action("UpdateHighWithLandmarks", update_high(True)),
        bt.Action("UpdateHighNoPlanner", update_high(False)),
        bt.Action("AddTrajectories", add_trajectories),
        bt.Condition("NotAdjacencyTime?", lambda b: ~learner.adjacency_due(agent, b.global_step)),
        bt.Action("RetrainAdjacency", retrain_adjacency),
        bt.Action("UpdateRND", update_rnd),
    ]
    return {leaf.name: leaf for leaf in leaves}


def training_tree(agent: HIGLAgent) -> bt.Node:
    """The training EBT of ``agent``'s schedule (module docstring); novelty leaves only when the
    config uses novelty, a separate UpdateRND only when RND is not fused with the controller."""
    leaf = training_leaves(agent)
    novelty, fused = learner.uses_novelty(agent), learner.fuses_rnd(agent)
    children = [leaf["StoreEpisode"]]
    if novelty:
        children.append(leaf["UpdateNovelty"])
    children += [
        leaf["UpdateLowAndRND" if fused else "UpdateLow"],
        bt.Fallback(
            "HighLevel",
            [
                bt.Sequence("PlannerHigh", [leaf["PlannerOn?"], leaf["UpdateHighWithLandmarks"]]),
                leaf["UpdateHighNoPlanner"],
            ],
        ),
        leaf["AddTrajectories"],
        bt.Fallback("Adjacency", [leaf["NotAdjacencyTime?"], leaf["RetrainAdjacency"]]),
    ]
    if novelty and not fused:
        children.append(leaf["UpdateRND"])
    return bt.Sequence("EpisodeEnd", children)


@dataclasses.dataclass(frozen=True, eq=False)
class EBTTrainingAgent(HIGLAgent):
    """higl_safe whose episode-end learning is the training EBT (its acting, execution, state
    and checkpoints are HIGLAgent's). Implements :class:`ebt_jax.agents.types.Agent`."""

    # the training tree compiled over this agent's learning steps (``training_tree``)
    program: bt.Program | None = None

    def __post_init__(self):
        if self.program is None:
            raise ValueError("EBTTrainingAgent: build it with from_higl (needs its program)")

    @classmethod
    def from_higl(cls, higl: HIGLAgent) -> EBTTrainingAgent:
        """The training-EBT agent over ``higl``'s config, env, configs and schedule."""
        fields = {f.name: getattr(higl, f.name) for f in dataclasses.fields(HIGLAgent)}
        return cls(**fields, program=bt.compile(training_tree(higl)))

    @property
    def actions(self) -> tuple[str, ...]:
        """Names of the tree's learning leaves (its Actions), pre-order."""
        leaves = self.program.leaves.leaves
        return tuple(leaf.name for leaf in leaves if isinstance(leaf, bt.Action))

    def tick(self, state, episode, key, global_step):
        """One tick of the training tree: ``(root status int8 [], blackboard, trace)`` with the
        trace of a batch of one (``trace.ticked`` bool [1, nodes])."""
        bb = self._blackboard(state, episode, key, global_step)
        one = jax.tree.map(lambda x: x[None], bb)
        tree = jax.vmap(lambda _: bt.init(self.program))(jnp.arange(1))
        root, _, one, trace = bt.tick_batch(self.program, tree, one)
        return root[0], jax.tree.map(lambda x: x[0], one), trace

    def learn(self, state, episode, key, global_step):
        _, bb, trace = self.tick(state, episode, key, global_step)
        metrics = learner.learn_metrics(
            bb.stats,
            bb.low,
            bb.high,
            bb.adj_loss,
            bb.rnd_loss if learner.uses_novelty(self) else None,
        )
        names = list(self.program.node_names)
        for name in self.actions:
            metrics[f"tree/{name}"] = trace.ticked[0, names.index(name)].astype(jnp.float32)
        return bb.state, metrics

    def _blackboard(self, state, episode, key, global_step) -> TrainingBlackboard:
        """The blackboard before the tick: metric fields zero-filled in the leaves' shapes."""
        keys = learner.learn_keys(key)
        zeros = functools.partial(jax.tree.map, lambda s: jnp.zeros(s.shape, s.dtype))
        _, stats = jax.eval_shape(functools.partial(learner.store_episode, self), state, episode)
        _, low, _ = jax.eval_shape(
            functools.partial(learner.update_low_and_rnd, self), state, keys[0], keys[3]
        )
        _, high = jax.eval_shape(
            functools.partial(learner.update_high_steps, self, planner_on=False),
            state,
            keys[1],
        )
        return TrainingBlackboard(
            state=state,
            episode=episode,
            global_step=jnp.asarray(global_step, jnp.int32),
            keys=keys,
            stats=zeros(stats),
            low=zeros(low),
            high=zeros(high),
            adj_loss=jnp.float32(jnp.nan),
            rnd_loss=jnp.zeros((), jnp.float32),
        )


def make_ebt(cfg, env) -> EBTTrainingAgent:
    """The EBT agent of a run config (``ebt_jax.train.TrainConfig``) in ``env``: higl_safe's
    components, trained by the training EBT."""
    return EBTTrainingAgent.from_higl(make_higl(cfg, env))
