<?xml version="1.0"?>
<!-- Makes package://hrc_planner/... resolve to this folder (see hrc_planner.sim.models). -->
<package format="2">
  <name>hrc_planner</name>
  <version>0.2.0</version>
  <description>
    Model files of the hrc_planner workcell: the Franka Panda arm with a pad-tipped parallel
    gripper, the grow shelf with cultivation bags, shiitake mushrooms and the crates.
  </description>
  <maintainer email="hrc_planner@example.org">hrc_planner</maintainer>
  <license>BSD-3-Clause</license>
</package>
