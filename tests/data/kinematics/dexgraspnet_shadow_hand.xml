<!--
  Kinematics-only fixture of DexGraspNet's Shadow hand synthesis model.

  Every body offset, body rotation, joint axis and joint range below is copied from
    https://github.com/PKU-EPIC/DexGraspNet/blob/main/grasp_generation/mjcf/shadow_hand_wrist_free.xml
    (read at commit 91a49a4446ad0ce90ba4ce3c5b00fc3683b15ec5)
  the model whose robot0:palm pose DexGraspNet's files store (it is the root body there, at the
  world origin). The tip sites are that file's S_xxtip sites (0 0 0.026; thumb 0 0 0.0275).
  Not upstream: the masses (any positive value: only kinematics is used) and the geoms (none).
-->
<mujoco model="dexgraspnet_shadow_hand_kinematics">
  <compiler angle="radian" autolimits="true"/>
  <default>
    <joint type="hinge"/>
  </default>
  <worldbody>
    <body name="robot0:palm">
      <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
      <body name="robot0:ffknuckle" pos="0.033 0 0.095">
        <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
        <joint name="robot0:FFJ3" axis="0 1 0" range="-0.349 0.349"/>
        <body name="robot0:ffproximal">
          <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
          <joint name="robot0:FFJ2" axis="1 0 0" range="0 1.571"/>
          <body name="robot0:ffmiddle" pos="0 0 0.045">
            <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
            <joint name="robot0:FFJ1" axis="1 0 0" range="0 1.571"/>
            <body name="robot0:ffdistal" pos="0 0 0.025">
              <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
              <joint name="robot0:FFJ0" axis="1 0 0" range="0 1.571"/>
              <site name="fftip" pos="0 0 0.026"/>
            </body>
          </body>
        </body>
      </body>
      <body name="robot0:mfknuckle" pos="0.011 0 0.099">
        <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
        <joint name="robot0:MFJ3" axis="0 1 0" range="-0.349 0.349"/>
        <body name="robot0:mfproximal">
          <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
          <joint name="robot0:MFJ2" axis="1 0 0" range="0 1.571"/>
          <body name="robot0:mfmiddle" pos="0 0 0.045">
            <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
            <joint name="robot0:MFJ1" axis="1 0 0" range="0 1.571"/>
            <body name="robot0:mfdistal" pos="0 0 0.025">
              <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
              <joint name="robot0:MFJ0" axis="1 0 0" range="0 1.571"/>
              <site name="mftip" pos="0 0 0.026"/>
            </body>
          </body>
        </body>
      </body>
      <body name="robot0:rfknuckle" pos="-0.011 0 0.095">
        <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
        <joint name="robot0:RFJ3" axis="0 1 0" range="-0.349 0.349"/>
        <body name="robot0:rfproximal">
          <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
          <joint name="robot0:RFJ2" axis="1 0 0" range="0 1.571"/>
          <body name="robot0:rfmiddle" pos="0 0 0.045">
            <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
            <joint name="robot0:RFJ1" axis="1 0 0" range="0 1.571"/>
            <body name="robot0:rfdistal" pos="0 0 0.025">
              <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
              <joint name="robot0:RFJ0" axis="1 0 0" range="0 1.571"/>
              <site name="rftip" pos="0 0 0.026"/>
            </body>
          </body>
        </body>
      </body>
      <body name="robot0:lfmetacarpal" pos="-0.017 0 0.044">
        <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
        <joint name="robot0:LFJ4" axis="0.570977 0 0.820966" range="0 0.785"/>
        <body name="robot0:lfknuckle" pos="-0.017 0 0.044">
          <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
          <joint name="robot0:LFJ3" axis="0 1 0" range="-0.349 0.349"/>
          <body name="robot0:lfproximal">
            <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
            <joint name="robot0:LFJ2" axis="1 0 0" range="0 1.571"/>
            <body name="robot0:lfmiddle" pos="0 0 0.045">
              <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
              <joint name="robot0:LFJ1" axis="1 0 0" range="0 1.571"/>
              <body name="robot0:lfdistal" pos="0 0 0.025">
                <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
                <joint name="robot0:LFJ0" axis="1 0 0" range="0 1.571"/>
                <site name="lftip" pos="0 0 0.026"/>
              </body>
            </body>
          </body>
        </body>
      </body>
      <body name="robot0:thbase" pos="0.034 -0.009 0.029" quat="0.923956 0 0.382499 0">
        <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
        <joint name="robot0:THJ4" axis="0 0 -1" range="-1.047 1.047"/>
        <body name="robot0:thproximal">
          <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
          <joint name="robot0:THJ3" axis="1 0 0" range="0 1.222"/>
          <body name="robot0:thhub" pos="0 0 0.038">
            <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
            <joint name="robot0:THJ2" axis="1 0 0" range="-0.209 0.209"/>
            <body name="robot0:thmiddle">
              <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
              <joint name="robot0:THJ1" axis="0 1 0" range="-0.524 0.524"/>
              <body name="robot0:thdistal" pos="0 0 0.032">
                <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
                <joint name="robot0:THJ0" axis="0 1 0" range="-1.571 0"/>
                <site name="thtip" pos="0 0 0.0275"/>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
