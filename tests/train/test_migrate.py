"""Migration of pre-cut run directories: the old layout's numbers land unchanged in the new one."""

import jax
import numpy as np
from jax.flatten_util import ravel_pytree

from ebt_jax.migrate import migrate_state
from ebt_jax.rl import networks
from ebt_jax.train import Trainer, preset, seed_keys


def _old_layout(state) -> dict:
    """The same state as the pre-cut code stored it (written here independently of migrate.py):
    per-head critics, per-leaf Adam moments, replay items as named fields."""

    def per_seed(s):
        def td3(t):
            twin = lambda p: networks.unstack_twin(p)  # noqa: E731
            _, unravel_actor = ravel_pytree(t.actor_params)
            _, unravel_critic = ravel_pytree(t.critic_params)
            moments = lambda o, unravel: {  # noqa: E731
                "count": o.count,
                "mu": unravel(o.mu),
                "nu": unravel(o.nu),
            }
            return {
                "actor_params": t.actor_params,
                "target_actor_params": t.target_actor_params,
                "critic_params": twin(t.critic_params),
                "target_critic_params": twin(t.target_critic_params),
                "actor_opt_state": moments(t.actor_opt_state, unravel_actor),
                "critic_opt_state": {
                    "count": t.critic_opt_state.count,
                    "mu": twin(unravel_critic(t.critic_opt_state.mu)),
                    "nu": twin(unravel_critic(t.critic_opt_state.nu)),
                },
                "step": t.step,
            }

        def flat_adam(params, opt):
            _, unravel = ravel_pytree(params)
            return [{"count": opt[0].count, "mu": unravel(opt[0].mu), "nu": unravel(opt[0].nu)}]

        a = s.agent
        return {
            "agent": {
                "low": td3(a.low),
                "high": td3(a.high),
                "rnd": {
                    "predictor": a.rnd.predictor,
                    "target": a.rnd.target,
                    "opt_state": flat_adam(a.rnd.predictor, a.rnd.opt_state),
                },
                "novel": {n: getattr(a.novel, n) for n in ("points", "obs", "scores", "count")},
                "adj": {
                    "params": a.adj.params,
                    "opt_state": flat_adam(a.adj.params, a.adj.opt_state),
                    "adjacency": a.adj.adjacency,
                    "visited": a.adj.visited,
                },
                "low_buf": {
                    "data": a.low_buf.data._asdict(),
                    "size": a.low_buf.size,
                    "position": a.low_buf.position,
                },
                "high_buf": {
                    "data": a.high_buf.data._asdict(),
                    "size": a.high_buf.size,
                    "position": a.high_buf.position,
                },
            },
            "key": s.key,
        }

    return jax.vmap(per_seed)(state)


def test_migrated_state_equals_the_state_it_came_from():
    cfg = preset("tiny", "higl_safe", num_seeds=2)
    trainer = Trainer(cfg, log=lambda s: None)
    state = trainer.init_state()
    # a chunk of training, so optimizer moments, buffers and counters are not at their init
    state, _ = trainer._run_chunk(state, jax.numpy.int32(0))
    state = jax.device_get(state)
    old = jax.tree.map(np.asarray, _old_layout(state))
    template = jax.eval_shape(trainer._init, seed_keys(cfg))
    migrated = jax.device_get(migrate_state(old, template))
    same = jax.tree.map(lambda a, b: np.array_equal(a, b), state, migrated)
    assert all(jax.tree.leaves(same))
