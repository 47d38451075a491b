"""The joint program (ebt_jax.train.joint): every registered AgentConfig agent x seeds as one
compiled program, each run equal to the same run trained alone."""

import dataclasses
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ebt_jax.agents.registry import agent_names
from ebt_jax.train import HostConfig, Trainer, joint, preset

# per-run equality: the joint program's dot products over the 15-wide observation (zeros where a
# run observes fewer dimensions) may round differently from the run's own 7-wide ones
RTOL, ATOL = 1e-4, 1e-5


def _cfgs(steps=400):
    return [preset("tiny", a, num_seeds=2, total_steps=steps) for a in agent_names()]


@pytest.fixture(scope="module")
def joint_and_alone(tmp_path_factory):
    """Every agent's tiny run (2 seeds, one chunk) trained as one program, and alone."""
    root = tmp_path_factory.mktemp("joint")
    cfgs = _cfgs()
    # joint first: every standalone program below is traced after the joint one in the same
    # process (a module-level array made inside the joint trace once broke the EBT's here)
    runs = [(c, HostConfig(out_dir=str(root / "joint" / c.agent.name))) for c in cfgs]
    trainer = joint.JointTrainer(runs, log=lambda s: None)
    together = trainer.fit()
    alone = [
        Trainer(
            c, HostConfig(out_dir=str(root / "alone" / c.agent.name)), log=lambda s: None
        ).fit()[1]
        for c in cfgs
    ]
    return cfgs, trainer, together, alone, root


def test_each_run_equals_the_run_trained_alone(joint_and_alone):
    cfgs, _, together, alone, _ = joint_and_alone
    assert len({c.agent.safe for c in cfgs}) == 2, "the test needs a safe and a plain agent"
    for cfg, hj, ha in zip(cfgs, together, alone, strict=True):
        assert len(hj) == len(ha) == cfg.num_chunks
        for rj, ra in zip(hj, ha, strict=True):
            assert set(rj) == set(ra), cfg.agent.name
            for name in ra:
                if name == "wall_s":
                    continue
                np.testing.assert_allclose(
                    np.asarray(rj[name], float),
                    np.asarray(ra[name], float),
                    rtol=RTOL,
                    atol=ATOL,
                    err_msg=f"{cfg.agent.name}: {name}",
                )


def test_checkpoints_are_each_runs_own(joint_and_alone):
    """A jointly trained run's checkpoint restores into the run's own program, with parameters
    equal to the run trained alone (so eval, Table I and --resume read it as any run)."""
    cfgs, _, _, _, root = joint_and_alone
    for cfg in cfgs:
        states = [
            Trainer(cfg, HostConfig(out_dir=str(root / where / cfg.agent.name))).restore()
            for where in ("joint", "alone")
        ]
        assert states[0][1] == states[1][1] == cfg.num_chunks
        a, b = (s[0].agent.low.actor_params for s in states)
        for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
            np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=RTOL, atol=ATOL)


def test_pad_and_unpad_are_inverse(joint_and_alone):
    """A plain run's state grown to the joint shapes and back is the same state, and the
    inserted entries are zero."""
    cfgs, trainer, _, _, root = joint_and_alone
    r = next(i for i, c in enumerate(cfgs) if not c.agent.safe)
    own = trainer.trainers[r].restore()[0]
    grown = joint.pad_state(own, trainer.state_like, trainer.obs_sizes[r])
    kernel = grown.agent.rnd.predictor["params"]["Dense_0"]["kernel"]
    n = trainer.obs_sizes[r]
    assert kernel.shape[1] > n and not np.any(np.asarray(kernel[:, n:]))
    back = joint.unpad_state(grown, trainer.own_like[r], n)
    for x, y in zip(jax.tree.leaves(own), jax.tree.leaves(back), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_runs_that_differ_in_more_than_values_are_refused():
    a, b = _cfgs()[:2]
    other = dataclasses.replace(b, agent=dataclasses.replace(b.agent, critic_lr=3e-3))
    with pytest.raises(ValueError, match="differ in \\['agent.critic_lr'\\]"):
        joint.check_joinable([a, other])
    longer = dataclasses.replace(b, total_steps=2 * b.total_steps)
    with pytest.raises(ValueError, match="total_steps"):
        joint.check_joinable([a, longer])
    with pytest.raises(ValueError, match="at least one"):
        joint.check_joinable([])


def test_run_values():
    cfgs = _cfgs()
    plain = next(c for c in cfgs if not c.agent.safe)
    safe = next(c for c in cfgs if c.agent.safe)
    v = joint.run_values(plain, 15, 7)
    assert float(v.C_low) == float(v.C_sg) == 0.0
    assert np.asarray(v.obs_mask).tolist() == [1.0] * 7 + [0.0] * 8
    w = joint.run_values(safe, 15, 15)
    assert float(w.C_low) == safe.agent.C_low and float(w.C_sg) == safe.agent.C_sg
    assert float(w.landmark_clearance) == safe.agent.landmark_clearance
    assert np.asarray(w.obs_mask).all()
    union = joint.union_config(cfgs)
    assert union.agent.safe and union.env.sensors


def test_sweep_one_program_dry_run(tmp_path):
    from ebt_jax.results import sweep as sw

    cfg = sw.SweepConfig(
        presets=("tiny",), seeds=2, out_dir=str(tmp_path), one_program=True, dry_run=True
    )
    out = sw.run_sweep(cfg, log=lambda s: None)
    assert [len(g) for g in out["groups"]] == [len(agent_names())]
    assert not os.path.exists(os.path.join(tmp_path, "sweep.json"))
    plain = sw.SweepConfig(presets=("tiny",), seeds=2, out_dir=str(tmp_path), dry_run=True)
    assert len(sw.run_sweep(plain, log=lambda s: None)["groups"]) == len(agent_names())


def test_values_are_traced_not_compiled_in():
    """One program: the per-run values are inputs of the chunk, not constants (two value sets,
    one trace)."""
    cfgs = _cfgs()
    union, values, run_chunk, like = joint.make_joint_train(cfgs)
    one = jax.tree.map(lambda v: jax.ShapeDtypeStruct(v.shape[1:], v.dtype), values)  # one run's
    jaxpr = jax.make_jaxpr(run_chunk)(one, like, jax.ShapeDtypeStruct((), jnp.int32))
    n_values = len(jax.tree.leaves(one))
    assert len(jaxpr.in_avals) == n_values + len(jax.tree.leaves(like)) + 1
