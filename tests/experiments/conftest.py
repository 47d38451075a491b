"""One tiny Table I run (higl and higl_safe trained on the tiny preset, 2 seeds; the EBT row the
higl_safe checkpoint executed by the real Fig. 3 tree) shared by the Table I, Fig. 5 and
shipped-agent tests, so the trainings compile once per session."""

import pytest

from ebt_jax.results import experiments as ex

# (0, 8) is the paper's evaluation goal; the two goals near the start are reached by untrained
# agents often enough that timesteps to goal and success rates are real numbers, not n/a.
TEST_GOALS = ((0.0, 8.0), (2.3, 1.2), (3.0, 0.0))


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
    # default executors: the EBT row is ebt_jax.agents.ebt.evaluate_tree
    out = ex.run_table1(cfg, log=lambda s: None)
    return {"cfg": cfg, "root": root, **out}
