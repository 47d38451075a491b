"""Shipped agents: made from a real (tiny) run, loaded back, executed; missing/corrupt files fail
with the command that makes them."""

import dataclasses
import json
import os

import jax
import numpy as np
import pytest

from ebt_jax import shipped
from ebt_jax.results import experiments as ex
from ebt_jax.shipped import make


@pytest.fixture(scope="module")
def made(tiny_table1, tmp_path_factory):
    runs = tiny_table1["table"]["runs"]
    d32 = tmp_path_factory.mktemp("shipped32")
    d16 = tmp_path_factory.mktemp("shipped16")
    for agent, src in (("higl", "higl"), ("ebt", "higl_safe")):
        run = runs[src]["run_dir"]
        make.main(["--run", run, "--agent", agent, "--out-dir", str(d32), "--rtol", "0"])
        make.main(["--run", run, "--agent", agent, "--out-dir", str(d16), "--replay-sample", "64"])
    return {"runs": runs, "d32": str(d32), "d16": str(d16)}


def _leaves(state):
    leaves = {
        jax.tree_util.keystr(p): np.asarray(x)
        for p, x in jax.tree_util.tree_leaves_with_path(state)
    }
    # replay observations are a view of the buffer's flat rows, not a leaf of their own
    leaves[shipped.REPLAY_OBS] = np.asarray(state.agent.low_buf.data.obs)
    return leaves


def test_round_trip_keeps_the_execution_leaves(made):
    run = ex.load_run(made["runs"]["higl_safe"]["run_dir"])
    orig = _leaves(run.state)
    for directory, exact in ((made["d32"], True), (made["d16"], False)):
        s = shipped.load_shipped("ebt", directory)
        assert s.config.agent.name == "higl_safe" and s.config.num_seeds == 2
        assert s.meta["steps"] == 400 and s.meta["seeds"] == [0, 1]
        params = [p for p in s.params if p.startswith(shipped.PARAM_PREFIXES)]
        assert params and all(p in orig for p in params)
        for p in params:
            if exact:
                np.testing.assert_array_equal(s.params[p], orig[p])
            else:
                np.testing.assert_allclose(s.params[p], orig[p], atol=1e-3 * np.abs(orig[p]).max())
        if not exact:
            assert any(e["stored_dtype"] == "float16" for e in s.meta["leaves"])
            n = s.params[shipped.REPLAY_OBS].shape[1]
            assert 1 <= n <= 64
            size = int(orig[".agent.low_buf.size"][0])
            idx = np.unique(np.linspace(0, size - 1, min(size, 64)).round().astype(int))[:n]
            np.testing.assert_allclose(
                s.params[shipped.REPLAY_OBS][0],
                orig[shipped.REPLAY_OBS][0, idx],
                rtol=1e-3,
                atol=1e-3,
            )


def test_shipped_agent_executes_like_the_checkpoint(made, tiny_table1):
    """float32 shipped leaves + fresh init elsewhere = the same episodes as the full checkpoint."""
    goals = np.asarray(tiny_table1["cfg"].goals, np.float32)
    run = ex.load_run(made["runs"]["higl"]["run_dir"])
    ship = ex.load_shipped_run("higl", made["d32"])
    a = ex.policy_executor(run.trainer, run.state, goals, 3, 7)
    b = ex.policy_executor(ship.trainer, ship.state, goals, 3, 7)
    for k in ("success", "violations", "steps"):
        np.testing.assert_array_equal(a[k], b[k])


def test_table1_from_shipped_agents(made, tmp_path, tiny_table1):
    cfg = ex.Table1Config(
        agents=("ebt",),
        shipped=True,
        shipped_dir=made["d16"],
        episodes_per_goal=2,
        goals=tiny_table1["cfg"].goals,
        out_dir=str(tmp_path),
    )
    out = ex.run_table1(cfg, log=lambda s: None)  # the EBT row: the real Fig. 3 tree
    assert out["table"]["runs"]["ebt"]["run_dir"].startswith("shipped:")
    assert out["table"]["runs"]["ebt"]["executor"] == "tree"
    assert out["table"]["runs"]["ebt"]["agent_trained"] == "higl_safe"
    assert out["table"]["steps"] == 400 and out["table"]["preset"] == "tiny"


def test_missing_shipped_agent_names_the_command(tmp_path):
    with pytest.raises(shipped.ShippedAgentError, match="python -m ebt_jax.shipped.make"):
        shipped.load_shipped("higl_safe", str(tmp_path))


@pytest.mark.parametrize("damage", ["truncate", "flip"])
def test_corrupt_shipped_agent_names_the_command(made, tmp_path, damage):
    data = open(shipped.path_for("higl", made["d16"]), "rb").read()
    if damage == "truncate":
        data = data[: len(data) // 2]
    else:  # a checksum mismatch: one array's bytes changed, the file still a valid npz
        with np.load(shipped.path_for("higl", made["d16"])) as z:
            arrays = {k: z[k] for k in z.files}
        meta = json.loads(bytes(arrays["meta"]).decode())
        key = meta["leaves"][0]["key"]
        arrays[key] = arrays[key] + np.asarray(1, arrays[key].dtype)
        np.savez(tmp_path / "higl.npz", **arrays)
        data = None
    if data is not None:
        (tmp_path / "higl.npz").write_bytes(data)
    with pytest.raises(shipped.ShippedAgentError, match="corrupt.*python -m ebt_jax.shipped.make"):
        shipped.load_shipped("higl", str(tmp_path))


def test_maker_refuses_a_run_of_another_agent(made, tmp_path):
    with pytest.raises(ValueError, match="cannot be shipped as 'higl_safe'"):
        make.main(["--run", made["runs"]["higl"]["run_dir"], "--agent", "higl_safe",
                   "--out-dir", str(tmp_path)])  # fmt: skip
    assert not os.listdir(tmp_path)


def test_a_loaded_run_executes_on_another_backend(made):
    """`--backend`: the same learned state, a trainer whose env differs only in its backend."""
    run = ex.load_shipped_run("ebt", made["d16"])
    assert run.trainer.cfg.env.backend == "kinematic"
    assert ex.on_backend(run, None) is run and ex.on_backend(run, "kinematic") is run
    moved = ex.on_backend(run, "mjx")
    assert moved.state is run.state and moved.trained_backend == "kinematic"
    assert moved.trainer.env.config.backend == "mjx"
    assert dataclasses.replace(moved.trainer.cfg.env, backend="kinematic") == run.trainer.cfg.env
    labels = ex.run_labels(moved)
    assert (labels["backend"], labels["trained_backend"]) == ("mjx", "kinematic")
    with pytest.raises(ValueError, match="env.backend='brax': must be one of"):
        ex.on_backend(run, "brax")


def test_a_loaded_run_executes_in_a_chosen_mjx_physics(made):
    """`--physics`: on MJX, the variant with its own Newton caps; refused off MJX."""
    run = ex.load_shipped_run("ebt", made["d16"])
    moved = ex.on_backend(run, "mjx", "merged")
    env = moved.trainer.env.config
    assert (env.backend, env.physics) == ("mjx", "merged")
    assert env.solver_iterations is None and env.solver_ls_iterations is None
    assert moved.state is run.state and moved.trained_backend == "kinematic"
    assert ex.run_labels(moved)["physics"] == {
        "physics": "merged",
        "solver_iterations": None,
        "solver_ls_iterations": None,
    }
    assert ex.run_labels(run)["physics"] is None  # the twin has no physics variant
    with pytest.raises(ValueError, match="is MJX physics"):
        ex.on_backend(run, None, "merged")
    with pytest.raises(ValueError, match="add --backend mjx"):
        ex.Table1Config(agents=("higl",), shipped=True, physics="merged").validate()


def test_table1_executes_shipped_agents_on_mjx_with_the_shield(made, tmp_path, tiny_table1):
    """The shipped (twin-trained) agent and its shielded row executed on MJX in the chosen
    physics: the rows say where they ran, the note is kept."""
    cfg = ex.Table1Config(
        agents=("higl",),
        shipped=True,
        shipped_dir=made["d16"],
        episodes_per_goal=1,
        goals=((3.0, 0.0),),
        out_dir=str(tmp_path),
        backend="mjx",
        physics="rk4_shared_contacts",
        shield=True,
        note="one episode",
    )
    table = ex.run_table1(cfg, log=lambda s: None)["table"]
    assert set(table["agents"]) == {"higl", "higl_shield"}
    assert table["backend"] == "mjx" and table["note"] == "one episode"
    assert table["physics"]["physics"] == "rk4_shared_contacts"
    for row in ("higl", "higl_shield"):
        assert table["runs"][row]["trained_backend"] == "kinematic"
        # one episode per goal and seed of the shipped run
        assert table["agents"][row]["episodes"] == table["runs"][row]["seeds"] == 2
    assert table["runs"]["higl_shield"]["shield"] is True
