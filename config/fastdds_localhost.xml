<?xml version="1.0" encoding="UTF-8"?>
<!-- obb_fabric's default DDS network surface (docs/architecture.md, "Network surface"):
     Fast DDS over shared memory and over UDP on the loopback interface only. Every socket is
     bound to 127.0.0.1, so no other host can discover, see or reach the graph, while any
     process on this machine (ros2 CLI, rviz, a recorder) discovers it as usual.
     The nodes load this file unless FASTRTPS_DEFAULT_PROFILES_FILE names another, or
     ROS_AUTOMATIC_DISCOVERY_RANGE, ROS_STATIC_PEERS or FASTDDS_BUILTIN_TRANSPORTS ask for
     other hosts (obb_fabric/network.py).
     Sizes: the shared-memory segment holds two full-resolution clouds (14 MB each) in
     flight; the 4 MB socket buffers (the kernel's rmem_max here) keep best-effort clouds
     whole: with Fast DDS's defaults about half of the 0.67 MB clouds were lost on a loaded
     machine (docs/results.md, recorder). -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>obb_shm</transport_id>
        <type>SHM</type>
        <segment_size>33554432</segment_size>
        <port_queue_capacity>2048</port_queue_capacity>
      </transport_descriptor>
      <transport_descriptor>
        <transport_id>obb_udp_loopback</transport_id>
        <type>UDPv4</type>
        <sendBufferSize>4194304</sendBufferSize>
        <receiveBufferSize>4194304</receiveBufferSize>
        <interfaceWhiteList>
          <address>127.0.0.1</address>
        </interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="obb_fabric_localhost" is_default_profile="true">
      <rtps>
        <useBuiltinTransports>false</useBuiltinTransports>
        <userTransports>
          <transport_id>obb_shm</transport_id>
          <transport_id>obb_udp_loopback</transport_id>
        </userTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
