<?xml version="1.0"?>
<!-- The letter's graph (Sec. IV) in lockstep: sim, fusion, controller and, when `record` names a
     bag directory, the recorder. Every node reads the run configuration (`config`, keyed by node
     name); the letter's runs differ only in `controller`.
       ros2 launch ll_bringup sim.launch.xml controller:=rise_baseline record:=run1/bag
     scripts/reproduce reads this file and starts the same nodes (README, "Launch files"). -->
<launch>
  <arg name="controller" default="rise_ll" description="control law: rise_ll, rise_baseline, pd_ll or pd"/>
  <arg name="namespace" default="" description="namespace of the whole graph, e.g. cephalobot (topics are relative)"/>
  <arg name="record" default="" description="bag directory to record every topic to; empty: no recording"/>
  <arg name="duration" default="60.0" description="simulated seconds; the graph stops when the sim is done"/>
  <arg name="flow" default="double_gyre" description="background flow: double_gyre, karman_street, uniform, none or gridded"/>
  <arg name="flow_file" default="" description="flow:=gridded: the flow's data file (CF NetCDF, Gazebo CSV or .npz; docs/flows.md)"/>
  <arg name="config" default="$(find-pkg-share ll_bringup)/config/letter.yaml" description="run configuration"/>
  <arg name="view" default="true" description="start live_view: the scene on scene/markers (recorded with the run) and, with serve, a Foxglove WebSocket server"/>
  <arg name="serve" default="true" description="view:=true: serve the graph and the scene to Foxglove or Lichtblick on ws://127.0.0.1:view_port"/>
  <arg name="view_port" default="8765" description="the Foxglove server's port; 0: a free one (said in live_view's log)"/>
  <arg name="composed" default="false" description="true: sim, fusion and controller in one process (ll_bringup sim_graph; the same nodes, names, parameters and topics, the hand-over between them a direct call)"/>

  <group>
    <push-ros-namespace namespace="$(var namespace)"/>
    <node pkg="ll_recording" exec="recorder" name="recorder" if="$(eval '&quot;$(var record)&quot; != &quot;&quot;')">
      <param name="output" value="$(var record)"/>
      <param name="custom_data" value="controller=$(var controller);duration=$(var duration);flow=$(var flow)" value-sep=";"/>
      <param name="use_sim_time" value="true"/>
    </node>
    <!-- composed: one process, no name (it would rename all three nodes); each node's parameters by
         its name; the sim's as below, with the viewer (its flow view and its scene waited for) or without -->
    <node pkg="ll_bringup" exec="sim_graph" on_exit="shutdown" if="$(eval '&quot;$(var composed)&quot; in (&quot;true&quot;, &quot;1&quot;) and &quot;$(var view)&quot; in (&quot;true&quot;, &quot;1&quot;)')"
          ros_args="-p controller_node:controller:=$(var controller) -p controller_node:use_sim_time:=true -p fusion_node:use_sim_time:=true -p sim_node:duration:=$(var duration) -p sim_node:flow:=$(var flow) -p &quot;sim_node:gridded.file:='$(var flow_file)'&quot; -p &quot;sim_node:wait_for_recorder:='$(eval '&quot;recorder&quot; if &quot;$(var record)&quot; != &quot;&quot; else &quot;&quot;')'&quot; -p sim_node:flow_view_period:=0.1 -p &quot;sim_node:wait_for:=['thrusters/command:1:0','scene/markers:1:0']&quot;">
      <param from="$(var config)"/>
    </node>
    <node pkg="ll_bringup" exec="sim_graph" on_exit="shutdown" if="$(eval '&quot;$(var composed)&quot; in (&quot;true&quot;, &quot;1&quot;) and &quot;$(var view)&quot; not in (&quot;true&quot;, &quot;1&quot;)')"
          ros_args="-p controller_node:controller:=$(var controller) -p controller_node:use_sim_time:=true -p fusion_node:use_sim_time:=true -p sim_node:duration:=$(var duration) -p sim_node:flow:=$(var flow) -p &quot;sim_node:gridded.file:='$(var flow_file)'&quot; -p &quot;sim_node:wait_for_recorder:='$(eval '&quot;recorder&quot; if &quot;$(var record)&quot; != &quot;&quot; else &quot;&quot;')'&quot; -p sim_node:flow_view_period:=0.0 -p &quot;sim_node:wait_for:=['thrusters/command:1:0']&quot;">
      <param from="$(var config)"/>
    </node>
    <!-- LL_EXECUTOR=events: rclpy's EventsExecutor for the lockstep's three hops (the lockstep in
         half the time of the single-threaded executor's, docs/benchmarks.md); the recorder has its own loop -->
    <node pkg="ll_fusion" exec="fusion_node" name="fusion_node" unless="$(var composed)">
      <env name="LL_EXECUTOR" value="events"/>
      <param from="$(var config)"/>
      <param name="use_sim_time" value="true"/>
    </node>
    <node pkg="ll_control" exec="controller_node" name="controller_node" unless="$(var composed)">
      <env name="LL_EXECUTOR" value="events"/>
      <param from="$(var config)"/>
      <param name="controller" value="$(var controller)"/>
      <param name="use_sim_time" value="true"/>
    </node>
    <node pkg="ll_viz" exec="live_view" name="live_view" if="$(var view)">
      <param name="serve" value="$(var serve)"/>
      <param name="port" value="$(var view_port)"/>
      <param name="use_sim_time" value="true"/>
    </node>
    <node pkg="ll_sim" exec="sim_node" name="sim_node" on_exit="shutdown" unless="$(var composed)">
      <env name="LL_EXECUTOR" value="events"/>
      <param from="$(var config)"/>
      <param name="duration" value="$(var duration)"/>
      <param name="flow" value="$(var flow)"/>
      <param name="gridded.file" value="$(var flow_file)"/>
      <!-- with the viewer: the flow about the hull on sim/flow, ten times a second of sim time -->
      <param name="flow_view_period" value="$(eval '0.1 if &quot;$(var view)&quot; in (&quot;true&quot;, &quot;1&quot;) else 0.0')"/>
      <!-- with the viewer: start once live_view is up (and, recording, once the recorder has matched its scene) -->
      <param name="wait_for" value="$(eval '&quot;thrusters/command:1:0,scene/markers:1:0&quot; if &quot;$(var view)&quot; in (&quot;true&quot;, &quot;1&quot;) else &quot;thrusters/command:1:0&quot;')" value-sep=","/>
      <!-- with a recorder: start once it has matched every writer on its own side (docs/decisions.md) -->
      <param name="wait_for_recorder" value="$(eval '&quot;recorder&quot; if &quot;$(var record)&quot; != &quot;&quot; else &quot;&quot;')"/>
    </node>
  </group>
</launch>
