<?xml version="1.0"?>
<!-- Test robot: a tree with branches, non-axis-aligned axes, continuous and prismatic
     joints, revolute and prismatic mimic joints with multipliers and offsets. (Pinocchio
     supports neither a mimic of a mimic nor a mimic of another joint type, so those are
     tested in tests/core.rs only.) -->
<robot name="branchy">
  <link name="world"/>
  <link name="base"/>
  <link name="l1"/>
  <link name="l2"/>
  <link name="tool"/>
  <link name="tool_optical"/>
  <link name="aux1"/>
  <link name="aux_tip"/>
  <link name="aux2"/>
  <link name="side"/>
  <link name="slider"/>
  <joint name="mount" type="fixed">
    <parent link="world"/><child link="base"/>
    <origin xyz="0.1 -0.2 0.3" rpy="0.3 -0.2 1.1"/>
  </joint>
  <joint name="j1" type="revolute">
    <parent link="base"/><child link="l1"/>
    <origin xyz="0 0 0.15" rpy="0 0.1 0"/>
    <axis xyz="0.6 0 0.8"/>
    <limit lower="-2.0" upper="2.0" effort="1" velocity="1"/>
  </joint>
  <joint name="j2" type="continuous">
    <parent link="l1"/><child link="l2"/>
    <origin xyz="0.2 0.05 0" rpy="-0.4 0 0.2"/>
    <axis xyz="0 1 0"/>
  </joint>
  <joint name="j3" type="prismatic">
    <parent link="l2"/><child link="tool"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/>
    <axis xyz="0 0.6 0.8"/>
    <limit lower="-0.05" upper="0.3" effort="1" velocity="1"/>
  </joint>
  <joint name="optical" type="fixed">
    <parent link="tool"/><child link="tool_optical"/>
    <origin xyz="0.01 0.02 0.03" rpy="-1.5707963 0 -1.5707963"/>
  </joint>
  <joint name="m1" type="revolute">
    <parent link="l1"/><child link="aux1"/>
    <origin xyz="-0.1 0 0.05" rpy="0.2 0.3 0.4"/>
    <axis xyz="1 0 0"/>
    <limit lower="-10" upper="10" effort="1" velocity="1"/>
    <mimic joint="j1" multiplier="-2" offset="0.3"/>
  </joint>
  <joint name="aux_fixed" type="fixed">
    <parent link="aux1"/><child link="aux_tip"/>
    <origin xyz="0 0.07 0" rpy="0 0 0.5"/>
  </joint>
  <joint name="m2" type="revolute">
    <parent link="aux_tip"/><child link="aux2"/>
    <origin xyz="0 0 0.02" rpy="0 0 0"/>
    <axis xyz="0 0.8 0.6"/>
    <limit lower="-10" upper="10" effort="1" velocity="1"/>
    <mimic joint="j1" multiplier="0.5" offset="-0.1"/>
  </joint>
  <joint name="m3" type="prismatic">
    <parent link="l2"/><child link="slider"/>
    <origin xyz="0.03 0 -0.02" rpy="0.1 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-10" upper="10" effort="1" velocity="1"/>
    <mimic joint="j3" multiplier="1.5" offset="0.01"/>
  </joint>
  <joint name="j4" type="revolute">
    <parent link="base"/><child link="side"/>
    <origin xyz="0 0.3 0" rpy="0 0 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/>
  </joint>
</robot>
