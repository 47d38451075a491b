"""Table I and Fig. 5 from a pre-registered protocol: exactly its runs, checked, every seed."""

import dataclasses
import json
import os
import shutil

import pytest

from ebt_jax.results import experiments as ex
from ebt_jax.results import protocol as proto
from ebt_jax.results import table1 as tab1


@pytest.fixture(scope="module")
def protocol_root(tiny_table1, tmp_path_factory):
    """The tiny protocol's layout over the shared tiny runs (same preset, seeds and budget)."""
    root = tmp_path_factory.mktemp("protocol")
    for agent in proto.PROTOCOLS["tiny"].trained:
        src = tiny_table1["root"] / "runs" / f"table1_tiny_{agent}"
        os.makedirs(root / "tiny", exist_ok=True)
        os.symlink(src, root / "tiny" / agent)
    return root


def test_protocol_runs_are_the_shared_tiny_runs(protocol_root):
    p = proto.get("tiny", str(protocol_root))
    for agent in p.trained:
        assert proto.check_run(p, agent) == p.run_dir(agent)


@pytest.fixture(scope="module")
def protocol_table(protocol_root, tmp_path_factory):
    """The tiny protocol's Table I (every row executed), written once."""
    out = tmp_path_factory.mktemp("protocol_table")
    cfg = ex.Table1Config(protocol="tiny", protocol_runs_root=str(protocol_root), out_dir=str(out))
    return ex.run_table1(cfg, log=lambda s: None)


def test_table1_from_the_protocol_reports_every_seed_with_statistics_over_runs(protocol_table):
    table = protocol_table["table"]
    p = proto.PROTOCOLS["tiny"]
    assert list(table["agents"]) == [row for row, _ in p.rows]
    assert table["episodes_per_goal"] == p.episodes_per_goal
    sl = table["seed_level"]
    assert sl["unit"].startswith("training run")
    for row in table["agents"]:
        assert sl["agents"][row]["seeds"] == [0, 1]
        per_seed = sl["agents"][row]["violations"]["per_seed"]
        lo, hi = sl["agents"][row]["violations"]["ci95"]
        assert len(per_seed) == 2 and lo <= sl["agents"][row]["violations"]["mean"] <= hi
    assert set(sl["welch"]) == {"higl_vs_higl_safe", "higl_vs_ebt", "higl_safe_vs_ebt"}
    assert os.path.exists(protocol_table["paths"]["json"])
    assert "Over training runs" in open(protocol_table["paths"]["md"]).read()
    # the rows-so-far files of a table in progress are gone once it is complete
    assert not os.path.exists(protocol_table["paths"]["json"].replace(".json", "_partial.json"))


def test_a_table_stopped_mid_way_keeps_the_rows_it_finished(protocol_root, tmp_path):
    def stopped(*args):
        raise KeyboardInterrupt  # e.g. a time limit's signal while the tree row executes

    cfg = ex.Table1Config(protocol="tiny", protocol_runs_root=str(protocol_root),
                          out_dir=str(tmp_path))  # fmt: skip
    with pytest.raises(KeyboardInterrupt):
        ex.run_table1(cfg, executors={"tree": stopped}, log=lambda s: None)
    assert not (tmp_path / "table1_tiny.json").exists()
    partial = json.loads((tmp_path / "table1_tiny_partial.json").read_text())
    assert list(partial["agents"]) == ["higl", "higl_safe"] and partial["pending"] == ["ebt"]
    assert "**Partial table**: rows ebt" in (tmp_path / "table1_tiny_partial.md").read_text()
    assert (tmp_path / partial["records_file"]).exists()


def test_resume_executes_only_the_rows_a_stopped_table_did_not_finish(
    protocol_root, protocol_table, tmp_path
):
    """--resume after a stop: the finished rows come from the rows-so-far files, only the rest
    is executed, and the table is the one the uninterrupted run wrote (no row marked as read;
    the rows-so-far files gone)."""

    def stopped(*args):
        raise KeyboardInterrupt

    def executed_again(*args):
        raise AssertionError("a finished row was executed again")

    cfg = ex.Table1Config(protocol="tiny", protocol_runs_root=str(protocol_root),
                          out_dir=str(tmp_path))  # fmt: skip
    with pytest.raises(KeyboardInterrupt):
        ex.run_table1(cfg, executors={"tree": stopped}, log=lambda s: None)
    lines = []
    out = ex.run_table1(dataclasses.replace(cfg, resume=True),
                        executors={"policy": executed_again}, log=lines.append)  # fmt: skip
    assert any(line.startswith("== resuming") and "higl, higl_safe" in line for line in lines)
    table, full = out["table"], protocol_table["table"]
    assert table["agents"] == full["agents"] and table["p_values"] == full["p_values"]
    assert not any("records_from" in label for label in table["runs"].values())
    assert table["runs"]["higl"]["execution_wall_s"] > 0
    assert not (tmp_path / "table1_tiny_partial.json").exists()
    # a complete table leaves nothing to resume: --resume then executes every row
    with pytest.raises(AssertionError, match="executed again"):
        ex.run_table1(dataclasses.replace(cfg, resume=True),
                      executors={"policy": executed_again}, log=lambda s: None)  # fmt: skip


def test_a_row_read_from_an_earlier_table_of_the_protocol_is_that_table_s_row(
    protocol_root, protocol_table, tmp_path
):
    """--records-from: the HIGL row comes from the earlier table (its run is not even there),
    the other rows are executed again; the table is the one made from every run at once."""
    root = tmp_path / "runs"
    os.makedirs(root / "tiny")
    os.symlink(protocol_root / "tiny" / "higl_safe", root / "tiny" / "higl_safe")
    earlier = protocol_table["paths"]["json"]
    cfg = ex.Table1Config(protocol="tiny", protocol_runs_root=str(root), out_dir=str(tmp_path),
                          records_from=f"higl={earlier}")  # fmt: skip
    out = ex.run_table1(cfg, log=lambda s: None)
    table, full = out["table"], protocol_table["table"]
    assert list(table["agents"]) == list(full["agents"])
    assert table["agents"] == full["agents"] and table["p_values"] == full["p_values"]
    assert table["runs"]["higl"]["records_from"] == earlier
    assert "records_from" not in table["runs"]["higl_safe"]
    assert table["device"] == full["device"] == table["runs"]["ebt"]["device"]
    assert f"Row higl read from {earlier}" in open(out["paths"]["md"]).read()


def test_a_row_from_an_earlier_table_must_be_the_protocol_s_row(protocol_table, tmp_path):
    """A row whose labels or evaluation are not the protocol's is refused in one line, before
    any run is read; every row may come from earlier tables (then nothing is executed)."""
    table = json.loads(open(protocol_table["paths"]["json"]).read())
    records = os.path.join(os.path.dirname(protocol_table["paths"]["json"]), table["records_file"])
    shutil.copy(records, tmp_path / table["records_file"])

    def read(edit=None, rows=("higl", "higl_safe", "ebt")):
        changed = json.loads(json.dumps(table))
        if edit:
            edit(changed)
        path = tmp_path / "t.json"
        path.write_text(json.dumps(changed))
        cfg = ex.Table1Config(protocol="tiny", protocol_runs_root=str(tmp_path / "none"),
                              out_dir=str(tmp_path), name="again",
                              records_from=tuple(f"{r}={path}" for r in rows))  # fmt: skip
        return ex.run_table1(cfg, log=lambda s: None)["table"]

    assert read()["agents"] == table["agents"]
    edits = {
        "has steps 200": lambda t: t["runs"]["higl"].update(steps=200),
        "has seeds 1": lambda t: t["runs"]["ebt"].update(seeds=1),
        "has executor 'policy'": lambda t: t["runs"]["ebt"].update(executor="policy"),
        "has eval_seed 7": lambda t: t.update(eval_seed=7),
        "has no row 'higl'": lambda t: t["runs"].pop("higl"),
    }
    for message, edit in edits.items():
        with pytest.raises(ValueError, match=message) as e:
            read(edit)
        assert "\n" not in str(e.value)
    with pytest.raises(ValueError, match="not rows of protocol tiny"):
        read(rows=("higl", "higl_shield"))
    with pytest.raises(FileNotFoundError, match="no table"):
        ex.run_table1(ex.Table1Config(protocol="tiny", records_from="higl=missing.json"))


def test_a_run_that_differs_from_the_protocol_is_refused_in_one_line(protocol_root, tmp_path):
    root = tmp_path / "runs"
    shutil.copytree(protocol_root / "tiny", root / "tiny", symlinks=False)
    path = root / "tiny" / "higl" / "config.json"
    cfg = json.loads(path.read_text())
    cfg["agent"]["critic_lr"] = 5e-3
    path.write_text(json.dumps(cfg))
    with pytest.raises(ValueError, match=r"does not match it in agent\.critic_lr") as e:
        ex.run_table1(ex.Table1Config(protocol="tiny", protocol_runs_root=str(root)))
    assert "\n" not in str(e.value)
    # a missing run is an error, not a smaller table
    shutil.rmtree(root / "tiny" / "higl_safe")
    with pytest.raises(FileNotFoundError, match="higl_safe is missing"):
        proto.check_run(proto.get("tiny", str(root)), "higl_safe")


def test_an_unfinished_run_is_refused(protocol_root, tmp_path):
    root = tmp_path / "runs"
    shutil.copytree(protocol_root / "tiny", root / "tiny", symlinks=False)
    metrics = root / "tiny" / "higl" / "metrics_seed0.jsonl"
    metrics.write_text(metrics.read_text().splitlines()[0] + "\n")
    with pytest.raises(ValueError, match="has reached 200 of its 400 steps"):
        proto.check_run(proto.get("tiny", str(root)), "higl")


def test_figure5_from_the_protocol_reads_its_trained_runs(protocol_root, tmp_path):
    cfg = ex.Figure5Config(
        protocol="tiny", protocol_runs_root=str(protocol_root), out=str(tmp_path)
    )
    result = ex.run_figure5(cfg, log=lambda s: None)["result"]
    assert set(result["agents"]) == set(proto.PROTOCOLS["tiny"].trained)
    assert os.path.exists(tmp_path / "figure5_tiny.json")


def test_gpu_paper_script_dry_run_on_the_tiny_protocol(protocol_root, tmp_path):
    """scripts/gpu_paper.sh, every piece, on the CPU over the tiny protocol's (finished) runs:
    the estimate, the status, Table I, Fig. 5 and the shipped agent land in $OUT."""
    import subprocess

    repo = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    env = {**os.environ, "PROTOCOL": "tiny", "PIECE": "all", "RUNS": str(protocol_root),
           "OUT": str(tmp_path), "JAX_PLATFORMS": "cpu", "SHIP": "ebt"}  # fmt: skip
    out = subprocess.run(
        ["bash", "scripts/gpu_paper.sh"], cwd=repo, env=env, capture_output=True, text=True
    )
    assert out.returncode == 0, out.stdout + out.stderr
    log = (tmp_path / "gpu_paper_all.log").read_text()
    assert "expected training" in log and "higl: done" in log
    assert (tmp_path / "table1_tiny.json").exists() and (tmp_path / "figure5_tiny.json").exists()
    assert (tmp_path / "runs" / "higl" / "metrics_seed0.jsonl").exists()
    assert (tmp_path / "shipped" / "ebt.npz").exists()  # SHIP: from the HIGL Safe run


def test_an_amended_protocol_changes_only_its_env_fields_and_must_say_why():
    base, amended = proto.get("paper"), proto.get("paper_qvel")
    for agent in base.trained:
        a, b = amended.config(agent), base.config(agent)
        assert b.env.obs_velocity == "zero" and a.env.obs_velocity == "qvel"
        assert a == dataclasses.replace(b, env=dataclasses.replace(b.env, obs_velocity="qvel"))
    assert amended.run_dir("higl") != base.run_dir("higl")
    silent = dataclasses.replace(base, name="silent", env_changes=proto.QVEL)
    with pytest.raises(ValueError, match="without an amendment"):
        silent.validate()


PAPER_QVEL_TABLE = "experiments/results/h200_2026-12-24/table1_paper_qvel.json"


def test_the_committed_paper_scale_table_scored_exactly_the_protocols_runs():
    """experiments/results/h200_2026-12-24/table1_paper_qvel.json (the README's paper-scale Table
    I): every row's labels are protocol paper_qvel's, the HIGL row read from the committed table
    that is itself a row of the protocol, and each row's summary is what its per-episode records
    give."""
    repo = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    path = os.path.join(repo, PAPER_QVEL_TABLE)
    p = proto.get("paper_qvel")
    with open(path) as f:
        table = json.load(f)
    rows = [row for row, _ in p.rows]
    assert list(table["agents"]) == rows
    for row in rows:
        ex.check_protocol_row(p, row, path)
    earlier = table["runs"]["higl"]["records_from"]
    ex.check_protocol_row(p, "higl", os.path.join(repo, earlier))
    recs, goals = tab1.load_records(os.path.join(os.path.dirname(path), table["records_file"]))
    for row in rows:
        r, s = recs[row], table["agents"][row]
        assert len(r["violations"]) == s["episodes"] == len(goals) * p.episodes_per_goal * p.seeds
        assert float(r["violations"].mean()) == pytest.approx(s["violations"]["mean"], rel=1e-9)
        assert float(r["success"].mean()) == pytest.approx(s["success_rate"], rel=1e-9)
