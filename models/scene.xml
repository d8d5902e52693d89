<!-- The world around the car: the road plane and lights. In mjcoop the tyre forces come
     from the tyre-force callback and contacts are off; the plane collides only for the
     plain MuJoCo viewer. -->
<mujoco model="mjcoop_scene">
  <include file="vehicle.xml"/>
  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3"/>
    <global azimuth="120" elevation="-20"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" width="512" height="512"
             rgb1="0.35 0.35 0.35" rgb2="0.3 0.3 0.3"/>
    <material name="road" texture="grid" texrepeat="1 1" texuniform="true"/>
  </asset>
  <worldbody>
    <light pos="0 0 30" dir="0 0 -1" directional="true"/>
    <geom name="road" type="plane" size="0 0 0.1" material="road" contype="1"
          conaffinity="1"/>
  </worldbody>
</mujoco>
