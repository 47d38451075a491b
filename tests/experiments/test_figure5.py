"""Fig. 5 end to end from tiny run directories: JSON recomputed from the metrics, equal smoothing,
the dashed line at the episode length, and the script's options."""

import json
import os

import numpy as np
import pytest
import tyro
from _pictures import near, read_png

from ebt_jax.results import experiments as ex
from ebt_jax.results import figure5 as f5
from ebt_jax.train import read_history

RESULT_KEYS = {"steps", "success_mean", "success_std", "violations_mean", "violations_std"}


@pytest.fixture(scope="module")
def figure(tiny_table1, tmp_path_factory):
    runs = tiny_table1["table"]["runs"]
    dirs = [runs["higl"]["run_dir"], runs["higl_safe"]["run_dir"]]
    out = tmp_path_factory.mktemp("figure5")
    cfg = ex.Figure5Config(from_run=tuple(dirs), out=str(out), smoothing_window=2)
    return {"dirs": dirs, "out": out, **ex.run_figure5(cfg, log=lambda s: None)}


def test_figure5_json_recomputed_from_the_metrics(figure):
    with open(figure["paths"]["json"]) as f:
        result = json.load(f)
    assert set(result["agents"]) == {"higl", "higl_safe"}
    # the PNG is the drawn figure: its size, and each agent's curve in its colour on both panels
    img = read_png(figure["paths"]["png"])
    fig = f5.draw(result, window=result["smoothing"]["window"])
    assert img.shape[:2] == (round(fig.get_figheight() * 120), round(fig.get_figwidth() * 120))
    half = img.shape[1] // 2
    for ln in fig.axes[0].get_lines():
        assert near(img[:, :half], ln.get_color(), tol=10).sum() > 30, ln.get_label()
    for run_dir in figure["dirs"]:
        with open(os.path.join(run_dir, "config.json")) as f:
            agent = json.load(f)["agent"]["name"]
        hist = read_history(run_dir, 2)
        e = result["agents"][agent]
        assert RESULT_KEYS <= set(e)
        assert e["steps"] == [200, 400]
        for key in ("success", "violations"):
            per_seed = np.asarray([h[f"eval/{key}"] for h in hist], float)  # [C, S]
            assert per_seed.shape == (2, 2)
            np.testing.assert_allclose(e[f"{key}_mean"], per_seed.mean(1), rtol=1e-12)
            np.testing.assert_allclose(e[f"{key}_std"], per_seed.std(1), rtol=1e-12, atol=1e-15)
            np.testing.assert_array_equal(e[f"{key}_seeds"], per_seed)
        assert e["seeds"] == 2 and e["preset"] == "tiny" and e["episode_length"] == 50
        assert e["complete"] is True
    assert result["smoothing"]["window"] == 2


def test_every_curve_is_smoothed_alike_and_the_max_line_is_dashed(figure):
    with open(figure["paths"]["json"]) as f:
        result = json.load(f)
    fig = f5.draw(result, window=2)
    ax_s, ax_v = fig.axes
    dashed = [ln for ln in ax_v.get_lines() if ln.get_linestyle() == "--"]
    assert len(dashed) == 1 and set(dashed[0].get_ydata()) == {50.0}  # tiny episodes: 50 steps
    for ax in (ax_s, ax_v):  # the legend names every agent
        labels = [t.get_text() for t in ax.get_legend().get_texts()]
        assert set(result["agents"]) <= set(labels)
    for ax, key in ((ax_s, "success"), (ax_v, "violations")):
        solid = [ln for ln in ax.get_lines() if ln.get_linestyle() == "-"]
        assert [ln.get_label() for ln in solid] == list(result["agents"])
        for ln, e in zip(solid, result["agents"].values(), strict=True):
            raw = np.asarray(e[f"{key}_mean"])
            np.testing.assert_allclose(ln.get_ydata(), f5.smooth(raw, 2))
    labels = {name: name.upper() for name in result["agents"]}
    named = f5.draw(result, window=2, labels=labels)
    solid = [ln for ln in named.axes[0].get_lines() if ln.get_linestyle() == "-"]
    assert [ln.get_label() for ln in solid] == list(labels.values())


def test_smooth_is_a_trailing_moving_average():
    x = np.array([1.0, 3.0, 2.0, 8.0, 0.0])
    want = [np.mean(x[max(0, i - 2) : i + 1]) for i in range(len(x))]
    np.testing.assert_allclose(f5.smooth(x, 3), want)
    np.testing.assert_array_equal(f5.smooth(x, 1), x)
    with pytest.raises(ValueError, match="window"):
        f5.smooth(x, 0)


def test_figure5_keeps_other_agents_when_adding_one(figure, tmp_path):
    out = str(tmp_path)
    ex.run_figure5(ex.Figure5Config(from_run=(figure["dirs"][0],), out=out), log=lambda s: None)
    r = ex.run_figure5(ex.Figure5Config(from_run=(figure["dirs"][1],), out=out), log=lambda s: None)
    assert set(r["result"]["agents"]) == {"higl", "higl_safe"}


def test_figure5_options_parse_as_before():
    cfg = tyro.cli(
        ex.Figure5Config,
        args=["--from-run", "a", "b", "--time-budget-s", "30", "--resume", "--agents", "higl"],
    )
    assert cfg.from_run == ("a", "b") and cfg.time_budget_s == 30.0 and cfg.resume
    assert cfg.agents == ("higl",)


def test_figure5_from_a_missing_run_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="config.json"):
        ex.run_figure5(ex.Figure5Config(from_run=(str(tmp_path / "nope"),), out=str(tmp_path)))


def _copy_run(src, dst, seed, chunks=None):
    """A run directory's config (base seed changed) and metrics (first `chunks` lines) in dst."""
    os.makedirs(dst)
    with open(os.path.join(src, "config.json")) as f:
        cfg = json.load(f)
    cfg["seed"] = seed
    with open(os.path.join(dst, "config.json"), "w") as f:
        json.dump(cfg, f)
    for name in os.listdir(src):
        if name.startswith("metrics_seed"):
            with open(os.path.join(src, name)) as f:
                lines = f.readlines()
            with open(os.path.join(dst, name), "w") as f:
                f.writelines(lines if chunks is None else lines[:chunks])


def test_runs_of_one_agent_pool_their_seeds_up_to_the_shortest(figure, tmp_path):
    src = figure["dirs"][0]  # higl, 2 seeds, chunks at 200 and 400 steps
    other = str(tmp_path / "higl_seed7")
    _copy_run(src, other, seed=7, chunks=1)
    out = str(tmp_path / "out")
    r = ex.run_figure5(ex.Figure5Config(from_run=(src, other), out=out), log=lambda s: None)
    e = r["result"]["agents"]["higl"]
    a, b = read_history(src, 2), read_history(other, 2)
    assert e["steps"] == [200] and e["seeds"] == 4 and e["base_seeds"] == [0, 7]
    assert e["run_dir"] == [src, other] and e["complete"] is False
    want = np.asarray([a[0]["eval/success"] + b[0]["eval/success"]], float)  # [1, 4]
    np.testing.assert_array_equal(e["success_seeds"], want)
    np.testing.assert_allclose(e["success_mean"], want.mean(1), rtol=1e-12)


def test_pooling_a_run_twice_or_another_experiment_is_refused(figure, tmp_path):
    src = figure["dirs"][0]
    twin = str(tmp_path / "same_seed")
    _copy_run(src, twin, seed=0)
    out = str(tmp_path / "out")
    with pytest.raises(ValueError, match="share a base seed"):
        ex.run_figure5(ex.Figure5Config(from_run=(src, twin), out=out), log=lambda s: None)
    longer = str(tmp_path / "longer_episodes")
    _copy_run(src, longer, seed=3)
    with open(os.path.join(longer, "config.json")) as f:
        cfg = json.load(f)
    cfg["env"]["episode_length"] = 60
    with open(os.path.join(longer, "config.json"), "w") as f:
        json.dump(cfg, f)
    with pytest.raises(ValueError, match="episode_length"):
        ex.run_figure5(ex.Figure5Config(from_run=(src, longer), out=out), log=lambda s: None)


def test_a_run_trained_with_the_shield_is_a_curve_of_its_own(figure, tmp_path):
    """Runs of one agent with and without `agent.shield` are two curves ("higl", "higl_shield",
    legend "HIGL + shield"), each with its training violations per episode. The shielded run
    here is a copy of the HIGL run whose config says shield: the config alone names the curve."""
    import shutil

    plain = figure["dirs"][0]
    shielded = str(tmp_path / "higl_shield_run")
    shutil.copytree(plain, shielded)
    with open(os.path.join(shielded, "config.json")) as f:
        config = json.load(f)
    config["agent"]["shield"] = True
    config["seed"] = 1
    with open(os.path.join(shielded, "config.json"), "w") as f:
        json.dump(config, f)
    cfg = ex.Figure5Config(from_run=(plain, shielded), out=str(tmp_path), name="shield")
    result = ex.run_figure5(cfg, log=lambda s: None)["result"]
    assert set(result["agents"]) == {"higl", "higl_shield"}
    hist = read_history(plain, 2)
    want = np.asarray([h["train/violations"] for h in hist], float).mean(1)
    for e in result["agents"].values():
        np.testing.assert_allclose(e["train_violations_mean"], want, rtol=1e-12)
    assert ex.curve_labels()["higl_shield"] == ex.curve_labels()["higl"] + " + shield"
