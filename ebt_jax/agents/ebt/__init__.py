"""The EBT agent (docs/design.md#agents): the paper's Fig. 3 execution tree with learned leaves.

- `components`: the adapter over trained policies (`Components`, `from_higl`,
  `from_higl_replay`, `coverage_landmarks`, `replay_states`);
- `scripted`: hand-written components (no model) for tests and demos;
- `tree`: the Fig. 3 tree (`fig3_tree`, `execution_tree`), its `Blackboard` and real leaves;
- `execute`: batched execution by the tree or by the policies alone (`run`, `execute_tree`,
  `execute_policy`), and user-defined trees read from BehaviorTree.CPP XML (`read_tree`);
- `evaluate`: a trained run executed by the tree on goals (`evaluate_tree`, the EBT row of
  Table I; the contract of `ebt_jax.evaluate.evaluate_trainer`), one seed's components
  (`seed_components`), Table I's episode and landmark keys (`execution_keys`) and one
  explained episode of a run (`explain_trained`);
- `shield`: the safety decorator over the move (`Shield`, `ShieldConfig`), exact on the twin;
- `explain`: one executed episode explained from its records (`explain`, `summarize`);
- `demo`: the same tree over stub leaves (`ebt-jax demo`).
"""

from ebt_jax.agents.ebt.components import (
    Components,
    coverage_landmarks,
    from_higl,
    from_higl_replay,
    replay_states,
)
from ebt_jax.agents.ebt.evaluate import (
    check_tree_agent,
    evaluate_policy,
    evaluate_tree,
    execution_keys,
    explain_trained,
    seed_components,
    shielded_executor,
    tree_executor,
)
from ebt_jax.agents.ebt.execute import (
    EXECUTORS,
    Execution,
    StepRecords,
    display_program,
    execute_policy,
    execute_tree,
    node_names,
    read_tree,
    run,
    tree_stem,
)
from ebt_jax.agents.ebt.tree import (
    ACTIONS,
    CONDITIONS,
    Blackboard,
    ExecConfig,
    execution_tree,
    fig3_leaves,
    fig3_tree,
    init_blackboard,
)

__all__ = [
    "ACTIONS",
    "CONDITIONS",
    "EXECUTORS",
    "Blackboard",
    "Components",
    "ExecConfig",
    "Execution",
    "StepRecords",
    "check_tree_agent",
    "coverage_landmarks",
    "display_program",
    "evaluate_policy",
    "evaluate_tree",
    "explain_trained",
    "execute_policy",
    "execute_tree",
    "execution_keys",
    "execution_tree",
    "fig3_leaves",
    "fig3_tree",
    "from_higl",
    "from_higl_replay",
    "init_blackboard",
    "node_names",
    "read_tree",
    "replay_states",
    "seed_components",
    "shielded_executor",
    "run",
    "tree_executor",
    "tree_stem",
]
