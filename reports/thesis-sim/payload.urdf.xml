<!-- payload identified by loadid; link frame: reference sensor arm1 (origin and axes) -->
<!-- origin: centre of mass; inertia about the centre of mass, link axes (kg m^2) -->
<inertial>
  <origin xyz="-0.499902061 5.80080161e-05 3.94157011e-05" rpy="0 0 0"/>
  <mass value="2.99969302"/>
  <inertia ixx="9.99624098" ixy="0.00190861327" ixz="-0.00120554462" iyy="9.99776255" iyz="0.000473092672" izz="10.0000849"/>
</inertial>
