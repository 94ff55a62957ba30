<?xml version="1.0"?>
<!--
  auv_search: the MAVLink dialect of the auv-perception-search project.

  Sonar scans, sonar contacts, camera confirmation requests and verdicts, the
  lockstep handshake of the software vehicle and the companion's search decisions.
  Every field is documented in docs/dialect.md. Message ids 44000-44005 are unused by ardupilotmega.xml and
  every dialect shipped with pymavlink (tests/test_dialect.py checks this).

  Regenerate the committed module with:  python -m companion.dialect.generate
-->
<mavlink>
  <include>ardupilotmega.xml</include>
  <enums>
    <enum name="AUV_CONTACT_KIND">
      <description>Kind of a sonar contact.</description>
      <entry value="0" name="AUV_CONTACT_KIND_TARGET">
        <description>Target candidate: a return that may be a target (or a false contact).</description>
      </entry>
      <entry value="1" name="AUV_CONTACT_KIND_OBSTACLE">
        <description>Obstacle: an object to avoid, approximated by a sphere of the given radius.</description>
      </entry>
    </enum>
    <enum name="AUV_CAMERA_RESULT">
      <description>Result of a close-range camera confirmation.</description>
      <entry value="0" name="AUV_CAMERA_RESULT_NOTHING">
        <description>The camera looked at the requested position and saw no target there.</description>
      </entry>
      <entry value="1" name="AUV_CAMERA_RESULT_CONFIRMED">
        <description>The camera confirmed a target at the reported position.</description>
      </entry>
      <entry value="2" name="AUV_CAMERA_RESULT_OUT_OF_RANGE">
        <description>No verdict: the requested position is farther from the vehicle than the confirmation range.</description>
      </entry>
    </enum>
  </enums>
  <messages>
    <message id="44000" name="AUV_SONAR_SCAN">
      <description>Summary of one sonar scan, sent before its contacts. The scan looked at every point within range of the sensor position; a receiver knows which volume was searched, and by comparing contact_count with the AUV_SONAR_CONTACT messages received, whether contacts were lost.</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Vehicle time of the scan (time since boot; follows the simulated clock).</field>
      <field type="uint32_t" name="scan_id">Scan sequence number, incremented by one per scan, starting at 0.</field>
      <field type="float" name="x" units="m">Sensor position north, MAV_FRAME_LOCAL_NED.</field>
      <field type="float" name="y" units="m">Sensor position east, MAV_FRAME_LOCAL_NED.</field>
      <field type="float" name="z" units="m">Sensor position down, MAV_FRAME_LOCAL_NED.</field>
      <field type="float" name="range" units="m">Detection radius of this scan: the sphere looked at.</field>
      <field type="float" name="pd">Probability that a target within range is reported in one scan (detection probability).</field>
      <field type="float" name="pf">Probability that a cell in view without a target produces a false target contact in one scan.</field>
      <field type="uint16_t" name="contact_count">Number of contacts that follow for this scan (targets and obstacles), in AUV_SONAR_CONTACT or AUV_SONAR_CONTACTS messages.</field>
    </message>
    <message id="44001" name="AUV_SONAR_CONTACT">
      <description>One contact of a sonar scan: a target candidate or an obstacle.</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Vehicle time of the scan this contact belongs to.</field>
      <field type="uint32_t" name="scan_id">scan_id of the AUV_SONAR_SCAN this contact belongs to.</field>
      <field type="uint16_t" name="index">Index of this contact in its scan, 0 to contact_count - 1.</field>
      <field type="uint8_t" name="kind" enum="AUV_CONTACT_KIND">Kind of contact.</field>
      <field type="float" name="x" units="m">Contact position north, MAV_FRAME_LOCAL_NED.</field>
      <field type="float" name="y" units="m">Contact position east, MAV_FRAME_LOCAL_NED.</field>
      <field type="float" name="z" units="m">Contact position down, MAV_FRAME_LOCAL_NED.</field>
      <field type="float" name="sigma" units="m">1-sigma position uncertainty, per axis.</field>
      <field type="float" name="radius" units="m">Estimated obstacle radius; 0 for a target candidate.</field>
    </message>
    <message id="44002" name="AUV_CAMERA_REQUEST">
      <description>Ask the camera for a close-range verdict on the given position. Answered by one AUV_CAMERA_VERDICT with the same request_id.</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Sender's copy of the vehicle time when the request was made.</field>
      <field type="uint8_t" name="target_system">System ID of the camera.</field>
      <field type="uint8_t" name="target_component">Component ID of the camera.</field>
      <field type="uint16_t" name="request_id">Chosen by the sender, echoed in the verdict.</field>
      <field type="float" name="x" units="m">Position to look at, north, MAV_FRAME_LOCAL_NED.</field>
      <field type="float" name="y" units="m">Position to look at, east, MAV_FRAME_LOCAL_NED.</field>
      <field type="float" name="z" units="m">Position to look at, down, MAV_FRAME_LOCAL_NED.</field>
    </message>
    <message id="44003" name="AUV_CAMERA_VERDICT">
      <description>The camera's close-range verdict on a requested position.</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Vehicle time of the verdict.</field>
      <field type="uint16_t" name="request_id">request_id of the AUV_CAMERA_REQUEST answered.</field>
      <field type="uint8_t" name="result" enum="AUV_CAMERA_RESULT">Verdict.</field>
      <field type="float" name="x" units="m">Position judged, north, MAV_FRAME_LOCAL_NED (the confirmed target's position when CONFIRMED).</field>
      <field type="float" name="y" units="m">Position judged, east, MAV_FRAME_LOCAL_NED.</field>
      <field type="float" name="z" units="m">Position judged, down, MAV_FRAME_LOCAL_NED.</field>
      <field type="float" name="distance" units="m">Distance from the camera to the requested position when judged.</field>
    </message>
    <message id="44004" name="AUV_STEP_DONE">
      <description>Lockstep handshake: the sender has processed everything the vehicle sent up to time_boot_ms and lets the simulated clock advance to the next step.</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Vehicle time of the step the sender has finished.</field>
      <field type="uint8_t" name="target_system">System ID of the vehicle.</field>
      <field type="uint8_t" name="target_component">Component ID of the vehicle (1).</field>
    </message>
    <message id="44005" name="AUV_DECISION">
      <description>One decision of the search gain function: the neighbouring cell chosen as the next goal, the phase of the weights, the chosen cell's total gain and each term's signed, weighted contribution to it. Sent by the companion once per decision, for logs and review.</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Vehicle time of the step the decision was taken at.</field>
      <field type="uint32_t" name="step">Search step the decision was taken at, from 0.</field>
      <field type="uint16_t" name="cell_i">Chosen cell, north index.</field>
      <field type="uint16_t" name="cell_j">Chosen cell, east index.</field>
      <field type="uint16_t" name="cell_k">Chosen cell, down index.</field>
      <field type="uint8_t" name="phase">Phase (row) of the gain weights: 0 early, 1 mid, 2 late.</field>
      <field type="float" name="gain">Total gain of the chosen cell.</field>
      <field type="uint8_t" name="term_count">Number of entries of contributions in use (the terms of the gain function).</field>
      <field type="float[8]" name="contributions">Signed, weighted contribution of each term to gain, in the companion's term order (uncertainty, exploration, steering, attraction, revisit); entries from term_count on are 0.</field>
    </message>
    <message id="44006" name="AUV_SONAR_CONTACTS">
      <description>Up to 10 consecutive contacts of one sonar scan in one message: its contacts first_index to first_index + count - 1, each as an AUV_SONAR_CONTACT would carry it. A sensor may send a scan's contacts in these, in AUV_SONAR_CONTACT messages, or both (a contact received twice is used once); a scan of hundreds of contacts then takes a tenth of the frames.</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Vehicle time of the scan these contacts belong to.</field>
      <field type="uint32_t" name="scan_id">scan_id of the AUV_SONAR_SCAN they belong to.</field>
      <field type="uint16_t" name="first_index">Index in its scan of the first contact here; the others follow in order.</field>
      <field type="uint8_t" name="count">Number of contacts here, 1 to 10; the array entries from count on are not used (sent as 0).</field>
      <field type="uint8_t[10]" name="kind" enum="AUV_CONTACT_KIND">Kind of each contact.</field>
      <field type="float[10]" name="x" units="m">Each contact's position north, MAV_FRAME_LOCAL_NED.</field>
      <field type="float[10]" name="y" units="m">Each contact's position east, MAV_FRAME_LOCAL_NED.</field>
      <field type="float[10]" name="z" units="m">Each contact's position down, MAV_FRAME_LOCAL_NED.</field>
      <field type="float[10]" name="sigma" units="m">Each contact's 1-sigma position uncertainty, per axis.</field>
      <field type="float[10]" name="radius" units="m">Each contact's estimated obstacle radius; 0 for a target candidate.</field>
    </message>
  </messages>
</mavlink>
