"""benchmarks/profile_chunk.py: a traced steady chunk's kernels are summed by part of the step
(the parts train_ops counts), and the report is well formed (no timing asserts)."""

from __future__ import annotations

import gzip
import json
import os
import sys

import jax
import jax.numpy as jnp
import pytest

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))

from benchmarks import profile_chunk, train_ops  # noqa: E402


def test_busy_time_is_the_union_of_the_kernel_intervals():
    events = [{"ts": 0.0, "dur": 4.0}, {"ts": 2.0, "dur": 4.0}, {"ts": 10.0, "dur": 1.0}]
    assert profile_chunk.busy_us(events) == 7.0


def test_every_instruction_gets_the_part_of_its_scope_or_its_loop():
    def f(x, w):
        def body(c, _):
            with jax.named_scope("low_update"):
                c = jnp.tanh(c @ w)
            return c, None

        with jax.named_scope("env_actor"):
            x = jnp.sin(x) * 2.0
        return jax.lax.scan(body, x, None, length=3)[0]

    x = jnp.ones((8, 8))
    parts = train_ops.Counter(jax.jit(f).lower(x, x).compile().as_text()).part_by_instruction()
    by_opcode = {(ins.opcode, part) for part, ins in parts.values()}
    assert ("while", "rest") in by_opcode
    dots = [part for part, ins in parts.values() if "dot_general" in ins.op_name]
    assert dots and set(dots) == {"low_update"}
    assert any(part == "env_actor" for part, _ in parts.values())


def test_profile_of_a_tiny_chunk_writes_every_part(tmp_path):
    report = profile_chunk.main(["--preset", "tiny", "--seeds", "1", "--chunk-steps", "200",
                                 "--results-dir", str(tmp_path), "--top", "6",
                                 "--hlo-out", str(tmp_path / "hlo" / "chunk.hlo.gz"),
                                 "--trace-dir", str(tmp_path / "trace")])  # fmt: skip
    shares = [v["share"] for v in report["parts"].values()]
    assert sum(shares) == pytest.approx(1.0)
    assert report["parts"]["low_update"]["kernels_per_env_step"] > 0
    assert report["parts"]["env_actor"]["kernels_per_env_step"] > 0
    assert 0 < report["busy_fraction"] and report["kernel_s"] > 0
    tops = [t["kernel_s"] for t in report["top"]]
    assert tops == sorted(tops, reverse=True) and len(tops) == 6
    # each listed instruction: its kernels, its output shape and the project lines it computes
    assert all(t["calls"] >= 1 and t["shape"] for t in report["top"])
    lines = [s for t in report["top"] for s in t["sources"]]
    assert lines and all(s.rsplit(":", 1)[1].isdigit() for s in lines)
    assert any(s.split(":")[0].endswith(".py") for s in lines)
    with gzip.open(tmp_path / "hlo" / "chunk.hlo.gz", "rt") as f:
        assert f.readline().startswith(f"HloModule {report['module']}")
    written = json.loads((tmp_path / "profile_chunk.json").read_text())
    names = {r["name"] for r in written["rows"]}
    assert report["agents"] == [report["agent"]]
    assert f"profile_chunk/{report['agent']}_kinematic/planner/share" in names
    assert written["profile"]["module"] == report["module"]


def test_a_joint_chunk_is_lowered_compiled_and_called_with_its_run_values_bound():
    """benchmarks._common.JointChunk's stages: the joint program takes (values, state, chunk);
    lowered, compiled and called through the binding, it takes (state, chunk) alone."""
    from benchmarks._common import _BoundChunk

    fn = jax.jit(lambda values, state, chunk: (state * values["scale"] + chunk, chunk))
    bound = _BoundChunk(fn, {"scale": jnp.float32(3.0)})
    state = jnp.ones(4)
    compiled = bound.lower(state, jnp.int32(2)).compile()
    assert "HloModule" in compiled.as_text()
    for out in (compiled(state, jnp.int32(2)), bound(state, jnp.int32(2))):
        assert out[0].tolist() == [5.0] * 4 and int(out[1]) == 2


def test_the_joint_chunk_of_two_agents_builds_one_state_for_all_runs():
    from benchmarks._common import chunk_trainer

    joint = chunk_trainer("tiny", ("higl", "higl_safe"), 2, 1, None, 200)
    assert joint.runs == 2 and joint.cfg.agent.name == "higl"
    state = jax.eval_shape(joint.init_state)
    # the runs' seeds are rows of one state: 2 runs x 2 seeds
    assert {x.shape[0] for x in jax.tree.leaves(state)} == {4}
    assert chunk_trainer("tiny", ("higl",), 2, 1, None, 200).runs == 1


def test_stack_frames_name_the_innermost_file_and_line():
    text = "\n".join([
        "HloModule m", "", "FileNames", '1 "/a/program.py"', '2 "/b/point_physics.py"', "",
        "FunctionNames", '1 "f"', "", "FileLocations",
        "1 {file_name_id=1 function_name_id=1 line=148 end_line=148 column=1 end_column=2}",
        "2 {file_name_id=2 function_name_id=1 line=147 end_line=147 column=1 end_column=2}", "",
        "StackFrames", "1 {file_location_id=1 parent_frame_id=1}",
        "2 {file_location_id=2 parent_frame_id=1}", "",
        "ENTRY %main {", "}"])  # fmt: skip
    frames = profile_chunk.stack_frames(text)
    assert frames == {"1": "program.py:148", "2": "point_physics.py:147"}

    class Ins:
        def __init__(self, line):
            self.line = line

    ins = [Ins("%a = f32[] add() metadata={op_name=\"x\" stack_frame_id=2}"),
           Ins('%b = f32[] add() metadata={source_file="/c/td3.py" source_line=9}'),
           Ins("%c = f32[] add() metadata={stack_frame_id=2}")]  # fmt: skip
    assert profile_chunk.sources(ins, frames) == ["point_physics.py:147", "td3.py:9"]


def test_a_kernel_inside_a_command_buffer_is_known_by_its_own_name():
    """On a GPU, kernels replayed from a CUDA graph carry the buffer's hlo_op; their names are
    the instructions' with '.' and '-' as '_'."""

    class Ins:
        opcode = "fusion"

    parts = {"loop_add_fusion.3": ("low_update", Ins()), "input-reduce.1": ("rnd", Ins())}
    gpu = "/device:GPU:0"
    events = [
        {"process": gpu, "name": "loop_add_fusion_3", "ts": 0, "dur": 1,
         "args": {"hlo_module": "m", "hlo_op": "command_buffer_7"}},
        {"process": gpu, "name": "x", "ts": 0, "dur": 1,
         "args": {"hlo_module": "m", "hlo_op": "input-reduce.1"}},
        {"process": gpu, "name": "memcpy32_post", "ts": 0, "dur": 1,
         "args": {"hlo_module": "m", "hlo_op": "command_buffer_7"}},
        {"process": "/host:CPU", "name": "loop_add_fusion_3", "ts": 0, "dur": 1,
         "args": {"hlo_module": "m", "hlo_op": "loop_add_fusion.3"}},
    ]  # fmt: skip
    kernels = profile_chunk.kernel_events(events, "m", parts)
    assert [k["op"] for k in kernels] == ["loop_add_fusion.3", "input-reduce.1"]
