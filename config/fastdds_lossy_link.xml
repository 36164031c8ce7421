<?xml version="1.0" encoding="UTF-8"?>
<!-- Fast DDS default profiles for a lossy link between two hosts of the suite
     (FASTRTPS_DEFAULT_PROFILES_FILE=config/fastdds_lossy_link.xml on both hosts).
     A reliable writer repairs a lost sample when the reader answers its heartbeat; the
     default heartbeat period is 3 s, so every loss stalls a motion round trip by up to
     3 s. 100 ms heartbeats and prompt NACKs bound that stall to about 0.1 s, for a few
     small extra messages per writer and period. bench/bench_two_hosts.py measures both. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="rps_lossy_link_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>100000000</nanosec></heartbeatPeriod>
      <nackResponseDelay><sec>0</sec><nanosec>5000000</nanosec></nackResponseDelay>
    </times>
  </data_writer>
  <data_reader profile_name="rps_lossy_link_reader" is_default_profile="true">
    <times>
      <heartbeatResponseDelay><sec>0</sec><nanosec>5000000</nanosec></heartbeatResponseDelay>
    </times>
  </data_reader>
</profiles>
