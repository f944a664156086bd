<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS (2.x, ROS 2 Jazzy) participant defaults for baxter_ctc's nodes. `baxter-ctc launch` and
  the tests point FASTRTPS_DEFAULT_PROFILES_FILE here unless it is set already; for `ros2 run` or
  `ros2 launch`, export it yourself.

  Why: on the project's machines a new participant's first discovery announcements are missed in
  about a third of starts, and it was then found only at the next periodic announcement, 3 s by
  default: a bare rclpy publisher took 1.2-2.7 s to appear in 3 of 6 starts. The controller
  must notice a second controller or sim within 1 s, so the participants here announce themselves
  every 0.25 s (measured: at most 0.16 s in 12 starts) and send their first announcements 10
  times, 50 ms apart. On loopback that is a few hundred bytes a second per participant.
-->
<dds>
  <profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
    <participant profile_name="baxter_ctc_participant" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <initialAnnouncements>
              <count>10</count>
              <period><sec>0</sec><nanosec>50000000</nanosec></period>
            </initialAnnouncements>
            <leaseAnnouncement><sec>0</sec><nanosec>250000000</nanosec></leaseAnnouncement>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
  </profiles>
</dds>
