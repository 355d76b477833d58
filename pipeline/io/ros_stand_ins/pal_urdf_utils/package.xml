<?xml version="1.0"?>
<package format="3">
  <name>pal_urdf_utils</name>
  <version>0.0.0</version>
  <description>homegrasp stand-in: the deg_to_rad property and the material names only.</description>
  <maintainer email="none@example.invalid">homegrasp</maintainer>
  <license>Apache-2.0</license>
</package>
