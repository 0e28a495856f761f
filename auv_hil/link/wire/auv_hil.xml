<?xml version="1.0"?>
<!-- auv-hil MAVLink dialect: the common set plus the controller's 6-DOF wrench command.
     Generate the Python module with `make dialect` (pymavlink mavgen, wire protocol 2.0). -->
<mavlink>
  <include>common.xml</include>
  <dialect>50</dialect>
  <enums>
    <enum name="AUV_WRENCH_FLAGS" bitmask="true">
      <description>Status bits of an AUV_WRENCH command.</description>
      <entry value="1" name="AUV_WRENCH_FLAGS_FALLBACK">
        <description>The controller's QP failed; the wrench is the documented fallback (hold).</description>
      </entry>
      <entry value="2" name="AUV_WRENCH_FLAGS_SATURATED">
        <description>At least one axis sits on its configured wrench limit.</description>
      </entry>
      <entry value="4" name="AUV_WRENCH_FLAGS_FAILSAFE">
        <description>The sender is in failsafe (e.g. stale state); the wrench is the failsafe wrench.</description>
      </entry>
    </enum>
  </enums>
  <messages>
    <message id="50000" name="AUV_WRENCH">
      <description>Body-frame (FRD) 6-DOF force/torque command [X Y Z K M N] in SI units, computed by the auv-hil controller from the vehicle state stamped time_usec.</description>
      <field type="uint64_t" name="time_usec" units="us">Timestamp (simulation or vehicle clock) of the state this wrench was computed from.</field>
      <field type="uint32_t" name="frame">Lockstep frame number (control period index) this wrench answers.</field>
      <field type="float" name="fx" units="N">Surge force X, body frame.</field>
      <field type="float" name="fy" units="N">Sway force Y, body frame.</field>
      <field type="float" name="fz" units="N">Heave force Z, body frame (positive down).</field>
      <field type="float" name="mx" units="N.m">Roll moment K, body frame.</field>
      <field type="float" name="my" units="N.m">Pitch moment M, body frame.</field>
      <field type="float" name="mz" units="N.m">Yaw moment N, body frame.</field>
      <field type="uint16_t" name="flags" enum="AUV_WRENCH_FLAGS" display="bitmask">Status bits.</field>
      <field type="uint8_t" name="target_system">System ID of the vehicle.</field>
      <field type="uint8_t" name="target_component">Component ID of the vehicle.</field>
    </message>
  </messages>
</mavlink>
