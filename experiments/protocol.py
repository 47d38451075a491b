"""Train (or inspect) the runs of a pre-registered protocol (``ebt_jax.results.protocol``).

    python experiments/protocol.py show --protocol cpu          # the protocol, as registered
    python experiments/protocol.py train --protocol cpu [--time-budget-s 2700] [--agents higl]
    python experiments/protocol.py status --protocol cpu        # steps reached per run
    python experiments/protocol.py estimate --protocol paper    # expected wall-clock on an H100

``train`` trains the agents' runs into ``<runs_root>/<name>/<agent>`` as one compiled program
(every agent x S seeds vmapped, ``ebt_jax.train.joint``; ``--no-one-program``: each agent's S
seeds in turn), resuming from their checkpoints, until the protocol's budget or the
time budget (stopping at a chunk boundary: run it again to continue). A run directory that exists
but does not match the protocol is refused (one line), never overwritten. Then:
``ebt-jax table1 --protocol cpu`` and ``ebt-jax figure5 --protocol cpu``.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
from typing import Literal

import tyro

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from ebt_jax.results import protocol as proto  # noqa: E402


@dataclasses.dataclass(frozen=True)
class Args:
    """Train, show or check a protocol's runs."""

    # what to do
    action: tyro.conf.Positional[Literal["show", "train", "status", "estimate"]]
    # the protocol (ebt_jax.results.protocol.PROTOCOLS)
    protocol: str = "cpu"
    # where its runs live (default: the protocol's runs_root)
    runs_root: str | None = None
    # train only these agents (default: every trained agent of the protocol)
    agents: tuple[str, ...] | None = None
    # wall-clock budget of this invocation, all agents together (None: until done)
    time_budget_s: float | None = None
    # train the agents as one compiled program, their runs x seeds vmapped together
    # (ebt_jax.train.joint; the runs must stand at the same chunk); off: one after another
    one_program: bool = True


RESULTS = os.path.join(
    os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "benchmarks", "results"
)


def _rows(name: str) -> dict[str, float]:
    with open(os.path.join(RESULTS, name)) as f:
        return {r["name"]: r["value"] for r in json.load(f)["rows"]}


def estimate(p: proto.Protocol) -> dict[str, float]:
    """Expected training wall-clock of the protocol on one H100, from the op count per env step
    (``train_ops_higl_walls.json``, MJX) and the H100's measured seconds per op: the 4-seed
    paper training timed there (``h100/train_sps.json``) over its commit's op count (the
    baseline of ``train_ops.json``). Every trained agent is one program of S vmapped seeds."""
    ops = _rows("train_ops_higl_walls.json")["train_ops/ours/mjx/total"]
    h100_sps = _rows(os.path.join("h100", "train_sps.json"))["train_higl_mjx/envs1/env_steps_per_s"]
    h100_ops = _rows("train_ops.json")["train_ops/baseline/mjx/total"]
    s_per_op = 4 / h100_sps / h100_ops
    train_s = len(p.trained) * p.total_steps * ops * s_per_op
    return {"ops_per_env_step": ops, "s_per_op_h100": s_per_op, "train_s": train_s}


def main(args: Args) -> None:
    p = proto.get(args.protocol, args.runs_root)
    agents = args.agents or p.trained
    unknown = sorted(set(agents) - set(p.trained))
    if unknown:
        raise SystemExit(f"--agents: {unknown} are not trained by protocol {p.name} ({p.trained})")
    if args.action == "show":
        print(json.dumps(dataclasses.asdict(p), indent=2))
        return
    if args.action == "estimate":
        e = estimate(p)
        print(f"protocol {p.name}: {len(p.trained)} programs x {p.seeds} seeds x {p.total_steps} "
              f"steps at {e['ops_per_env_step']:,.0f} ops per env step, "
              f"{e['s_per_op_h100'] * 1e6:.2f} us per op on an H100: expected training "
              f"{e['train_s'] / 60:.1f} min (target 10, goal 2)")  # fmt: skip
        return
    if args.action == "status":
        for a in agents:
            d = p.run_dir(a)
            print(f"{a}: {proto.steps_done(d)} / {p.total_steps} steps ({d})")
        return
    from ebt_jax.train import HostConfig, Trainer
    from ebt_jax.train.joint import JointTrainer

    todo = []
    for a in agents:
        d = p.run_dir(a)
        if os.path.exists(os.path.join(d, "config.json")):
            proto.check_run(p, a, final=False)
        if proto.steps_done(d) >= p.total_steps:
            print(f"{a}: done ({d})")
        else:
            todo.append(a)
    if args.one_program and len(todo) > 1:
        print(f"== protocol {p.name}: {', '.join(todo)} as one program, {p.seeds} seeds each, "
              f"{p.total_steps} steps -> {p.runs_root}/{p.name}/")  # fmt: skip
        runs = [(p.config(a), HostConfig(out_dir=p.run_dir(a))) for a in todo]
        try:
            JointTrainer(runs).fit(resume=True, time_budget_s=args.time_budget_s)
        except ValueError as e:
            raise SystemExit(f"{e} (or train them one after another: --no-one-program)") from None
        return
    t0 = time.perf_counter()
    for a in todo:
        d = p.run_dir(a)
        left = (
            None if args.time_budget_s is None else args.time_budget_s - (time.perf_counter() - t0)
        )
        if left is not None and left <= 0:
            print(f"time budget spent before {a}")
            break
        print(f"== protocol {p.name}: {a}, {p.seeds} seeds, {p.total_steps} steps -> {d}")
        trainer = Trainer(p.config(a), HostConfig(out_dir=d))
        trainer.fit(resume=True, time_budget_s=left)


if __name__ == "__main__":
    main(tyro.cli(Args, description=__doc__))
