<?xml version="1.0" encoding="UTF-8"?>
<root BTCPP_format="4" main_tree_to_execute="EvolvedTree">
  <BehaviorTree ID="EvolvedTree">
    <Parallel name="Parallel" success_count="1" failure_count="1">
      <Action ID="SafeGetSG" name="SafeGetSG" />
      <Action ID="SafeMoveTo" name="SafeMoveTo" />
      <Action ID="CompLkGraph" name="CompLkGraph" />
    </Parallel>
  </BehaviorTree>
  <TreeNodesModel>
    <Action ID="CompLkGraph" />
    <Action ID="SafeGetSG" />
    <Action ID="SafeMoveTo" />
  </TreeNodesModel>
</root>
