"""`ebt-jax evolve` end to end on a tiny budget: files every generation, resume, the summary."""

import json
import os

import numpy as np
import pytest

from ebt_jax import bt
from ebt_jax.cli import main
from ebt_jax.evolve import search

TINY = [
    "--population", "6", "--episodes", "1", "--episode-length", "12", "--final-episodes", "1",
    "--goals", "8", "4", "--breeding.elites", "2", "--max-nodes", "17",
]  # fmt: skip


def test_evolve_writes_every_generation_resumes_and_summarises(tmp_path, capsys):
    out, results = str(tmp_path / "run"), str(tmp_path / "evolve.json")
    args = ["evolve", *TINY, "--out-dir", out, "--results", results]
    main([*args, "--generations", "1"])
    for name in ("population.npz", "history.json", "best.json", "best.xml", "best.txt"):
        assert os.path.exists(os.path.join(out, name)), name
    with open(os.path.join(out, "best.json")) as f:
        best = json.load(f)
    genome = search.genome_from_json(best, 17)  # the saved tree is a valid tree
    assert bt.complexity(search.genome_program(genome))["nodes"] == best["nodes"]
    # a second run into the same directory needs --resume
    with pytest.raises(SystemExit, match="--resume"):
        main([*args, "--generations", "2"])
    main([*args, "--generations", "2", "--resume"])
    printed = capsys.readouterr().out
    assert "gen   2/2" in printed and "ETA" in printed and "env-steps/s" in printed
    with open(results) as f:
        summary = json.load(f)
    assert summary["population"] == 6 and summary["generations"] == 2
    assert [h["generation"] for h in summary["history"]] == [0, 1]
    assert summary["history"][1]["wall_s"] > summary["history"][0]["wall_s"]
    assert summary["fig3"]["nodes"] == 17 and summary["fig3"]["depth"] == 6
    best_fit = max(h["best_fitness"] for h in summary["history"])
    assert summary["best"]["fitness"] == pytest.approx(best_fit)
    assert summary["best_ge_fig3"] == (best_fit >= summary["fig3"]["fitness"])
    for key in ("fitness_png", "best_tree_txt", "best_tree_xml"):
        assert os.path.exists(summary[key])
    assert set(summary["final_comparison"]) >= {"best", "fig3", "episodes_per_goal"}
    # the saved population must fit the configuration it resumes
    with pytest.raises(SystemExit, match=r"population of shape \(6, 17\)"):
        main(["evolve", *TINY[2:], "--population", "8", "--out-dir", out, "--resume"])
    np.testing.assert_equal(
        search.load_state(
            os.path.join(out, "population.npz"),
            search.EvolveConfig(population=6, max_nodes=17, breeding=search.op.Breeding(elites=2)),
        )[3],
        2,
    )


def test_fitness_scores_success_violations_size_and_optionally_time():
    """Two trees of the same size that reach every goal without violations: one ends its
    episodes at the goal after 100 of 500 steps, the other runs to the horizon. Without a time
    cost they tie; with steps_weight nu the second costs nu * (500 - 100) / 500 more."""
    import jax.numpy as jnp

    genomes = search.fig3_genome(17)
    two = search.jax.tree.map(lambda x: jnp.stack([x, x]), genomes)
    ones = jnp.ones((1, 2, 3))
    stats = {"success": ones, "violations": 0.0 * ones,
             "steps": jnp.stack([100.0 * ones[:, 0], 500.0 * ones[:, 1]], axis=1)}  # fmt: skip
    untimed = search.fitness_of(stats, two, search.EvolveConfig(), episode_length=500)
    assert untimed["fitness"][0] == untimed["fitness"][1] == pytest.approx(1.0 - 0.01 * 17)
    np.testing.assert_allclose(untimed["steps"], [100.0, 500.0])
    timed = search.fitness_of(stats, two, search.EvolveConfig(steps_weight=0.5), episode_length=500)
    np.testing.assert_allclose(
        timed["fitness"], untimed["fitness"] - 0.5 * np.array([0.2, 1.0]), rtol=1e-6
    )
    stats["violations"] = (
        stats["violations"].at[0, 0, 0].set(3.0)
    )  # 3 violations in one of 3 episodes
    np.testing.assert_allclose(
        search.fitness_of(stats, two, search.EvolveConfig(), 500)["fitness"],
        untimed["fitness"] - np.array([1.0, 0.0]), rtol=1e-6,
    )  # fmt: skip
    with pytest.raises(ValueError, match="steps_weight must be >= 0"):
        search.EvolveConfig(steps_weight=-0.1)
