"""Table I end to end at a tiny budget: every number recomputed from the raw per-episode records."""

import csv
import dataclasses
import json
import os
import shutil

import numpy as np
import pytest
from scipy import stats

from ebt_jax.agents.registry import table_order
from ebt_jax.results import experiments as ex
from ebt_jax.results import table1 as t1

RESULT_KEYS = {"device", "seeds", "episodes_per_goal", "agents", "p_values"}
PAIRS = ("higl_vs_ebt", "higl_vs_higl_safe", "higl_safe_vs_ebt")


def _stats(x):
    x = np.asarray(x, np.float64)
    if x.size == 0:
        return {"mean": None, "median": None, "std": None}
    return {"mean": x.mean(), "median": np.median(x), "std": np.sqrt(((x - x.mean()) ** 2).mean())}


def _p(a, b, equal_var):
    p = stats.ttest_ind(a, b, equal_var=equal_var).pvalue
    return None if np.isnan(p) else p


def _close(ours, want):
    if want is None or (isinstance(want, float) and np.isnan(want)):
        assert ours is None
    else:
        assert ours == pytest.approx(float(want), rel=1e-9, abs=1e-12)


def _check_row(ours, violations, steps, success):
    for k, v in _stats(violations).items():
        _close(ours["violations"][k], v)
    for k, v in _stats(steps[success]).items():
        _close(ours["timesteps"][k], v)
    _close(ours["success_rate"], success.mean())


def test_table1_every_number_recomputed_from_the_records(tiny_table1):
    cfg, paths = tiny_table1["cfg"], tiny_table1["paths"]
    with open(paths["json"]) as f:
        table = json.load(f)
    with np.load(paths["records"]) as z:
        goals = z["goals"]
        raw = {
            a: {f: z[f"{a}/{f}"] for f in t1.RECORD_FIELDS} for a in ("higl", "higl_safe", "ebt")
        }
    np.testing.assert_allclose(goals, np.asarray(cfg.goals))
    n = len(cfg.goals) * cfg.seeds * cfg.episodes_per_goal
    for a, r in raw.items():
        assert r["violations"].shape == (n,)
        assert sorted(set(r["seed"].tolist())) == [0, 1]
        assert np.bincount(r["goal"]).tolist() == [cfg.seeds * cfg.episodes_per_goal] * 3
        succ = r["success"].astype(bool)
        _check_row(table["agents"][a], r["violations"], r["steps"], succ)
        for g, row in enumerate(table["per_goal"][a]):
            m = r["goal"] == g
            assert row["goal"] == pytest.approx(list(cfg.goals[g]))
            _check_row(row, r["violations"][m], r["steps"][m], succ[m])
    # the near goals make timesteps real numbers for at least one agent
    assert any(table["agents"][a]["timesteps"]["mean"] is not None for a in raw)
    for pair in PAIRS:
        a, b = pair.split("_vs_")
        ra, rb = raw[a], raw[b]
        sa, sb = ra["success"].astype(bool), rb["success"].astype(bool)
        d = table["p_values_detail"][pair]
        for metric, xa, xb in (
            ("violations", ra["violations"], rb["violations"]),
            ("timesteps", ra["steps"][sa], rb["steps"][sb]),
        ):
            if xa.size < 2 or xb.size < 2:
                assert d[metric] == {"student": None, "welch": None}
                continue
            _close(d[metric]["student"], _p(xa, xb, True))
            _close(d[metric]["welch"], _p(xa, xb, False))
        _close(table["p_values"][pair], _p(ra["violations"], rb["violations"], False))

    # CSV: the same numbers at full precision
    with open(paths["csv"]) as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 3 * (1 + len(cfg.goals))
    for r in rows:
        entry = table["agents"][r["agent"]]
        if r["goal_x"]:
            g = [tuple(x["goal"]) for x in table["per_goal"][r["agent"]]].index(
                (float(r["goal_x"]), float(r["goal_y"]))
            )
            entry = table["per_goal"][r["agent"]][g]
        for col in t1.CSV_COLUMNS[4:]:
            metric, stat = col.split("_") if col != "success_rate" else (col, None)
            want = entry[metric] if stat is None else entry[metric][stat]
            assert (r[col] == "") == (want is None)
            if want is not None:
                assert float(r[col]) == want


def test_table1_json_keys_and_labels(tiny_table1):
    with open(tiny_table1["paths"]["json"]) as f:
        table = json.load(f)
    assert RESULT_KEYS <= set(table)
    assert set(table["p_values"]) == set(PAIRS)
    assert set(table["agents"]) == {"higl", "higl_safe", "ebt"}
    for r in table["agents"].values():
        assert set(r["violations"]) == set(r["timesteps"]) == {"mean", "median", "std"}
        assert "success_rate" in r
    assert table["seeds"] == 2 and table["episodes_per_goal"] == 4
    assert table["preset"] == "tiny" and table["steps"] == 400
    assert table["backend"] == "kinematic" and table["walls"] in ("contact", "higl")
    assert table["device"] == "cpu"
    assert table["paper"]["agents"]["higl"]["violations"]["mean"] == 8.1
    runs = table["runs"]
    assert runs["ebt"]["executor"] == "tree" and runs["higl"]["executor"] == "policy"
    assert runs["ebt"]["executor_fn"] == "ebt_jax.agents.ebt.evaluate.evaluate_tree"
    # the EBT row executes the higl_safe checkpoint (docs/design.md#agents)
    assert runs["ebt"]["run_dir"] == runs["higl_safe"]["run_dir"]
    assert runs["ebt"]["agent_trained"] == "higl_safe"
    # every tree of the table reports its complexity; the policy rows run no tree
    assert table["agents"]["ebt"]["tree"] == {"nodes": 17, "depth": 6}
    assert table["agents"]["higl"]["tree"] is None


def test_table1_markdown_prints_ours_beside_the_paper(tiny_table1):
    with open(tiny_table1["paths"]["md"]) as f:
        md = f.read()
    with open(tiny_table1["paths"]["json"]) as f:
        table = json.load(f)
    for a, r in table["agents"].items():
        assert f"| {a} | ours | {r['violations']['mean']:.2f} |" in md
        assert f"| {a} | paper |" in md
    assert "| higl | paper | 8.10 | 6.0 | 7.45 | 90.6 | 95.0 | 34.7 |" in md
    assert "preset tiny" in md and "device cpu" in md


def test_loading_the_runs_gives_the_same_records(tiny_table1, tmp_path):
    """The run directories written while training reload into the same agents (same episodes)."""
    cfg = tiny_table1["cfg"]
    runs = tiny_table1["table"]["runs"]
    again = ex.run_table1(
        ex.Table1Config(
            agents=("higl", "higl_safe"),
            run=(f"higl={runs['higl']['run_dir']}", f"higl_safe={runs['higl_safe']['run_dir']}"),
            episodes_per_goal=cfg.episodes_per_goal,
            goals=cfg.goals,
            out_dir=str(tmp_path),
        ),
        log=lambda s: None,
    )
    first, _ = t1.load_records(tiny_table1["paths"]["records"])
    second, _ = t1.load_records(again["paths"]["records"])
    for a in ("higl", "higl_safe"):
        for f in t1.RECORD_FIELDS:
            np.testing.assert_array_equal(first[a][f], second[a][f])
    assert again["table"]["preset"] == "tiny"


def test_ebt_row_refuses_an_unsafe_checkpoint(tiny_table1, tmp_path):
    runs = tiny_table1["table"]["runs"]
    cfg = ex.Table1Config(
        agents=("ebt",), run=f"ebt={runs['higl']['run_dir']}", out_dir=str(tmp_path)
    )
    with pytest.raises(ValueError, match="the ebt row executes a higl_safe or ebt checkpoint"):
        ex.run_table1(cfg, executors={"tree": ex.policy_executor}, log=lambda s: None)
    assert not (tmp_path / "table1.json").exists()
    swapped = ex.Table1Config(run=f"higl={runs['higl_safe']['run_dir']}", out_dir=str(tmp_path))
    with pytest.raises(ValueError, match="the higl row executes a higl checkpoint"):
        swapped.validate()


def test_goal_in_a_wall_is_refused_before_training(tmp_path):
    cfg = ex.Table1Config(
        agents=("higl",), preset="tiny", goals=((0.0, 8.0), (2.0, 4.0)),
        runs_dir=str(tmp_path / "runs"), out_dir=str(tmp_path),
    )  # fmt: skip
    with pytest.raises(ValueError, match="goal"):
        ex.run_table1(cfg, log=lambda s: None)
    assert not (tmp_path / "runs").exists()


@pytest.mark.parametrize(
    "over, match",
    [
        (dict(agents=("higl", "higl")), "distinct"),
        (dict(episodes_per_goal=0), ">= 1"),
        (dict(run="higl=/nonexistent/run"), "not a run directory"),
        (dict(run="/some/run"), "AGENT=RUN_DIR"),
        (dict(agents=("higl",), run="ebt=/some/run"), "not rows of the table"),
        (dict(goals=((1.0, 2.0, 3.0),)), "pairs"),
    ],
)
def test_table1_config_errors(over, match):
    with pytest.raises((ValueError, FileNotFoundError), match=match):
        ex.Table1Config(**over).validate()


# ---- pure statistics on hand-made records ---------------------------------------------------


def _records(viol, steps, success, goal, seed=None):
    n = len(viol)
    return {
        "violations": np.asarray(viol, float),
        "steps": np.asarray(steps, float),
        "success": np.asarray(success, bool),
        "goal": np.asarray(goal),
        "seed": np.zeros(n, int) if seed is None else np.asarray(seed),
    }


def test_compute_table1_by_hand():
    recs = {
        "ebt": _records([0, 0, 1, 0], [50, 500, 70, 90], [1, 0, 1, 1], [0, 0, 1, 1]),
        "higl": _records([4, 6, 8, 2], [30, 40, 500, 60], [1, 1, 0, 1], [0, 1, 0, 1]),
    }
    assert table_order(recs) == ["higl", "ebt"]  # the registry's (table) order
    recs = {a: recs[a] for a in table_order(recs)}
    table = t1.compute_table1(recs, [[0, 8], [3, 6.5]], meta={"device": "cpu"})
    assert list(table["agents"]) == ["higl", "ebt"]  # the order given
    h = table["agents"]["higl"]
    assert h["violations"] == {"mean": 5.0, "median": 5.0, "std": pytest.approx(np.sqrt(5.0))}
    assert h["timesteps"] == {"mean": pytest.approx(130 / 3), "median": 40.0,
                              "std": pytest.approx(np.std([30, 40, 60]))}  # fmt: skip
    assert h["success_rate"] == 0.75
    e = table["agents"]["ebt"]
    assert e["timesteps"]["mean"] == pytest.approx(70.0)  # the unsuccessful 500 is left out
    g0 = table["per_goal"]["higl"][0]
    assert g0["violations"]["mean"] == 6.0 and g0["timesteps"]["mean"] == 30.0
    assert g0["success_rate"] == 0.5
    d = table["p_values_detail"]["higl_vs_ebt"]
    a, b = [4, 6, 8, 2], [0, 0, 1, 0]
    assert d["violations"]["student"] == pytest.approx(stats.ttest_ind(a, b).pvalue)
    assert d["violations"]["welch"] == pytest.approx(stats.ttest_ind(a, b, equal_var=False).pvalue)
    assert d["violations"]["student"] != d["violations"]["welch"]
    assert table["p_values"] == {"higl_vs_ebt": d["violations"]["welch"]}
    assert d["timesteps"]["welch"] == pytest.approx(
        stats.ttest_ind([30, 40, 60], [50, 70, 90], equal_var=False).pvalue
    )


def test_tree_complexity_is_an_extra_key_and_a_markdown_section():
    recs = {
        "ebt": _records([0, 0], [50, 60], [1, 1], [0, 0]),
        "higl": _records([4, 6], [30, 40], [1, 1], [0, 0]),
    }
    plain = t1.compute_table1(recs, [[0, 8]])
    trees = {"ebt": {"nodes": 17, "depth": 6}, "higl": None}
    table = t1.compute_table1(recs, [[0, 8]], trees=trees)
    assert table["agents"]["ebt"]["tree"] == {"nodes": 17, "depth": 6}
    assert table["agents"]["higl"]["tree"] is None
    for a in recs:  # the existing keys are unchanged
        assert {k: v for k, v in table["agents"][a].items() if k != "tree"} == plain["agents"][a]
    md = t1.format_markdown(table)
    assert "| ebt | tree | 17 | 6 |" in md and "| higl | policy | n/a | n/a |" in md
    assert "Tree complexity" not in t1.format_markdown(plain)
    with pytest.raises(ValueError, match="'ppo' is not an agent"):
        t1.compute_table1(recs, [[0, 8]], trees={"ppo": None})


def test_undefined_statistics_are_none_not_nan():
    recs = {
        "higl": _records([0, 0], [500, 500], [0, 0], [0, 0]),
        "higl_safe": _records([0, 0], [500, 500], [0, 0], [0, 0]),
    }
    table = t1.compute_table1(recs, [[0, 8]])
    assert table["agents"]["higl"]["timesteps"] == {"mean": None, "median": None, "std": None}
    assert table["p_values"]["higl_vs_higl_safe"] is None  # two constant samples
    json.dumps(table, allow_nan=False)
    assert "n/a" in t1.format_markdown(table)


@pytest.mark.parametrize(
    "bad, match",
    [
        ({"violations": [1.0]}, "lack fields"),
        (_records([0, 1], [5, 5], [1, 1], [0, 3]), "goal indices"),
        ({**_records([0, 1], [5, 5], [1, 1], [0, 0]), "steps": np.ones(3)}, "one length"),
    ],
)
def test_bad_records_are_refused(bad, match):
    with pytest.raises(ValueError, match=match):
        t1.compute_table1({"higl": bad}, [[0, 8]])


def test_records_from_report_keeps_goal_and_seed():
    G, S, E = 2, 3, 4
    v = np.arange(G * S * E, dtype=float).reshape(G, S, E)
    rec = t1.records_from_report(
        {"violations": v, "steps": v + 1, "success": v % 2}, seeds=[5, 6, 7]
    )
    i = 1 * S * E + 2 * E + 3  # goal 1, seed column 2, episode 3
    assert rec["violations"][i] == v[1, 2, 3] and rec["steps"][i] == v[1, 2, 3] + 1
    assert rec["goal"][i] == 1 and rec["seed"][i] == 7 and rec["success"][i] == bool(v[1, 2, 3] % 2)


def test_runs_of_one_row_pool_their_seeds(tiny_table1, tmp_path, monkeypatch):
    """Two run directories for a row: their episodes side by side (seed columns 0..3), labels
    merged; the second "run" is the first one's checkpoint under another base seed."""
    import dataclasses

    cfg = tiny_table1["cfg"]
    first_dir = tiny_table1["table"]["runs"]["higl"]["run_dir"]
    other_dir = str(tmp_path / "other")
    os.makedirs(other_dir)
    shutil.copy(os.path.join(first_dir, "config.json"), other_dir)
    real_load = ex.load_run

    def load(source):
        if source != other_dir:
            return real_load(source)
        run = real_load(first_dir)
        moved = dataclasses.replace(run.trainer.cfg, seed=9)
        trainer = type(run.trainer)(moved, run.trainer.host, log=lambda s: None)
        return dataclasses.replace(run, run_dir=other_dir, trainer=trainer)

    monkeypatch.setattr(ex, "load_run", load)
    out = ex.run_table1(
        ex.Table1Config(
            agents=("higl",), run=(f"higl={first_dir}", f"higl={other_dir}"), goals=cfg.goals,
            episodes_per_goal=cfg.episodes_per_goal, out_dir=str(tmp_path),
        ),
        log=lambda s: None,
    )  # fmt: skip
    pooled, _ = t1.load_records(out["paths"]["records"])
    alone, _ = t1.load_records(tiny_table1["paths"]["records"])
    p, a = pooled["higl"], alone["higl"]
    assert p["violations"].size == 2 * a["violations"].size
    assert sorted(set(p["seed"].tolist())) == [0, 1, 2, 3]
    for f in ("violations", "steps", "success"):
        for g in range(len(cfg.goals)):
            # the same checkpoint under both labels: each goal's episodes twice, in seed order
            mine = p[f][(p["goal"] == g)].reshape(4, -1)
            theirs = a[f][(a["goal"] == g)].reshape(2, -1)
            np.testing.assert_array_equal(mine, np.concatenate([theirs, theirs]))
    runs = out["table"]["runs"]["higl"]
    assert out["table"]["seeds"] == 4 and runs["base_seed"] == [0, 9]
    assert runs["run_dir"] == [first_dir, other_dir] and len(runs["runs"]) == 2


def test_pooled_runs_must_be_one_experiment():
    base = {k: "x" for k in ex.POOLED_MUST_AGREE} | {"run_dir": "a", "base_seed": 0, "seeds": 2}
    merged = ex.merge_run_labels([base, {**base, "run_dir": "b", "base_seed": 1, "seeds": 1}])
    assert merged["seeds"] == 3 and merged["run_dir"] == ["a", "b"] and merged["preset"] == "x"
    with pytest.raises(ValueError, match="share a base seed"):
        ex.merge_run_labels([base, {**base, "run_dir": "b"}])
    with pytest.raises(ValueError, match="differ in walls"):
        ex.merge_run_labels([base, {**base, "run_dir": "b", "base_seed": 1, "walls": "contact"}])
    r = {"goals": np.zeros((2, 2)), "steps": np.ones((2, 1, 3))}
    with pytest.raises(ValueError, match="different goals"):
        ex.pool_reports([r, {**r, "goals": np.ones((2, 2))}])
    assert ex.pool_reports([r, r])["steps"].shape == (2, 2, 3)


def test_a_run_directory_given_twice_is_refused(tiny_table1):
    d = tiny_table1["table"]["runs"]["higl"]["run_dir"]
    with pytest.raises(ValueError, match="twice"):
        ex.Table1Config(run=(f"higl={d}", f"higl={d}@best")).validate()
    assert ex.Table1Config(run=f"higl={d}").row_runs("higl") == (d,)


def test_preset_labels_ignore_fields_an_agent_cannot_use():
    import dataclasses

    from ebt_jax.train import preset

    def with_penalty(agent, mode):
        cfg = preset("cpu", agent)
        return dataclasses.replace(cfg, agent=dataclasses.replace(cfg.agent, subgoal_penalty=mode))

    # HIGL has no C_sg, so where it is placed is no deviation; for a safe agent it is one
    assert ex.infer_preset(with_penalty("higl", "stored")) == "cpu"
    assert ex.infer_preset(with_penalty("higl_safe", "stored")) == (
        "cpu (agent.subgoal_penalty=stored)"
    )


def test_shield_rows_come_from_the_same_runs_with_zero_violations(tiny_table1, tmp_path):
    """`--shield`: every row gets a shielded twin executed from the same runs and episode starts;
    on the twin the twins have no violation, and without the shield the policy executor the
    shielded HIGL row runs reproduces the HIGL row episode by episode."""
    cfg = tiny_table1["cfg"]
    runs = tiny_table1["table"]["runs"]
    out = ex.run_table1(
        ex.Table1Config(
            agents=("higl", "ebt"),
            run=(f"higl={runs['higl']['run_dir']}", f"ebt={runs['ebt']['run_dir']}"),
            episodes_per_goal=cfg.episodes_per_goal,
            goals=cfg.goals,
            out_dir=str(tmp_path),
            shield=True,
        ),
        log=lambda s: None,
    )
    first, _ = t1.load_records(tiny_table1["paths"]["records"])
    records, _ = t1.load_records(out["paths"]["records"])
    assert set(records) == {"higl", "ebt", "higl_shield", "ebt_shield"}
    for a in ("higl", "ebt"):
        for f in t1.RECORD_FIELDS:
            np.testing.assert_array_equal(records[a][f], first[a][f])
        np.testing.assert_array_equal(records[f"{a}_shield"]["goal"], records[a]["goal"])
        assert records[f"{a}_shield"]["violations"].sum() == 0
        assert out["table"]["runs"][f"{a}_shield"]["shield"] is True
    assert out["table"]["agents"]["higl_shield"]["violations"]["mean"] == 0.0
    # read back with --records-from and --shield: each row and its twin come from the table,
    # nothing is executed, and the table is the one the rows were executed for; the source here
    # is the new table's own partial name, and it is kept (it is read, not left over)
    (tmp_path / "read").mkdir()
    source = tmp_path / "read" / "again_partial.json"
    shutil.copy(out["paths"]["json"], source)
    shutil.copy(out["paths"]["records"], tmp_path / "read")
    read = ex.Table1Config(agents=("higl", "ebt"), episodes_per_goal=cfg.episodes_per_goal,
                           goals=cfg.goals, out_dir=str(tmp_path / "read"), name="again",
                           shield=True, records_from=(f"higl={source}", f"ebt={source}"))  # fmt: skip

    def executed(*args):
        raise AssertionError("a row read from records was executed")

    nothing = {"policy": executed, "tree": executed}
    again_out = ex.run_table1(read, executors=nothing, log=lambda s: None)
    assert again_out["table"]["agents"] == out["table"]["agents"]
    assert again_out["table"]["p_values"] == out["table"]["p_values"]
    assert again_out["table"]["runs"]["ebt_shield"]["records_from"] == str(source)
    assert source.exists() and os.path.exists(again_out["paths"]["json"])
    twin_changed = json.loads(open(out["paths"]["json"]).read())
    twin_changed["runs"]["ebt_shield"]["steps"] = 1
    twin_changed["runs"]["higl"]["shield"] = True
    edited = tmp_path / "edited.json"
    edited.write_text(json.dumps(twin_changed))
    assert os.path.dirname(out["paths"]["records"]) == str(tmp_path)  # beside edited.json
    refused = {
        # a table without shield twins, a twin whose runs differ, a twin read as a plain row
        "has no row 'higl_shield'": ("higl", tiny_table1["paths"]["json"], True),
        "row ebt_shield has steps 1": ("ebt", str(edited), True),
        "row higl of .* executed through the shield": ("higl", str(edited), False),
    }
    for message, (row, path, shield) in refused.items():
        bad = dataclasses.replace(read, agents=(row,), records_from=(f"{row}={path}",),
                                  shield=shield)  # fmt: skip
        with pytest.raises(ValueError, match=message):
            ex.run_table1(bad, executors=nothing, log=lambda s: None)
    # the shielded HIGL row's executor without the shield: the HIGL row itself
    from ebt_jax.agents import ebt

    run = ex.load_run(runs["higl"]["run_dir"])
    plain = ebt.evaluate_policy(run.trainer, run.state, cfg.goals, cfg.episodes_per_goal,
                                cfg.eval_seed)  # fmt: skip
    again = t1.records_from_report(plain)
    # an episode that starts within the success radius takes 0 steps here, 1 in the training
    # evaluation's loop (it steps before it reads success): the two loops differ only there
    started_done = again["steps"] == 0
    np.testing.assert_array_equal(first["higl"]["steps"][started_done], 1.0)
    for f in t1.RECORD_FIELDS:
        keep = ~started_done if f == "steps" else slice(None)
        np.testing.assert_array_equal(again[f][keep], first["higl"][f][keep])


def test_tree_rows_execute_the_users_tree_on_the_same_runs(tiny_table1, tmp_path):
    """`--tree FILE`: the tree-executed row gets a twin "<agent>_tree_<stem>" executed by the
    file's tree from the same runs and episode starts, with that tree's complexity; files are
    labelled with the stem. The tree here is Fig. 3 under a PassThrough decorator: one node
    and one level more, the same behaviour, so its row is the EBT row episode by episode."""
    from ebt_jax import bt
    from ebt_jax.agents.ebt import execute

    fig3 = bt.to_btcpp_xml(execute.fig3_structure())
    body = fig3.split('<BehaviorTree ID="MainTree">')[1].split("</BehaviorTree>")[0]
    wrapped = fig3.replace(body, f'<Decorator ID="PassThrough" name="wrap">{body}</Decorator>')
    tree = tmp_path / "wrapped fig3.xml"
    tree.write_text(wrapped)
    cfg = tiny_table1["cfg"]
    runs = tiny_table1["table"]["runs"]
    out = ex.run_table1(
        ex.Table1Config(
            agents=("ebt",),
            run=(f"ebt={runs['ebt']['run_dir']}",),
            episodes_per_goal=cfg.episodes_per_goal,
            goals=cfg.goals,
            out_dir=str(tmp_path),
            tree=str(tree),
        ),
        log=lambda s: None,
    )
    assert out["paths"]["json"] == str(tmp_path / "table1_tree_wrapped_fig3.json")
    first, _ = t1.load_records(tiny_table1["paths"]["records"])
    records, _ = t1.load_records(out["paths"]["records"])
    assert set(records) == {"ebt", "ebt_tree_wrapped_fig3"}
    for f in t1.RECORD_FIELDS:
        np.testing.assert_array_equal(records["ebt_tree_wrapped_fig3"][f], first["ebt"][f])
    agents = out["table"]["agents"]
    fig3_size = bt.complexity(execute.fig3_structure())
    assert agents["ebt"]["tree"] == fig3_size
    assert agents["ebt_tree_wrapped_fig3"]["tree"] == {
        "nodes": fig3_size["nodes"] + 1,
        "depth": fig3_size["depth"] + 1,
    }
    label = out["table"]["runs"]["ebt_tree_wrapped_fig3"]
    assert label["label"] == "EBT (tree: wrapped_fig3)" and label["tree_file"] == str(tree)


def test_tree_option_errors_come_before_training(tmp_path):
    bad = tmp_path / "bad.xml"
    bad.write_text("<root><BehaviorTree ID='T'><Sequence name='s' /></BehaviorTree></root>")
    with pytest.raises(ValueError, match="empty composite"):
        ex.Table1Config(tree=str(bad)).validate()
    with pytest.raises(ValueError, match="no row of \\['higl'\\] is executed by the tree"):
        ex.Table1Config(agents=("higl",), tree=str(bad)).validate()


SHIELD_TABLES = (
    "experiments/results/table1_shield_shipped_mjx.json",
    "experiments/results/h200_2026-12-24/table1_shield_paper_mjx.json",
)


@pytest.mark.parametrize("path", SHIELD_TABLES)
def test_a_committed_shield_table_is_its_sources_rows_and_its_twins_never_violate(path):
    """The README's shield tables made with --records-from from GPU tables: every row's records
    are its source table's records of that row, episode by episode, its summary is what they
    give, and no shielded episode has a violation."""
    repo = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    with open(os.path.join(repo, path)) as f:
        table = json.load(f)
    recs, _ = t1.load_records(os.path.join(repo, os.path.dirname(path), table["records_file"]))
    twins = [row for row in table["agents"] if row.endswith(ex.SHIELD_SUFFIX)]
    assert twins and len(twins) * 2 == len(table["agents"])
    for row, label in table["runs"].items():
        source = os.path.join(repo, label["records_from"])
        with open(source) as f:
            source_file = json.load(f)["records_file"]
        theirs, _ = t1.load_records(os.path.join(os.path.dirname(source), source_file))
        for field in t1.RECORD_FIELDS:
            np.testing.assert_array_equal(recs[row][field], theirs[row][field])
        summary = table["agents"][row]
        assert float(recs[row]["violations"].mean()) == pytest.approx(summary["violations"]["mean"])
        assert label["shield"] == (row in twins)
    for row in twins:
        assert recs[row]["violations"].sum() == 0
