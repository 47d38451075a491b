"""Figure 5: training curves (eval success on goal (0, 8) and violations) vs env steps, mean ± std over seeds.

Trains each agent with a preset (``paper``: HIGL's budget, 500k env steps per seed, evaluation every
5000 steps), all seeds of an agent in one compiled program, then writes
``experiments/results/figure5.json`` (docs/design.md#results keys, merged with agents already in the file) and
``figure5.png``: every curve smoothed alike (moving average, --smoothing-window), the dashed red
line at the most violations an episode can have (its length, 500 in the paper). The logic is
``ebt_jax.results.experiments.run_figure5`` (also ``ebt-jax figure5``).

    python experiments/figure5.py --seeds 4                               # GPU: the paper's run
    python experiments/figure5.py --agents higl --preset quick            # CPU: minutes, reduced scale
    python experiments/figure5.py --from-run runs/a runs/b --name figure5_cpu  # curves of existing
        # (finished or interrupted) `ebt-jax train` run directories, no training
"""

from __future__ import annotations

import os
import sys

import tyro

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from ebt_jax.results.experiments import Figure5Config, run_figure5  # noqa: E402


def main(argv: list[str] | None = None) -> None:
    run_figure5(tyro.cli(Figure5Config, args=argv, description=__doc__))


if __name__ == "__main__":
    main()
