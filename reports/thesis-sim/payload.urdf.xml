<!-- payload identified by loadid; link frame: reference sensor arm1 (origin and axes) -->
<!-- origin: centre of mass; inertia about the centre of mass, link axes (kg m^2) -->
<inertial>
  <origin xyz="-0.499892591 -0.000165541089 -0.0001234988" rpy="0 0 0"/>
  <mass value="2.99952809"/>
  <inertia ixx="9.99844378" ixy="0.00203061853" ixz="-0.00119799301" iyy="10.0000805" iyz="-0.000952092482" izz="10.001693"/>
</inertial>
