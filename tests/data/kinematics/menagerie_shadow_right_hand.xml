<!--
  Kinematics-only fixture of the Shadow right hand that DexGraspBench / BODex grasps are made
  for: the MuJoCo Menagerie model without forearm and wrist, as DexGraspBench ships it.

  Every body offset, body rotation, joint axis and joint range below is copied from
    https://github.com/JYChen18/DexGraspBench/blob/main/assets/hand/shadow/right_hand.xml
    (read at commit e051dd677baf46db4e38f21411aedc0816a451c5)
  whose bodies and joints equal those of
    https://github.com/google-deepmind/mujoco_menagerie/blob/main/shadow_hand/right_hand.xml
    (read at commit 0498058ea4d85f1f7630496c61479b0ff1fabbfe; there rh_palm hangs from
    rh_wrist / rh_forearm, which DexGraspBench removes, leaving rh_palm at 0 0 0.034 in the
    file's world frame).
  Joint axes come from the default classes of those files (knuckle 0 -1 0, metacarpal
  0.573576 0 0.819152, thbase 0 0 -1, thmiddle 0 -1 0, all others 1 0 0) unless a joint
  overrides them (RFJ4 and LFJ4: 0 1 0), written out here per joint.
  Not upstream: the masses (any positive value: only kinematics is used), the geoms (none) and
  the tip sites, test points on each distal body's z axis at the distances of the
  gymnasium-robotics fingertip sites (0.026 m, thumb 0.0275 m).
-->
<mujoco model="menagerie_shadow_right_hand_kinematics">
  <compiler angle="radian" autolimits="true"/>
  <default>
    <joint type="hinge"/>
  </default>
  <worldbody>
    <body name="rh_palm" pos="0 0 0.034">
      <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
      <body name="rh_ffknuckle" pos="0.033 0 0.095">
        <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
        <joint name="rh_FFJ4" axis="0 -1 0" range="-0.349066 0.349066"/>
        <body name="rh_ffproximal">
          <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
          <joint name="rh_FFJ3" axis="1 0 0" range="-0.261799 1.5708"/>
          <body name="rh_ffmiddle" pos="0 0 0.045">
            <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
            <joint name="rh_FFJ2" axis="1 0 0" range="0 1.5708"/>
            <body name="rh_ffdistal" pos="0 0 0.025">
              <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
              <joint name="rh_FFJ1" axis="1 0 0" range="0 1.5708"/>
              <site name="fftip" pos="0 0 0.026"/>
            </body>
          </body>
        </body>
      </body>
      <body name="rh_mfknuckle" pos="0.011 0 0.099">
        <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
        <joint name="rh_MFJ4" axis="0 -1 0" range="-0.349066 0.349066"/>
        <body name="rh_mfproximal">
          <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
          <joint name="rh_MFJ3" axis="1 0 0" range="-0.261799 1.5708"/>
          <body name="rh_mfmiddle" pos="0 0 0.045">
            <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
            <joint name="rh_MFJ2" axis="1 0 0" range="0 1.5708"/>
            <body name="rh_mfdistal" pos="0 0 0.025">
              <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
              <joint name="rh_MFJ1" axis="1 0 0" range="0 1.5708"/>
              <site name="mftip" pos="0 0 0.026"/>
            </body>
          </body>
        </body>
      </body>
      <body name="rh_rfknuckle" pos="-0.011 0 0.095">
        <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
        <joint name="rh_RFJ4" axis="0 1 0" range="-0.349066 0.349066"/>
        <body name="rh_rfproximal">
          <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
          <joint name="rh_RFJ3" axis="1 0 0" range="-0.261799 1.5708"/>
          <body name="rh_rfmiddle" pos="0 0 0.045">
            <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
            <joint name="rh_RFJ2" axis="1 0 0" range="0 1.5708"/>
            <body name="rh_rfdistal" pos="0 0 0.025">
              <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
              <joint name="rh_RFJ1" axis="1 0 0" range="0 1.5708"/>
              <site name="rftip" pos="0 0 0.026"/>
            </body>
          </body>
        </body>
      </body>
      <body name="rh_lfmetacarpal" pos="-0.033 0 0.02071">
        <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
        <joint name="rh_LFJ5" axis="0.573576 0 0.819152" range="0 0.785398"/>
        <body name="rh_lfknuckle" pos="0 0 0.06579">
          <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
          <joint name="rh_LFJ4" axis="0 1 0" range="-0.349066 0.349066"/>
          <body name="rh_lfproximal">
            <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
            <joint name="rh_LFJ3" axis="1 0 0" range="-0.261799 1.5708"/>
            <body name="rh_lfmiddle" pos="0 0 0.045">
              <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
              <joint name="rh_LFJ2" axis="1 0 0" range="0 1.5708"/>
              <body name="rh_lfdistal" pos="0 0 0.025">
                <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
                <joint name="rh_LFJ1" axis="1 0 0" range="0 1.5708"/>
                <site name="lftip" pos="0 0 0.026"/>
              </body>
            </body>
          </body>
        </body>
      </body>
      <body name="rh_thbase" pos="0.034 -0.00858 0.029" quat="0.92388 0 0.382683 0">
        <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
        <joint name="rh_THJ5" axis="0 0 -1" range="-1.0472 1.0472"/>
        <body name="rh_thproximal">
          <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
          <joint name="rh_THJ4" axis="1 0 0" range="0 1.22173"/>
          <body name="rh_thhub" pos="0 0 0.038">
            <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
            <joint name="rh_THJ3" axis="1 0 0" range="-0.20944 0.20944"/>
            <body name="rh_thmiddle">
              <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
              <joint name="rh_THJ2" axis="0 -1 0" range="-0.698132 0.698132"/>
              <body name="rh_thdistal" pos="0 0 0.032" quat="1 0 0 -1">
                <inertial pos="0 0 0" mass="0.01" diaginertia="1e-6 1e-6 1e-6"/>
                <joint name="rh_THJ1" axis="1 0 0" range="-0.261799 1.5708"/>
                <site name="thtip" pos="0 0 0.0275"/>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
</mujoco>
