"""Table I: HIGL, HIGL Safe and EBT executed on the paper's five goals (docs/design.md#results).

Trains (or loads, with --run AGENT=RUN_DIR ...) each agent for several seeds,
executes each seed on the five goals (500 episodes per goal by default, batched), and writes
``experiments/results/table1.{json,md,csv}`` plus the raw per-episode records
``table1_records.npz`` from which every number is recomputed. The logic is
``ebt_jax.results.experiments.run_table1`` (also ``ebt-jax table1``).

    python experiments/table1.py --preset quick --seeds 2
    python experiments/table1.py --run higl=runs/a higl_safe=runs/b --episodes-per-goal 500
"""

from __future__ import annotations

import os
import sys

import tyro

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from ebt_jax.results.experiments import Table1Config, run_table1  # noqa: E402


def main(argv: list[str] | None = None) -> None:
    run_table1(tyro.cli(Table1Config, args=argv, description=__doc__))


if __name__ == "__main__":
    main()
