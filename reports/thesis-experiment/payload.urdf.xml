<!-- payload identified by loadid; link frame: reference sensor arm1 (origin and axes) -->
<!-- origin: centre of mass; inertia about the centre of mass, link axes (kg m^2) -->
<!-- physically consistent estimate with the prior box:0.12,0.84,0.1; entries set by the prior: ixz, iyy; by the prior and the data: origin x, ixx, ixy, iyz, izz; all other entries by the data -->
<inertial>
  <origin xyz="0.00100127794 -0.23286661 -0.0198571917" rpy="0 0 0"/>
  <mass value="3.35365342"/>
  <inertia ixx="0.255144483" ixy="-0.0123222124" ixz="-0.000417718261" iyy="0.00755957753" iyz="-0.00640465677" izz="0.256915179"/>
</inertial>
