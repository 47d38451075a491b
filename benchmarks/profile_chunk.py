"""Where one steady training chunk's time goes on this device, by part of the step.

The chunk timed by ``train_sps`` (``--preset``, ``--agent``, ``--seeds`` vmapped seeds, one env
each, ``--chunk-steps`` env steps per seed, just past the planner start) is compiled once ahead
of time, run once to warm up, then run once under ``jax.profiler.trace``. Each
kernel of the trace names the HLO instruction it executes (``args.hlo_op``); the compiled
program's own HLO text gives that instruction's part of the step, by the named scopes
``train_ops`` counts ops with (``benchmarks.train_ops.Counter.part_by_instruction``:
``low_update``, ``rnd``, ``high_update``, ``planner``, ``env_actor``, ``adjacency``,
``evaluation``, ``rest``). Per part: kernel time, its share of all kernel time, and kernels per
env step; for the chunk: wall-clock, kernel time, and the busy fraction (the union of kernel
intervals over the wall-clock: well below 1, the device waits on launches, i.e. the chunk is
latency-bound). The ``--top`` longest instructions are listed with their part, op name, output
shape, kernel count and the source lines of what they fuse, and the time
of all the trace's device events (``device_events_s``: what the parts leave out shows as the
difference to ``kernel_s``).

On a GPU the device's kernel events are used (the trace's ``/device:GPU`` process); on a CPU,
XLA's thunks of the host's executor (control flow thunks, which contain others, excluded).

    python -m benchmarks.profile_chunk              # paper preset, HIGL, 8 seeds, 500 steps
    python -m benchmarks.profile_chunk --preset tiny --seeds 2 --chunk-steps 200 --results-dir /tmp
    python -m benchmarks.profile_chunk --agent higl --one-program-with higl_safe   # the protocol's program

Writes ``benchmarks/results/profile_chunk.json`` (docs/design.md#benchmarks format; the detailed
report under ``"profile"``); the trace stays in ``--trace-dir``.
"""

from __future__ import annotations

import dataclasses
import glob
import gzip
import os
import re
import sys
import time
from collections import defaultdict
from typing import Literal

import tyro

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from benchmarks._common import chunk_trainer, row, write_results  # noqa: E402
from benchmarks.train_ops import PARTS, Counter, op_names_in_cache_key, steady_chunk  # noqa: E402
from ebt_jax.agents.registry import default_agent  # noqa: E402
from ebt_jax.results.experiments import AgentName, PresetName  # noqa: E402

# Instructions whose kernels contain others' (a CPU trace nests the thunks of their bodies).
CONTAINERS = frozenset({"while", "conditional", "call"})


@dataclasses.dataclass(frozen=True)
class ProfileConfig:
    """Profile one steady training chunk by part of the step."""

    # the training preset
    preset: PresetName = "paper"
    # the agent trained (default: the registry's default agent)
    agent: AgentName = default_agent()
    # further agents trained in one program with ``agent`` (ebt_jax.train.joint, seed ids
    # shared); the protocol's program: --agent higl --one-program-with higl_safe
    one_program_with: tuple[AgentName, ...] = ()
    # seeds vmapped in the program per agent (the protocol's: 8 per agent)
    seeds: int = 8
    # env steps per seed of the profiled chunk
    # (one evaluation per chunk whatever its length: a short chunk keeps the trace small and
    # over-weights the evaluation, reported as its own part)
    chunk_steps: int = 500
    # physics backend (None: the preset's)
    backend: Literal["mjx", "kinematic"] | None = None
    # results file NAME.json
    name: str = "profile_chunk"
    # where the results file goes (None: benchmarks/results)
    results_dir: str | None = None
    # where the trace is written
    trace_dir: str = "/tmp/profile_chunk"
    # also write the compiled program's HLO text here, gzipped (e.g. OUT/run_chunk.hlo.gz), to
    # read a listed instruction's fused computation
    hlo_out: str | None = None
    # instructions listed by kernel time
    top: int = 15

    def validate(self) -> None:
        if self.seeds < 1 or self.chunk_steps < 1:
            raise ValueError(
                f"seeds and chunk_steps must be >= 1, got {self.seeds}, {self.chunk_steps}"
            )


def trace_events(trace_dir: str) -> list[dict]:
    """Every event of the newest trace under ``trace_dir`` (its ``.xplane.pb``, read with
    ``jax.profiler.ProfileData``: all events, where the trace viewer's JSON keeps the first
    million) as ``{"process": plane name, "name", "ts", "dur" (µs), "args": the event's
    stats}``."""
    from jax.profiler import ProfileData

    paths = sorted(glob.glob(os.path.join(trace_dir, "**", "*.xplane.pb"), recursive=True),
                   key=os.path.getmtime)  # fmt: skip
    if not paths:
        raise FileNotFoundError(f"no .xplane.pb trace under {trace_dir}")
    out = []
    for plane in ProfileData.from_file(paths[-1]).planes:
        for line in plane.lines:
            for e in line.events:
                out.append({"process": plane.name, "name": e.name, "ts": e.start_ns / 1e3,
                            "dur": e.duration_ns / 1e3, "args": dict(e.stats)})  # fmt: skip
    return out


def module_name(hlo_text: str) -> str:
    """The HLO module name of a compiled program's text (its first line), as trace events name
    it in ``args.hlo_module``."""
    return hlo_text.split("\n", 1)[0].split()[1].rstrip(",")


def kernel_name(instruction: str) -> str:
    """The name XLA gives the GPU kernel of an HLO instruction (``.`` and ``-`` become ``_``)."""
    return instruction.replace(".", "_").replace("-", "_")


def kernel_events(events: list[dict], module: str, parts: dict) -> list[dict]:
    """The kernels of HLO module ``module`` that ``parts`` (instruction name -> (part, Instr))
    knows, each with its instruction as ``"op"``, from the device's processes when the trace
    has any, else the host's. A kernel is known by its ``hlo_op``, or, inside a command buffer
    (a CUDA graph: ``hlo_op`` names the buffer), by its own name (:func:`kernel_name`)."""
    by_kernel = {kernel_name(name): name for name in parts}
    ours = []
    for e in events:
        args = e.get("args", {})
        if args.get("hlo_module") != module:
            continue
        op = args.get("hlo_op")
        op = op if op in parts else by_kernel.get(e.get("name", ""))
        if op is not None and parts[op][1].opcode not in CONTAINERS:
            ours.append({**e, "op": op})
    device = [e for e in ours if e["process"].startswith("/device:")]
    return device or ours


def busy_us(events: list[dict]) -> float:
    """Microseconds covered by the union of the events' intervals."""
    total, end = 0.0, float("-inf")
    for start, stop in sorted((e["ts"], e["ts"] + e["dur"]) for e in events):
        if stop > end:
            total += stop - max(start, end)
            end = stop
    return total


_SOURCE = re.compile(r'source_file="([^"]*)" source_line=(\d+)')
_FRAME = re.compile(r"stack_frame_id=(\d+)")


def stack_frames(hlo_text: str) -> dict[str, str]:
    """``stack_frame_id`` -> ``file:line`` (file name only) of the innermost frame, from the
    module's ``FileNames`` / ``FileLocations`` / ``StackFrames`` tables (newer XLA's metadata)."""
    tables: dict[str, dict[str, str]] = defaultdict(dict)
    current = None
    for line in hlo_text.splitlines():
        if line in ("FileNames", "FunctionNames", "FileLocations", "StackFrames"):
            current = line
        elif line.startswith(("%", "ENTRY")):  # the tables precede the computations
            break
        elif current and line[:1].isdigit():
            ident, rest = line.split(" ", 1)
            tables[current][ident] = rest
    files = {k: os.path.basename(v.strip('"')) for k, v in tables["FileNames"].items()}
    where = {}
    for k, v in tables["FileLocations"].items():
        f = re.search(r"file_name_id=(\d+)", v)
        n = re.search(r"\bline=(\d+)", v)
        if f and n:
            where[k] = f"{files.get(f.group(1), '?')}:{n.group(1)}"
    frames = {}
    for k, v in tables["StackFrames"].items():
        loc = re.search(r"file_location_id=(\d+)", v)
        if loc and loc.group(1) in where:
            frames[k] = where[loc.group(1)]
    return frames


def output_shape(ins) -> str:
    """The instruction's result shape as its HLO line writes it (a tuple's in full)."""
    return ins.line.split(" = ", 1)[1].rsplit(f" {ins.opcode}(", 1)[0]


def sources(instrs, frames: dict[str, str] | None = None) -> list[str]:
    """The distinct ``file:line`` of the instructions' metadata (a source line, or a stack frame
    of ``frames``), in order."""
    found = []
    for i in instrs:
        if m := _SOURCE.search(i.line):
            found.append(f"{os.path.basename(m.group(1))}:{m.group(2)}")
        elif (m := _FRAME.search(i.line)) and frames and m.group(1) in frames:
            found.append(frames[m.group(1)])
    return list(dict.fromkeys(found))


def summarise(
    kernels: list[dict], parts: dict, wall_s: float, env_steps: int, top_n: int = 15
) -> dict:
    """Per part and overall (see the module docstring)."""
    time_us: dict[str, float] = defaultdict(float)
    count: dict[str, int] = defaultdict(int)
    by_op: dict[str, float] = defaultdict(float)
    calls: dict[str, int] = defaultdict(int)
    for e in kernels:
        op = e["op"]
        time_us[parts[op][0]] += e["dur"]
        count[parts[op][0]] += 1
        by_op[op] += e["dur"]
        calls[op] += 1
    total = sum(time_us.values())
    top = sorted(by_op.items(), key=lambda kv: -kv[1])[:top_n]
    return {
        "wall_s": wall_s,
        "kernel_s": total / 1e6,
        "busy_fraction": busy_us(kernels) / 1e6 / wall_s,
        "kernels": len(kernels),
        "env_steps_per_seed": env_steps,
        "parts": {
            p: {
                "kernel_s": time_us[p] / 1e6,
                "share": time_us[p] / total if total else 0.0,
                "kernels_per_env_step": count[p] / env_steps,
            }
            for p in PARTS
        },
        "top": [
            {
                "hlo_op": op,
                "part": parts[op][0],
                "opcode": parts[op][1].opcode,
                "op_name": parts[op][1].op_name,
                "kernel_s": us / 1e6,
                "calls": calls[op],
                "shape": output_shape(parts[op][1]),
            }
            for op, us in top
        ],  # fmt: skip
    }


def profile(cfg: ProfileConfig) -> dict:
    """Compile, warm up and trace one steady chunk; the :func:`summarise` report."""
    import jax
    import jax.numpy as jnp

    cfg.validate()
    agents = (cfg.agent, *cfg.one_program_with)
    trainer = chunk_trainer(cfg.preset, agents, cfg.seeds, 1, cfg.backend, cfg.chunk_steps)
    tcfg, fn = trainer.cfg, trainer._run_chunk
    chunk = steady_chunk(tcfg)
    state = trainer.init_state()
    t0 = time.perf_counter()
    with op_names_in_cache_key():
        compiled = fn.lower(state, jnp.int32(chunk)).compile()
    compile_s = time.perf_counter() - t0
    text = compiled.as_text()
    module = module_name(text)
    counter = Counter(text)
    parts = counter.part_by_instruction()
    state, _ = compiled(state, jnp.int32(chunk))
    jax.block_until_ready(state)
    with jax.profiler.trace(cfg.trace_dir):
        t0 = time.perf_counter()
        state, _ = compiled(state, jnp.int32(chunk + 1))
        jax.block_until_ready(state)
        wall = time.perf_counter() - t0
    events = trace_events(cfg.trace_dir)
    kernels = kernel_events(events, module, parts)
    if not kernels:
        raise RuntimeError(f"the trace under {cfg.trace_dir} has no kernels of module {module}")
    if cfg.hlo_out:
        os.makedirs(os.path.dirname(os.path.abspath(cfg.hlo_out)), exist_ok=True)
        with gzip.open(cfg.hlo_out, "wt") as f:
            f.write(text)
    report = summarise(kernels, parts, wall, tcfg.eval_every_steps, cfg.top)
    frames = stack_frames(text)
    for t in report["top"]:
        ins = parts[t["hlo_op"]][1]
        fused = counter.comps.get(ins.attr("calls"), ())
        if not t["op_name"]:  # a fusion without an op name: the op names of what it fuses
            t["op_name"] = " | ".join(dict.fromkeys(i.op_name for i in fused if i.op_name))[:400]
        # the source lines of the instruction and of what it fuses (the code to look at)
        t["sources"] = sources([ins, *fused], frames)[:12]
    # device events no instruction of the chunk accounts for (copies, graphs, other modules)
    device = [e for e in events if e["process"].startswith("/device:")]
    report["device_events_s"] = sum(e["dur"] for e in device) / 1e6
    report.update(compile_s=compile_s, module=module, preset=cfg.preset, agent=cfg.agent,
                  agents=list(agents), seeds=cfg.seeds, backend=tcfg.env.backend)  # fmt: skip
    return report


def main(argv=None) -> dict:
    cfg = tyro.cli(ProfileConfig, args=argv, description=__doc__)
    report = profile(cfg)
    tag, n = f"profile_chunk/{'+'.join(report['agents'])}_{report['backend']}", cfg.seeds
    rows = [
        row(f"{tag}/wall_s", n, report["wall_s"], f"s per {cfg.chunk_steps}-step chunk"),
        row(f"{tag}/kernel_s", n, report["kernel_s"], "s of kernels per chunk"),
        row(f"{tag}/busy_fraction", n, report["busy_fraction"], "union of kernels / wall-clock"),
    ]
    for p, v in report["parts"].items():
        rows.append(row(f"{tag}/{p}/share", n, v["share"], "share of kernel time"))
        rows.append(row(f"{tag}/{p}/kernels_per_env_step", n, v["kernels_per_env_step"], "kernels per env step"))  # fmt: skip
    write_results(cfg.name, rows, {}, extra_versions=("mujoco", "mujoco-mjx", "optax"),
                  results_dir=cfg.results_dir, extra={"profile": report})  # fmt: skip
    for t in report["top"][:5]:
        print(f"  {t['kernel_s']:9.4f} s  {t['part']:12s} {t['opcode']:10s} {t['op_name'][-90:]}")
    return report


if __name__ == "__main__":
    main()
