<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS participant profile of the graph engine (FASTRTPS_DEFAULT_PROFILES_FILE). Nodes started at
     the same moment on localhost often miss each other's initial announcements and then find each
     other only at the next periodic one (3 s by default): measured 2.6 s extra start-up in about half
     of the starts. Announcing every 250 ms (10 initial announcements 100 ms apart) bounds that delay.
     Transports and peers are untouched: ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST still applies. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="vs_graph_participant" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <leaseDuration><sec>10</sec></leaseDuration>
          <leaseAnnouncement><sec>0</sec><nanosec>250000000</nanosec></leaseAnnouncement>
          <initialAnnouncements>
            <count>10</count>
            <period><sec>0</sec><nanosec>100000000</nanosec></period>
          </initialAnnouncements>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
