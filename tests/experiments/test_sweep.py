"""`ebt-jax sweep`: the grid, its grouping into compiled programs, bad --set values refused before
anything compiles, and a 2-run tiny sweep through the CLI (stopped by its time budget, resumed,
summarised) whose summary is recomputed here from the runs' metrics files."""

import contextlib
import io
import json
import os
import re

import jax
import numpy as np
import pytest

from ebt_jax import cli
from ebt_jax.results import sweep as sw
from ebt_jax.train import Trainer, preset

# the evaluation goal near the start: an untrained tiny agent reaches it often enough that the
# summary's success numbers are not all zero
NEAR_GOAL = "env.eval_goal=2.3,1.2"
SWEEP = ["sweep", "--presets", "tiny", "--agents", "higl", "--seeds", "2",
         "--set", "seed=0,1", "--set", NEAR_GOAL]  # fmt: skip
NAMES = ["tiny-higl__seed=0__env.eval_goal=2.3x1.2", "tiny-higl__seed=1__env.eval_goal=2.3x1.2"]


def _cli(argv) -> str:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        cli.main(argv)
    return out.getvalue()


def _no_compile(monkeypatch):
    def refuse(*a, **k):
        raise AssertionError("compiled")

    monkeypatch.setattr(jax, "jit", refuse)


@pytest.fixture(scope="module")
def swept(tmp_path_factory):
    """The tiny sweep: first with a zero time budget (run 1 trains one chunk, run 2 does not
    start), then resumed to the end; Trainer constructions (compiled programs) counted."""
    out = str(tmp_path_factory.mktemp("sweep") / "grid")
    built = []
    init = Trainer.__init__

    def counting(self, *a, **k):
        built.append(self)
        init(self, *a, **k)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(Trainer, "__init__", counting)
        first = _cli([*SWEEP, "--out-dir", out, "--time-budget-s", "0"])
        with open(os.path.join(out, "summary.json")) as f:
            partial = json.load(f)
        built_first = len(built)
        resumed = _cli([*SWEEP, "--out-dir", out, "--resume"])
    return {
        "out": out,
        "first": first,
        "partial": partial,
        "resumed": resumed,
        "built": (built_first, len(built) - built_first),
        # the program of the resumed call: run 1 from its checkpoint, then run 2 from scratch
        "resumed_trainer": built[-1],
    }


def _metrics(run_dir: str, seed: int) -> list[dict]:
    with open(os.path.join(run_dir, f"metrics_seed{seed}.jsonl")) as f:
        return [json.loads(line) for line in f]


def _recompute(run_dir: str, seeds: int) -> dict:
    """The summary row's numbers from metrics_seed{i}.jsonl, with plain numpy."""
    rows = [_metrics(run_dir, i) for i in range(seeds)]
    success = np.asarray([[r["eval/success"] for r in seed] for seed in rows])  # [S, C]
    violations = np.asarray([[r["eval/violations"] for r in seed] for seed in rows])
    steps = [r["steps"] for r in rows[0]]
    mean = success.mean(0)
    solved = [s for s, m in zip(steps, mean, strict=True) if m >= 0.9]
    return {
        "steps": steps[-1],
        "final_success_mean": success[:, -1].mean(),
        "final_success_std": success[:, -1].std(),
        "best_success": mean.max(),
        "steps_to_solved": solved[0] if solved else None,
        "final_violations_mean": violations[:, -1].mean(),
        "final_violations_std": violations[:, -1].std(),
        "wall_s": rows[0][-1]["wall_s"],
    }


def test_grid_crosses_presets_agents_and_set_values():
    cfg = sw.SweepConfig(
        presets=("tiny", "quick"),
        agents=("higl", "ebt"),
        seeds=3,
        set=("agent.critic_lr=1e-3,3e-3", "agent.hidden=64,64"),
    )
    runs = sw.expand_grid(cfg)
    assert len(runs) == 2 * 2 * 2
    assert runs[0].name == "tiny-higl__agent.critic_lr=0.001__agent.hidden=64x64"
    assert runs[-1].name == "quick-ebt__agent.critic_lr=0.003__agent.hidden=64x64"
    for r in runs:
        base = preset(r.preset, r.agent, num_seeds=3)
        assert r.cfg.agent.hidden == (64, 64)  # one tuple value, not two grid values
        assert r.cfg.agent.critic_lr == dict(r.overrides)["agent.critic_lr"]
        assert r.cfg.agent.actor_lr == base.agent.actor_lr and r.cfg.num_seeds == 3
        assert r.cfg.env == base.env  # sensors still follow the agent
    assert {r.cfg.agent.critic_lr for r in runs} == {1e-3, 3e-3}


@pytest.mark.parametrize(
    "spec, values",
    [
        ("agent.hidden=(32,32),(64,)", ((32, 32), (64,))),
        ("env.eval_goal=3,6.5", ((3.0, 6.5),)),
        ("total_steps=4e2,800", (400, 800)),
        ("env.wrap_heading=true,False", (True, False)),
        ("env.backend=kinematic,mjx", ("kinematic", "mjx")),
        ("env.start=None,(0,0.5)", (None, (0.0, 0.5))),
    ],
)
def test_set_values_are_parsed_to_the_field_type(spec, values):
    axis = sw.parse_set(spec)
    assert axis.values == values
    assert [type(v) for v in axis.values] == [type(v) for v in values]


def test_configs_identical_up_to_the_seed_share_one_program():
    cfg = sw.SweepConfig(
        presets=("tiny",), agents=("higl", "ebt"), set=("seed=0,7", "agent.critic_lr=1e-3,3e-3")
    )
    groups = sw.group_runs(sw.expand_grid(cfg))
    assert len(groups) == 4  # 2 agents x 2 learning rates; the seeds ride along
    for g in groups:
        assert [r.cfg.seed for r in g] == [0, 7]
        assert len({(r.agent, r.cfg.agent.critic_lr) for r in g}) == 1
    # without a seed axis, every run is its own program
    plain = sw.SweepConfig(presets=("tiny",), agents=("higl",), set=("agent.critic_lr=1e-3,3e-3",))
    assert [len(g) for g in sw.group_runs(sw.expand_grid(plain))] == [1, 1]


def test_with_seed_shares_the_compiled_program_and_changes_the_keys():
    t = Trainer(preset("tiny", "higl", num_seeds=2), log=lambda s: None)
    other = t.with_seed(5)
    assert other._run_chunk is t._run_chunk and other._init is t._init
    assert other.cfg == preset("tiny", "higl", num_seeds=2, seed=5) and t.cfg.seed == 0
    assert json.loads(other.config_json())["seed"] == 5


@pytest.mark.parametrize(
    "spec, message",
    [
        ("agent.hiden=64", "no field 'hiden'; did you mean 'agent.hidden'"),
        ("agnt.k=5", "no field 'agnt'; did you mean 'agent'"),
        ("agent.critic_lr=fast", "'fast' is not a float"),
        ("total_steps=1.5", "'1.5' is not an int"),
        ("agent.hidden=(64,a)", "'a' is not an int"),
        ("env.eval_goal=(1,2,3)", "2 elements"),
        ("env.wrap_heading=maybe", "not a bool"),
        ("agent=3", "'agent' is a group of fields"),
        ("seed.x=3", "'seed' is a field"),
        ("num_seeds=4", "use --seeds"),
        ("agent.name=ebt", "use --agents"),
        ("agent.critic_lr", "FIELD=V1,V2"),
        ("agent.critic_lr=", "no values"),
        ("agent.critic_lr=1e-3,,3e-3", "empty value"),
        ("agent.critic_lr=1e-3,0.001", "tiny-higl__agent.critic_lr=0.001 twice"),
        ("total_steps=400,250", "run tiny-higl__total_steps=250: total_steps=250: must be"),
        ("agent.initial_sample=5", "run tiny-higl__agent.initial_sample=5: agent.initial_sample=5"),
        ("env.eval_goal=2,4", "inside a wall"),
        ("env.backend=warp", "env.backend='warp': must be one of"),
    ],
)
def test_bad_set_is_refused_before_anything_compiles(spec, message, tmp_path, monkeypatch):
    _no_compile(monkeypatch)
    out = tmp_path / "grid"
    with pytest.raises(SystemExit, match=re.escape(message)):
        cli.main(["sweep", "--presets", "tiny", "--agents", "higl", "--set", spec,
                  "--out-dir", str(out)])  # fmt: skip
    assert not out.exists()


def test_expand_grid_raises_value_error_naming_the_field():
    with pytest.raises(ValueError, match="agent.critic_lr: 'x' is not a float"):
        sw.expand_grid(sw.SweepConfig(set=("agent.critic_lr=1e-3,x",)))
    with pytest.raises(ValueError, match="more than once"):
        sw.expand_grid(sw.SweepConfig(set=("seed=0", "seed=1")))


def test_dry_run_prints_the_programs_and_writes_nothing(tmp_path, monkeypatch):
    _no_compile(monkeypatch)
    out = tmp_path / "dry"
    printed = _cli(["sweep", "--presets", "tiny", "--agents", "higl", "higl_safe", "--set",
                    "seed=0,1", "--out-dir", str(out), "--dry-run"])  # fmt: skip
    assert "4 runs in 2 programs" in printed
    assert "program 2: tiny-higl_safe__seed=0, tiny-higl_safe__seed=1" in printed
    assert not out.exists()


def test_time_budget_stops_the_sweep_and_resume_finishes_it(swept):
    assert swept["built"] == (1, 1)  # one program each time, for both runs of the group
    # ... compiled once: a restored state and a fresh one hit the same compiled chunk
    assert swept["resumed_trainer"]._run_chunk._cache_size() == 1
    assert "stopping before run 2/2" in swept["first"]
    rows = {r["name"]: r for r in swept["partial"]["runs"]}
    assert [rows[n]["status"] for n in NAMES] == ["partial", "not started"]
    assert rows[NAMES[0]]["steps"] == 200 and rows[NAMES[1]]["final_success_mean"] is None
    assert "resumed from chunk 1 of 2" in swept["resumed"]
    dirs = [os.path.join(swept["out"], n) for n in NAMES]
    for base_seed, d in enumerate(dirs):
        with open(os.path.join(d, "config.json")) as f:
            assert json.load(f)["seed"] == base_seed
        assert [r["chunk"] for r in _metrics(d, 1)] == [0, 1]
    # the second run's program is the first's, with other keys: the runs differ
    first, second = (_metrics(d, 0)[0]["low/critic_loss"] for d in dirs)
    assert first != second


def test_summary_is_recomputed_from_the_metrics(swept):
    out = swept["out"]
    with open(os.path.join(out, "summary.json")) as f:
        summary = json.load(f)
    md = open(os.path.join(out, "summary.md")).read()
    assert summary["programs"] == 1 and [r["name"] for r in summary["runs"]] == NAMES
    assert md.strip() in swept["resumed"]  # the table is printed
    successes = []
    for row in summary["runs"]:
        want = _recompute(row["run_dir"], 2)
        for key, value in want.items():
            if value is None:
                assert row[key] is None, (row["name"], key)
            else:
                assert row[key] == pytest.approx(value), (row["name"], key)
        assert row["status"] == "complete" and row["program"] == 1
        assert (row["preset"], row["agent"], row["seeds"]) == ("tiny", "higl", 2)
        assert row["overrides"] == {"seed": row["base_seed"], "env.eval_goal": [2.3, 1.2]}
        line = next(ln for ln in md.splitlines() if ln.startswith(f"| {row['name']} |"))
        mean, std = want["final_success_mean"], want["final_success_std"]
        assert f"| {mean:.2f} ± {std:.2f} |" in line and "| 400 / 400 |" in line
        solved = want["steps_to_solved"]
        assert f"| {'—' if solved is None else solved} |" in line
        successes.append(want["best_success"])
    assert max(successes) > 0  # the numbers compared are not all zero


def test_resume_does_not_retrain_finished_runs(swept, monkeypatch):
    out = swept["out"]
    paths = [os.path.join(out, n, f"metrics_seed{i}.jsonl") for n in NAMES for i in range(2)]
    before = {p: (open(p).read(), os.stat(p).st_mtime_ns) for p in paths}
    _no_compile(monkeypatch)

    def refuse(*a, **k):
        raise AssertionError("a Trainer was built for finished runs")

    monkeypatch.setattr(Trainer, "__init__", refuse)
    printed = _cli([*SWEEP, "--out-dir", out, "--resume"])
    assert printed.count("complete (2 chunks), not retrained") == 2
    assert {p: (open(p).read(), os.stat(p).st_mtime_ns) for p in paths} == before
    # without --resume the sweep refuses to overwrite them
    with pytest.raises(SystemExit, match="--resume"):
        cli.main([*SWEEP, "--out-dir", out])


def test_summary_only_reads_the_folder(swept, tmp_path, monkeypatch):
    _no_compile(monkeypatch)
    with open(os.path.join(swept["out"], "summary.json")) as f:
        written = json.load(f)
    printed = _cli(["sweep", "--out-dir", swept["out"], "--summary-only"])
    with open(os.path.join(swept["out"], "summary.json")) as f:
        assert json.load(f) == written
    assert all(n in printed for n in NAMES)
    with pytest.raises(SystemExit, match="sweep.json not found"):
        cli.main(["sweep", "--out-dir", str(tmp_path), "--summary-only"])


def test_resume_refuses_a_run_directory_of_another_config(tmp_path, monkeypatch):
    from ebt_jax.train import config_json

    _no_compile(monkeypatch)
    run = tmp_path / "tiny-higl__seed=0"
    run.mkdir()
    (run / "config.json").write_text(config_json(preset("tiny", "higl", num_seeds=2, seed=3)))
    argv = ["sweep", "--presets", "tiny", "--agents", "higl", "--set", "seed=0",
            "--out-dir", str(tmp_path), "--resume"]  # fmt: skip
    with pytest.raises(SystemExit, match=re.escape("another config (fields differ: ['seed'])")):
        cli.main(argv)
