<?xml version="1.0" encoding="UTF-8" ?>
<!--
  The graph's Fast DDS participant profile, loaded by every node through
  FASTRTPS_DEFAULT_PROFILES_FILE (launch_scripts/env.sh sets it unless you set your own).

  The same two transports Fast DDS uses by default (shared memory between processes on one
  host, UDPv4 to others and for discovery), with one change: a 32 MiB shared-memory segment
  per participant instead of 512 KiB. A 640x480 rgb8 image is 0.9 MB: with the default segment
  not even one image's fragments fit at once, a writer recycles buffers a slow reader has not
  read, and the reliable resend finds the sample gone from its keep-last history. Measured with
  benchmarks/recorder_throughput.py (3 VGA cameras at 30 Hz, 60 s): with the default segment a
  bare subscriber lost 13-22 and the recorder 20-29 of 5400 images per run; with this one, 0.
  It also ends the stall a stopped reader (Ctrl-Z on a viewer) caused: its pinned buffers
  held up a lockstep loop answered by images for 2.6-30 s per 15 steps, now 32-35 ms
  (benchmarks/stopped_reader.py).
  A graph split over hosts needs nothing else: across hosts the traffic goes by UDPv4 anyway.

  Discovery: a participant announces itself 5 times, 100 ms apart, then every 3 s (Fast DDS's
  defaults). When a graph's processes start together, some of them miss each other's first
  announcements and find each other only at the next one, 3 s later: of 5 nodes started at
  once, 2 were seen by a running node at 3.2 s, the others at 0.6-0.95 s. So every participant
  here announces itself 20 times (2 s) at start, then every second: all 5 at 0.4-1.0 s. The
  experiment's graphs waited 3.6-5.0 s per phase to connect before. benchmarks/discovery.py
  measures it against Fast DDS's defaults.

  Acknowledgements: a reliable reader acknowledges what it received when the writer's
  heartbeat asks, and Fast DDS's writers send one every 3 s. So a node that waits at exit
  until its last message is acknowledged (the teleop's zero label, wait_for_all_acked for
  0.5 s) mostly waited the whole 0.5 s for nothing: against a live reader, 5 of 8 waits ran
  out a 2 s limit, the others took 0.26-0.35 s. Writers here send a heartbeat every 100 ms: all 8
  acknowledged in 0.11 s. A lost sample or fragment (which a reader can only NACK after a
  heartbeat) is also resent sooner.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>dart_shm</transport_id>
        <type>SHM</type>
        <segment_size>33554432</segment_size>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>dart_udpv4</transport_id>
        <type>UDPv4</type>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="dart_participant" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>dart_shm</transport_id>
          <transport_id>dart_udpv4</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
        <builtin>
          <discovery_config>
            <initialAnnouncements>
              <count>20</count>
              <period><sec>0</sec><nanosec>100000000</nanosec></period>
            </initialAnnouncements>
            <leaseAnnouncement><sec>1</sec></leaseAnnouncement>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
    <data_writer profile_name="dart_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod><sec>0</sec><nanosec>100000000</nanosec></heartbeatPeriod>
      </times>
    </data_writer>
  </profiles>
</dds>
