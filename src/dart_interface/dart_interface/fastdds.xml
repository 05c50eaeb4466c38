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
      </rtps>
    </participant>
  </profiles>
</dds>
