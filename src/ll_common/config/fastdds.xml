<?xml version="1.0" encoding="UTF-8"?>
<!--
  The graph's Fast DDS participant profile (the default one of every process that sources this
  workspace: ll_common's environment hook sets FASTRTPS_DEFAULT_PROFILES_FILE to this file unless it
  is set already). Fast DDS's own transports, shared memory then UDPv4, with one change: the shared
  memory port's health check waits 60 s instead of 1 s.

  Why: a reader whose process is stopped while it waits on its port (a recorder stalled on its disk,
  SIGSTOP) has its port declared dead by the writers' watchdogs after 1 s; each side then
  regenerates the port, and a writer process can go on pushing into a port nobody reads. The
  scripts/faults row "recorder SIGSTOP 5 s" lost every later message of the fusion's and the
  controller's topics that way in CI (2026-12-22). A stall shorter than this timeout regenerates
  nothing, and reliable DDS repairs what the full port dropped. docs/decisions.md, "DDS transport".
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>ll_shm</transport_id>
        <type>SHM</type>
        <healthy_check_timeout_ms>60000</healthy_check_timeout_ms>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>ll_udpv4</transport_id>
        <type>UDPv4</type>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="ll_participant" is_default_profile="true">
      <rtps>
        <userTransports>
          <transport_id>ll_shm</transport_id>
          <transport_id>ll_udpv4</transport_id>
        </userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
