<?xml version="1.0" encoding="UTF-8"?>
<root BTCPP_format="4" main_tree_to_execute="EvolvedTree">
  <BehaviorTree ID="EvolvedTree">
    <Parallel name="Parallel" success_count="4" failure_count="1">
      <Action ID="SafeMoveTo" name="SafeMoveTo" />
      <Condition ID="Done?" name="Done?" />
      <Action ID="CompLkGraph" name="CompLkGraph" />
      <Action ID="SafeGetSG" name="SafeGetSG" />
    </Parallel>
  </BehaviorTree>
  <TreeNodesModel>
    <Action ID="CompLkGraph" />
    <Action ID="SafeGetSG" />
    <Action ID="SafeMoveTo" />
    <Condition ID="Done?" />
  </TreeNodesModel>
</root>
