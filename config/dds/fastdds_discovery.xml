<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS participant profile used by `mwmr sim`, `mwmr record`/`replay` and the tests
  (FASTRTPS_DEFAULT_PROFILES_FILE, unless you set your own). It changes discovery timing only:
  transports, QoS and the localhost-only range (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST) stay
  as rmw_fastrtps sets them.

  Why: when five or six participants start at once, some initial announcements are missed and
  a pair of participants then meets only at the next periodic announcement, ~3.5 s later
  (measured here: 2-3 of 6 participants late in most runs). Announcing 30 times at 100 ms for
  the first 3 s found all 6 within 1.1 s in every run. Use it on a real base too if your
  nodes start together (export FASTRTPS_DEFAULT_PROFILES_FILE=<this file>).
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="mwmr_fast_discovery" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <initialAnnouncements>
              <count>30</count>
              <period><sec>0</sec><nanosec>100000000</nanosec></period>
            </initialAnnouncements>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
