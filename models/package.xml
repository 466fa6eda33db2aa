<?xml version="1.0"?>
<package format="2">
  <name>eyehand</name>
  <version>0.1.0</version>
  <description>
    Robot, tool and part models (SDFormat, primitive geometry only) for the
    eyehand Drake simulation library. Load as package://eyehand/&lt;file&gt;.sdf
    after parser.package_map().Add("eyehand", models_dir()).
  </description>
  <maintainer email="eyehand@example.com">eyehand maintainers</maintainer>
  <license>BSD-3-Clause</license>
  <buildtool_depend>ament_cmake</buildtool_depend>
  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
