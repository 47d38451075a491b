"""One tiny Table I run (higl and higl_safe trained on the tiny preset, 2 seeds) shared by the
Table I, Fig. 5 and shipped-agent tests, so the trainings compile once per session."""

import pytest

from ebt_jax.results import experiments as ex

# (0, 8) is the paper's evaluation goal; the two goals near the start are reached by untrained
# agents often enough that timesteps to goal and success rates are real numbers, not n/a.
TEST_GOALS = ((0.0, 8.0), (2.3, 1.2), (3.0, 0.0))


def tree_stand_in(trainer, state, goals, episodes, seed):
    """Stand-in for the Fig. 3 tree executor (ebt_jax.agents.ebt, another branch): the policy
    executor, so the EBT row's plumbing is tested end to end; rows are labelled by executor_fn."""
    return ex.policy_executor(trainer, state, goals, episodes, seed)


@pytest.fixture(scope="session")
def tiny_table1(tmp_path_factory):
    root = tmp_path_factory.mktemp("table1")
    cfg = ex.Table1Config(
        preset="tiny",
        seeds=2,
        episodes_per_goal=4,
        goals=TEST_GOALS,
        runs_dir=str(root / "runs"),
        out_dir=str(root / "results"),
    )
    out = ex.run_table1(cfg, executors={"tree": tree_stand_in}, log=lambda s: None)
    return {"cfg": cfg, "root": root, **out}
