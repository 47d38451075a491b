"""benchmarks/train_ops.py: the HLO op counter weights loops and branches as documented, and the
benchmark runs at the tiny preset and writes a well-formed docs/design.md#benchmarks file (no timing asserts)."""

from __future__ import annotations

import json
import os
import re
import sys

import jax
import jax.numpy as jnp
import pytest

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))

from benchmarks import train_ops  # noqa: E402


def _ops(fn, *args, schedule=None):
    text = jax.jit(fn).lower(*args).compile().as_text()
    counter = train_ops.Counter(text, schedule)
    return counter, counter.count()


def _loop(n):
    def f(x, w):
        def body(c, _):
            with jax.named_scope("low_update"):
                c = jnp.tanh(c @ w)
                return c / (1.0 + jnp.sum(c * c)), None

        return jax.lax.scan(body, x, None, length=n)[0]

    return f


def test_loop_bodies_are_weighted_by_their_trip_counts_and_parts_come_from_scopes():
    x, w = jnp.ones((8, 16)), jnp.ones((16, 16)) * 0.1
    _, c16 = _ops(_loop(16), x, w)
    _, c48 = _ops(_loop(48), x, w)
    body = (c48["low_update"] - c16["low_update"]) / 32
    assert body >= 2 and body == int(body)  # a matmul and a reduction at least, per iteration
    assert c16["low_update"] == pytest.approx(16 * body)


def test_schedule_conditionals_use_their_run_fraction_and_others_the_largest_branch():
    def f(p, x):
        def heavy(x):
            with jax.named_scope("planner"):
                return jnp.sin(x @ x.T).sum() + jnp.cos(x).sum() * jnp.max(x)

        return jax.lax.cond(p, heavy, lambda x: jnp.sum(x), x)

    args = (jnp.bool_(True), jnp.ones((8, 8)))
    counter, full = _ops(f, *args, schedule={"planner": 1.0})
    (cond,) = counter.conditionals
    assert cond["rule"] == "schedule:planner" and sorted(cond["weights"]) == [0.0, 1.0]
    _, half = _ops(f, *args, schedule={"planner": 0.5})
    heavy_ops, light_ops = max(cond["branch_ops"]), min(cond["branch_ops"])
    total = sum(full.values())
    assert sum(half.values()) == pytest.approx(total - 0.5 * heavy_ops + 0.5 * light_ops)
    counter, _ = _ops(f, *args, schedule={})
    assert counter.conditionals[0]["rule"] == "max"


def test_loop_without_known_trip_count_is_an_error():
    x, w = jnp.ones((8, 16)), jnp.ones((16, 16))
    text = jax.jit(_loop(16)).lower(x, w).compile().as_text()
    assert '"known_trip_count":{"n":"16"}' in text
    stripped = re.sub(r'"known_trip_count":\{"n":"\d+"\},?', "", text)
    with pytest.raises(ValueError, match="known_trip_count"):
        train_ops.Counter(stripped).count()


def test_data_dependent_loop_counts_at_its_bound_and_only_with_one():
    def f(x):
        def cond(c):
            return (c[1] < 7) & (jnp.max(c[0]) > 1e-3)  # converged or capped, as a solver

        def body(c):
            with jax.named_scope("solve"):
                return jnp.tanh(c[0] @ c[0]) * 0.5, c[1] + 1

        return jax.lax.while_loop(cond, body, (x, 0))[0]

    text = jax.jit(f).lower(jnp.ones((8, 8))).compile().as_text()
    assert "known_trip_count" not in text
    with pytest.raises(ValueError, match="no matching loop_bounds"):
        train_ops.Counter(text).count()
    c3 = train_ops.Counter(text, loop_bounds={"/while": 3})
    c7 = train_ops.Counter(text, loop_bounds={"/while": 7})
    n3, n7 = sum(c3.count().values()), sum(c7.count().values())
    per_trip = (n7 - n3) / 4
    assert per_trip >= 2 and n3 == pytest.approx(n7 - 4 * per_trip)
    assert {b for _, b in c7.bounded_loops} == {7}
    with pytest.raises(ValueError, match="several"):
        train_ops.Counter(text, loop_bounds={"/while": 3, "while": 4}).count()


def test_paper_config_pins_the_walls_and_the_mjx_solver_loop_is_bounded_by_its_cap():
    from ebt_jax.envs import PointMaze

    cfg = train_ops.paper_config("tiny", "kinematic", 1, walls="higl")
    assert cfg.env.walls == "higl" and cfg.env.backend == "kinematic"
    assert train_ops.loop_bounds(PointMaze.from_config(cfg.env)) == {}
    mjx = train_ops.paper_config("tiny", "mjx", 1, walls="higl")
    bounds = train_ops.loop_bounds(PointMaze.from_config(mjx.env))
    env = PointMaze.from_config(mjx.env)
    assert bounds == {"/solve/while": int(env.mj_model.opt.iterations)}


def test_tiny_run_writes_well_formed_json(tmp_path):
    payload = train_ops.main(
        ["--preset", "tiny", "--backends", "kinematic", "--no-timing", "--seeds", "2",
         "--results-dir", str(tmp_path)]
    )  # fmt: skip
    data = json.loads((tmp_path / "train_ops.json").read_text())
    assert data == payload
    assert set(data) >= {"device", "versions", "rows", "ratios"}
    assert isinstance(data["ratios"], dict)
    rows = {r["name"]: r for r in data["rows"]}
    for r in data["rows"]:
        assert set(r) == {"name", "batch", "value", "unit"}
        # op counts are for the 2-seed program; roofline rows are per seed
        want_batch = 1 if r["name"].startswith("roofline/") else 2
        assert isinstance(r["value"], float) and r["batch"] == want_batch, r["name"]
    parts = [rows[f"train_ops/ours/kinematic/{p}"]["value"] for p in train_ops.PARTS]
    assert all(v >= 0 for v in parts)
    assert rows["train_ops/ours/kinematic/total"]["value"] == pytest.approx(sum(parts))
    # every phase of the trainer is attributed (none is silently zero)
    for p in ("low_update", "high_update", "planner", "env_actor", "evaluation", "rnd"):
        assert rows[f"train_ops/ours/kinematic/{p}"]["value"] > 0, p


def test_fallback_scopes_wrap_only_inside_the_block(monkeypatch):
    import ebt_jax.hrl.planner as planner
    import ebt_jax.train as train_mod

    # today's agents have their scopes (the table names the baseline's functions); one that
    # exists here stands in for a module attribute
    monkeypatch.setitem(train_ops.FALLBACK_SCOPES, ("ebt_jax.hrl.planner", "plan"), "planner")
    before = (planner.plan, train_mod.make_train)
    with train_ops.fallback_scopes() as wrapped:
        assert "ebt_jax.hrl.planner.plan" in wrapped
        assert planner.plan.__wrapped__ is before[0] and train_mod.make_train is not before[1]
    assert (planner.plan, train_mod.make_train) == before
