"""Every `ebt-jax` command: a bad argument or config value is one line naming the field, the value
and what is allowed, exit status 2, no traceback, before anything compiles."""

import os
import subprocess
import sys

import jax
import pytest

from ebt_jax import cli

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.mark.parametrize(
    "argv, line",
    [
        (["train", "tiny-higl", "--num-seeds", "0"], "num_seeds=0: must be an integer >= 1"),
        (["train", "tiny-higl", "--total-steps", "-5"], "total_steps=-5: must be an integer >= 1"),
        (
            ["train", "tiny-higl", "--agent.critic-lr", "nan"],
            "agent.critic_lr=nan: must be a finite number > 0",
        ),  # fmt: skip
        (
            ["train", "tiny-higl", "--agent.high-discount", "1.5"],
            "agent.high_discount=1.5: must be a finite number in [0, 1]",
        ),  # fmt: skip
        (["train", "tiny-higl", "--env.eps", "inf"], "env.eps=inf: must be a finite number >= 0"),
        (
            ["train", "tiny-higl", "--env.backend", "warp"],
            "env.backend='warp': must be one of 'mjx', 'kinematic'",
        ),  # fmt: skip
        (
            ["train", "tiny-higl", "--env.eval-goal", "2", "4"],
            "env.eval_goal=(2.0, 4.0): must be an (x, y) point in the free space",
        ),  # fmt: skip
        (
            ["train", "tiny-higl", "--agent.k", "7"],
            "env.episode_length=50: must be a multiple of agent.k (7)",
        ),  # fmt: skip
        (["train", "tiny-higl", "--max-chunks", "0"], "max_chunks=0: must be an integer >= 1"),
        (
            ["train", "tiny-higl", "--num-seeds", "abc"],
            "--num-seeds: invalid literal for int() with base 10: 'abc' (takes --num-seeds INT)",
        ),  # fmt: skip
        (["train", "tiny-higl", "--no-such-flag", "1"], "Unrecognized options: --no-such-flag"),
        (["eval", "no/such/run"], "no/such/run/config.json not found"),
        (
            ["eval", "no/such/run", "--executor", "both"],
            "invalid choice 'both' for argument '--executor'",
        ),  # fmt: skip
        (["table1", "--seeds", "0"], "seeds=0: must be an integer >= 1"),
        (["figure5", "--seeds", "0"], "seeds=0: must be an integer >= 1"),
        (["sweep", "--time-budget-s", "nan"], "time_budget_s=nan: must be a finite number >= 0"),
        (["demo", "--batch", "x"], "--batch: invalid literal for int()"),
        (["trian"], "Unrecognized options: trian"),
        (["evolve", "--population", "8"], "breeding.elites (8) must be < population (8)"),
        (["evolve", "--population", "1"], "population must be >= 2, got 1"),
    ],
)
def test_bad_input_is_one_line_and_exit_status_2(argv, line, capsys, monkeypatch):
    def no_compile(*a, **k):
        raise AssertionError("compiled before refusing")

    monkeypatch.setattr(jax, "jit", no_compile)
    with pytest.raises(SystemExit) as exit_:
        cli.main(argv)
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    command = argv[0] if argv[0] in cli.COMMANDS else None
    assert err.startswith(f"ebt-jax {command}: " if command else "ebt-jax: ")
    assert line in err


def test_the_entry_point_exits_2_with_one_line():
    proc = subprocess.run(
        [sys.executable, "-m", "ebt_jax.cli", "train", "tiny-higl", "--num-seeds", "0"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        env={**os.environ, "JAX_PLATFORMS": "cpu"},
    )
    assert proc.returncode == 2
    assert proc.stderr == "ebt-jax train: num_seeds=0: must be an integer >= 1\n"
    assert "ebt-jax train: agent=" not in proc.stdout  # refused before the run starts


def test_one_line_keeps_the_message_and_usage_of_a_tyro_box():
    box = (
        "╭─ Value error ───────────╮\n"
        "│ Error parsing --x: bad  │\n"
        "│ value 'y'               │\n"
        "│ ─────────────────────── │\n"
        "│ Argument helptext:      │\n"
        "│     --x INT             │\n"
        "│     the x. (default: 1) │\n"
        "│ ─────────────────────── │\n"
        "│ For full helptext, see  │\n"
        "╰─────────────────────────╯\n"
    )
    assert cli.one_line(box) == "--x: bad value 'y' (takes --x INT)"
