<?xml version="1.0"?>
<!-- On CephaloBot: the module driver instead of the sim, in real time (no use_sim_time), with the
     fusion, the controller (input_sync wrench: each lateral-line wrench answered at once with the
     newest odom; odom alone, on the fallback law, while the lateral line is stale) and the recorder. The vehicle's
     navigation publishes odom; thruster_port set: the thruster driver takes thrusters/command to the
     thruster bus (it starts disarmed: ros2 service call /thruster_driver/arm std_srvs/srv/SetBool
     "{data: true}"; docs/hardware.md). reference_start: the mission's start stamp (wall clock, s).
     composed:=true runs the driver, fusion and controller as one process (ll_bringup's vehicle:
     the same nodes, names, parameters and topics; the hand-over between them a direct call).
       ros2 launch ll_bringup vehicle.launch.xml port:=/dev/ttyUSB0 thruster_port:=/dev/ttyUSB1 record:=/data/run1 -->
<launch>
  <arg name="port" description="serial device of the module bus (or module_emulator's link)"/>
  <arg name="thruster_port" default="" description="serial device of the thruster bus (or thruster_emulator's link); empty: no thruster driver"/>
  <arg name="reference_start" default="0.0" description="wall-clock stamp [s] at which the reference starts (the mission's start)"/>
  <arg name="namespace" default="" description="namespace of the whole graph"/>
  <arg name="record" default="" description="bag directory to record every topic to; empty: no recording"/>
  <arg name="controller" default="rise_ll" description="control law: rise_ll, rise_baseline, pd_ll or pd"/>
  <arg name="config" default="$(find-pkg-share ll_bringup)/config/letter.yaml" description="run configuration"/>
  <arg name="composed" default="false" description="true: module driver, fusion and controller in one process (ll_bringup vehicle)"/>
  <arg name="rt_priority" default="0" description="SCHED_FIFO priority 1..99 of the real-time path's processes (driver, fusion, controller, thruster driver); 0: off (docs/benchmarks.md)"/>
  <arg name="cpus" default="" description="CPUs to pin the real-time path's processes to, e.g. 1; empty: any"/>
  <arg name="cpu_latency" default="" description="CPU wake-up latency [us] the real-time path's processes ask the kernel for (/dev/cpu_dma_latency), e.g. 0: idle CPUs poll; empty: off"/>

  <group>
    <push-ros-namespace namespace="$(var namespace)"/>
    <node pkg="ll_recording" exec="recorder" name="recorder" if="$(eval '&quot;$(var record)&quot; != &quot;&quot;')">
      <param name="output" value="$(var record)"/>
      <param name="custom_data" value="controller=$(var controller);port=$(var port)" value-sep=";"/>
    </node>
    <!-- composed: no name (it would rename all three nodes); each node's parameters by its name -->
    <node pkg="ll_bringup" exec="vehicle" if="$(var composed)"
          ros_args="-p module_driver:port:=$(var port) -p module_driver:stamp:=bus_offset -p module_driver:wake:=select -p fusion_node:attitude_wait:=0.0 -p controller_node:controller:=$(var controller) -p controller_node:input_sync:=wrench -p controller_node:wrench_timeout:=0.1 -p controller_node:reference_start:=$(var reference_start)">
      <param from="$(var config)"/>
      <env name="LL_EXECUTOR" value="events"/>
      <env name="LL_RT_PRIORITY" value="$(var rt_priority)"/>
      <env name="LL_CPUS" value="$(var cpus)"/>
      <env name="LL_CPU_LATENCY_US" value="$(var cpu_latency)"/>
    </node>
    <!-- LL_EXECUTOR=events: rclpy's EventsExecutor on the real-time path (docs/benchmarks.md) -->
    <node pkg="ll_sensors" exec="module_driver" name="module_driver" unless="$(var composed)">
      <param name="port" value="$(var port)"/>
      <param name="stamp" value="bus_offset"/>
      <param name="wake" value="select"/>
      <env name="LL_EXECUTOR" value="events"/>
      <env name="LL_RT_PRIORITY" value="$(var rt_priority)"/>
      <env name="LL_CPUS" value="$(var cpus)"/>
      <env name="LL_CPU_LATENCY_US" value="$(var cpu_latency)"/>
    </node>
    <node pkg="ll_fusion" exec="fusion_node" name="fusion_node" unless="$(var composed)">
      <param from="$(var config)"/>
      <!-- the newest attitude within attitude_tolerance, not the next one: waiting for it cost an IMU period per frame -->
      <param name="attitude_wait" value="0.0"/>
      <env name="LL_EXECUTOR" value="events"/>
      <env name="LL_RT_PRIORITY" value="$(var rt_priority)"/>
      <env name="LL_CPUS" value="$(var cpus)"/>
      <env name="LL_CPU_LATENCY_US" value="$(var cpu_latency)"/>
    </node>
    <node pkg="ll_control" exec="controller_node" name="controller_node" unless="$(var composed)">
      <param from="$(var config)"/>
      <env name="LL_EXECUTOR" value="events"/>
      <env name="LL_RT_PRIORITY" value="$(var rt_priority)"/>
      <env name="LL_CPUS" value="$(var cpus)"/>
      <env name="LL_CPU_LATENCY_US" value="$(var cpu_latency)"/>
      <param name="controller" value="$(var controller)"/>
      <param name="input_sync" value="wrench"/>
      <param name="wrench_timeout" value="0.1"/>
      <param name="reference_start" value="$(var reference_start)"/>
    </node>
    <node pkg="ll_thrusters" exec="thruster_driver" name="thruster_driver" if="$(eval '&quot;$(var thruster_port)&quot; != &quot;&quot;')">
      <param name="port" value="$(var thruster_port)"/>
      <env name="LL_EXECUTOR" value="events"/>
      <env name="LL_RT_PRIORITY" value="$(var rt_priority)"/>
      <env name="LL_CPUS" value="$(var cpus)"/>
      <env name="LL_CPU_LATENCY_US" value="$(var cpu_latency)"/>
    </node>
  </group>
</launch>
