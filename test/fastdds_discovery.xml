<?xml version="1.0" encoding="UTF-8" ?>
<!--
  The Fast DDS profile of the test suite's processes (test/conftest.py): each participant
  announces itself 20 times at 100 ms when it starts instead of Fast DDS's default 5. With
  the default, a starting node was often found by the test's client only at the next
  periodic announcement, about 3 s later (9 of 12 starts measured on a 2-core VM; with this
  profile 8 of 8 were found at once). Nothing else changes: QoS, the discovery range
  (ROS_AUTOMATIC_DISCOVERY_RANGE) and the domain are the test's.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="cob_mpc_base_tests" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <initialAnnouncements>
            <count>20</count>
            <period><sec>0</sec><nanosec>100000000</nanosec></period>
          </initialAnnouncements>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
</profiles>
