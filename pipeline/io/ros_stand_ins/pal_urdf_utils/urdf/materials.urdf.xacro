<?xml version="1.0"?>
<robot xmlns:xacro="http://ros.org/wiki/xacro">
  <material name="White"><color rgba="1 1 1 1"/></material>
  <material name="Black"><color rgba="0.1 0.1 0.1 1"/></material>
  <material name="Grey"><color rgba="0.6 0.6 0.6 1"/></material>
</robot>
