"""`ebt-jax explain` and `ebt-jax eval --executor tree` on a tiny higl_safe run trained here."""

import json
import os
import re

import jax
import pytest
from _pictures import assert_episode_drawn

from ebt_jax import cli
from ebt_jax.agents.ebt import execute
from ebt_jax.envs import PointMaze
from ebt_jax.results.experiments import run_config
from ebt_jax.train import HostConfig, Trainer, config_json, preset

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope="module")
def safe_run(tmp_path_factory):
    """A 2-seed tiny higl_safe run directory (config.json, checkpoints/, metrics)."""
    out = str(tmp_path_factory.mktemp("cli") / "higl_safe")
    Trainer(
        preset("tiny", "higl_safe", num_seeds=2), HostConfig(out_dir=out), log=lambda s: None
    ).fit()
    return out


def _read(path):
    with open(path) as f:
        return [json.loads(line) for line in f]


def _covered(summary: str) -> list[int]:
    steps = []
    for line in summary.splitlines():
        m = re.match(r"steps? (\d+)(?:–(\d+))?:", line)
        if m:
            steps.extend(range(int(m.group(1)), int(m.group(2) or m.group(1)) + 1))
    return steps


@pytest.mark.parametrize("executor", ["tree", "policy"])
def test_explain_writes_records_and_a_summary_covering_every_step(
    safe_run, tmp_path, capsys, executor
):
    out = tmp_path / executor
    cli.main(["explain", safe_run, "--goal", "3", "6.5", "--executor", executor,
              "--seed", "1", "--out", str(out)])  # fmt: skip
    printed = capsys.readouterr().out
    records = _read(out / "records.jsonl")
    stats = json.loads((out / "stats.json").read_text())
    summary = (out / "summary.txt").read_text()
    assert len(records) == int(stats["steps"]) > 0
    assert sorted(_covered(summary)) == list(range(len(records)))  # every step exactly once
    assert summary.strip() in printed
    maze = PointMaze.from_config(run_config(safe_run).env).maze
    k = run_config(safe_run).agent.k
    assert_episode_drawn(out / "episode.png", maze, records, executor, k, (3.0, 6.5))
    for name in ("records.jsonl", "summary.txt", "episode.png"):
        assert str(out / name) in printed
    if executor == "tree":
        assert set(records[0]["statuses"]) == set(execute.node_names())
        assert "SafeMoveTo" in (out / "trees.txt").read_text()
        assert str(out / "trees.txt") in printed
    else:
        assert "statuses" not in records[0] and not (out / "trees.txt").exists()


@pytest.mark.parametrize(
    "args, message",
    [
        (["--goal", "2", "4"], "wall"),  # inside the U-maze's inner wall
        (["--goal", "50", "0"], "goal"),  # out of bounds
        (["--seed", "2"], "seed index 2"),  # the run has seeds 0 and 1
    ],
)
def test_explain_refuses_bad_input_before_anything_compiles(
    safe_run, tmp_path, monkeypatch, args, message
):
    def no_compile(*a, **k):
        raise AssertionError("compiled before refusing")

    monkeypatch.setattr(jax, "jit", no_compile)
    with pytest.raises(SystemExit, match=message):
        cli.main(["explain", safe_run, "--out", str(tmp_path), *args])
    assert not os.listdir(tmp_path)


def test_tree_is_refused_for_a_higl_run_before_loading(tmp_path, monkeypatch):
    run = tmp_path / "higl"
    run.mkdir()
    (run / "config.json").write_text(config_json(preset("tiny", "higl")))  # no checkpoint needed

    def no_compile(*a, **k):
        raise AssertionError("compiled before refusing")

    monkeypatch.setattr(jax, "jit", no_compile)
    for argv in (
        ["eval", str(run), "--executor", "tree"],
        ["explain", str(run), "--executor", "tree"],
    ):
        with pytest.raises(SystemExit, match="tree executes higl_safe or ebt checkpoints"):
            cli.main(argv)


def test_eval_with_the_tree_executor(safe_run, capsys):
    cli.main(["eval", safe_run, "--executor", "tree", "--episodes", "2", "--goals", "0", "8", "3", "6.5"])  # fmt: skip
    printed = capsys.readouterr().out
    report = json.loads(open(os.path.join(safe_run, "eval_tree.json")).read())
    assert report["executor"] == "tree" and report["agent"] == "higl_safe"
    assert report["goals"] == [[0.0, 8.0], [3.0, 6.5]] and len(report["per_goal"]) == 2
    assert 0.0 <= report["all"]["success_rate"] <= 1.0 and report["stalls"] == 0
    png = os.path.join(safe_run, "eval_tree", "episode.png")
    assert png in printed
    cfg = run_config(safe_run)
    records = _read(os.path.join(safe_run, "eval_tree", "records.jsonl"))
    maze = PointMaze.from_config(cfg.env).maze
    assert_episode_drawn(png, maze, records, "tree", cfg.agent.k, (0.0, 8.0))
    assert "executed by the tree" in printed
    # the default for a higl_safe run is HIGL's evaluation (policy), written beside it
    cli.main(["eval", safe_run, "--episodes", "2", "--goals", "0", "8"])
    assert json.loads(open(os.path.join(safe_run, "eval.json")).read())["executor"] == "policy"
    # --out: the same JSON at a chosen path (e.g. experiments/results/ebt_execution.json)
    out = os.path.join(safe_run, "elsewhere", "ebt_execution.json")
    cli.main(["eval", safe_run, "--episodes", "2", "--goals", "0", "8", "--out", out])
    moved = json.loads(open(out).read())
    assert moved["executor"] == "policy" and moved["backend"] == "kinematic"
    assert moved["walls"] == "higl" and moved["device"] and moved["seeds"] >= 1


def test_help_lists_the_experiment_subcommands(cli_help):
    top_help = cli_help()
    for name in ("train", "eval", "explain", "table1", "figure5", "evolve", "bench"):
        assert name in top_help
    explain_help = cli_help("explain")
    for flag in ("--goal", "--executor", "--seed", "--out"):
        assert flag in explain_help
    table_help = cli_help("table1")
    assert "--episodes-per-goal" in table_help and "--shipped" in table_help


def _fig3_xml(path) -> str:
    from ebt_jax import bt

    path.write_text(bt.to_btcpp_xml(execute.fig3_structure()))
    return str(path)


def test_eval_tree_file_of_fig3_is_fig3_bit_for_bit(safe_run, tmp_path, capsys):
    """`eval --tree FILE` with Fig. 3's own XML: the same numbers as the Fig. 3 executor (exact
    equality), written beside it as eval_tree_<stem>.json, the tree's complexity recorded."""
    tree = _fig3_xml(tmp_path / "fig3.xml")
    args = ["eval", safe_run, "--episodes", "2", "--goals", "0", "8", "3", "6.5", "--seed", "7"]
    cli.main([*args, "--executor", "tree"])
    plain = json.loads(open(os.path.join(safe_run, "eval_tree.json")).read())
    cli.main([*args, "--tree", tree])  # the tree executor, from --tree
    printed = capsys.readouterr().out
    mine = json.loads(open(os.path.join(safe_run, "eval_tree_fig3.json")).read())
    assert mine["per_goal"] == plain["per_goal"] and mine["all"] == plain["all"]
    assert mine["stalls"] == plain["stalls"] and mine["executor"] == "tree"
    assert (
        mine["tree"] == {"file": tree, "nodes": 17, "depth": 6} == {**plain["tree"], "file": tree}
    )
    assert os.path.exists(os.path.join(safe_run, "eval_tree_fig3", "episode.png"))
    assert f"executed by the tree of {tree}" in printed


def test_explain_a_user_tree_records_its_own_nodes(tmp_path, capsys):
    """`explain shipped:higl_safe --tree FILE` on the tree `ebt-jax evolve` wrote: records carry
    that tree's nodes, the summary covers every step once, the trees show it."""
    tree = os.path.join(ROOT, "experiments", "results", "evolve_best.xml")
    out = tmp_path / "explained"
    cli.main(["explain", "shipped:higl_safe", "--backend", "kinematic", "--tree", tree,
              "--goal", "0", "8", "--out", str(out)])  # fmt: skip
    records = _read(out / "records.jsonl")
    names = list(execute.read_tree(tree).node_names)
    assert set(records[0]["statuses"]) == set(names) != set(execute.node_names())
    summary = (out / "summary.txt").read_text()
    assert sorted(_covered(summary)) == list(range(len(records)))
    assert (out / "trees.txt").read_text().startswith("step 0 (acting tick):\n/_/ Parallel")
    assert summary.strip() in capsys.readouterr().out


@pytest.mark.parametrize(
    "argv, message",
    [
        (["explain", "shipped:higl", "--tree", "T"], "tree executes higl_safe or ebt"),
        (["explain", "shipped:higl_safe", "--executor", "policy", "--tree", "T"],
         "--tree is executed by the tree executor"),
        (["explain", "shipped:higl_safe", "--tree", "BAD"], "BAD: <Action ID='Fly'> (root): unknown leaf 'Fly'"),
        (["explain", "shipped:higl_safe", "--tree", "TXT"], "TXT: not BehaviorTree.CPP XML"),
    ],
)  # fmt: skip
def test_bad_tree_options_are_refused_before_anything_compiles(
    tmp_path, monkeypatch, capsys, argv, message
):
    good = _fig3_xml(tmp_path / "fig3.xml")
    bad = tmp_path / "bad.xml"
    bad.write_text(
        '<root BTCPP_format="4"><BehaviorTree ID="T"><Action ID="Fly" /></BehaviorTree></root>'
    )
    txt = os.path.join(ROOT, "experiments", "results", "evolve_best.txt")
    paths = {"T": good, "BAD": str(bad), "TXT": txt}
    argv = [paths.get(a, a) for a in argv]
    message = message.replace("BAD", str(bad)).replace("TXT", txt)

    def no_compile(*a, **k):
        raise AssertionError("compiled before refusing")

    monkeypatch.setattr(jax, "jit", no_compile)
    with pytest.raises(SystemExit) as e:
        cli.main([*argv, "--out", str(tmp_path / "out")])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err
