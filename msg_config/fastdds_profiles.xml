<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS profile of every maglev_ros process (maglev run sets FASTRTPS_DEFAULT_PROFILES_FILE to
  this file unless you set it yourself; the launch file does the same).

  Reliable writers: heartbeat every 50 ms instead of Fast DDS's 3 s. Each heartbeat makes every
  reader acknowledge, and the writer then walks what was acknowledged while holding the writer's
  lock, which the loop's next publish needs. At 1 kHz with observers (monitor, recorder) 3 s of
  samples per reader were walked at once: the realtime loop's tick stalled 25-65 ms exactly every
  3 s (2-3 % of the deadlines missed in a 15 s run). At 50 ms the same work comes in pieces of
  50 samples: 56 misses in 15 s, the longest stall 7.5 ms (docs/testbed.md, "Real time").

  NACK suppression 10 ms instead of 0: a reliable writer restarts this timer for every sample it
  sends to a reader in another process, and at 0 the timer fires at once, so Fast DDS's event
  thread was woken for every sample and every such reader (in a perf profile of the composed loop
  with monitor and recorder, that thread used 14 % of the process's CPU). At 10 ms it runs at
  most every 10 ms per reader. What it delays: a NACK for a sample sent less than 10 ms ago is
  ignored, so a lost sample (over SHM: none in normal operation) is repaired after the next
  heartbeat instead of at once.
  Nothing else is changed; transports stay as FASTDDS_BUILTIN_TRANSPORTS says (SHM by default).
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="maglev_default_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod>
        <sec>0</sec>
        <nanosec>50000000</nanosec>
      </heartbeatPeriod>
      <nackSupressionDuration>
        <sec>0</sec>
        <nanosec>10000000</nanosec>
      </nackSupressionDuration>
    </times>
  </data_writer>
</profiles>
