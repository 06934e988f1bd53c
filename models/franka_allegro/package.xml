<?xml version="1.0"?>
<package format="2">
  <name>franka_allegro</name>
  <version>0.1.0</version>
  <description>Panda arm, Allegro right hand, mount and table models written for dexgrasp_system.</description>
  <maintainer email="dexgrasp@localhost">dexgrasp_system</maintainer>
  <license>BSD-3-Clause</license>
</package>
