<?xml version="1.0"?>
<!-- A recorded run into a fresh fusion and controller: the replay publishes the bag's pressures
     , attitude (imu/data) and odometry on their recorded timeline with /clock; the new nodes' outputs go to their own
     topics, which a second recorder keeps when `record` is set.
       ros2 launch ll_bringup replay.launch.xml bag:=results/rise_ll/bag record:=replayed/bag -->
<launch>
  <arg name="bag" description="the recorded rosbag2 directory"/>
  <arg name="namespace" default="" description="namespace of the whole graph"/>
  <arg name="record" default="" description="bag directory for the new outputs; empty: no recording"/>
  <arg name="rate" default="1.0" description="replay speed as a multiple of real time"/>
  <arg name="controller" default="rise_ll" description="control law of the fresh controller"/>
  <arg name="config" default="$(find-pkg-share ll_bringup)/config/letter.yaml" description="run configuration"/>

  <group>
    <push-ros-namespace namespace="$(var namespace)"/>
    <node pkg="ll_recording" exec="recorder" name="recorder" if="$(eval '&quot;$(var record)&quot; != &quot;&quot;')">
      <param name="output" value="$(var record)"/>
      <param name="custom_data" value="controller=$(var controller);replay_of=$(var bag)" value-sep=";"/>
      <param name="use_sim_time" value="true"/>
    </node>
    <node pkg="ll_fusion" exec="fusion_node" name="fusion_node">
      <param from="$(var config)"/>
      <param name="use_sim_time" value="true"/>
    </node>
    <node pkg="ll_control" exec="controller_node" name="controller_node">
      <param from="$(var config)"/>
      <param name="controller" value="$(var controller)"/>
      <param name="use_sim_time" value="true"/>
    </node>
    <node pkg="ll_recording" exec="replay" name="replay" on_exit="shutdown">
      <param name="bag" value="$(var bag)"/>
      <param name="topics" value="/lateral_line/pressure,/imu/data,/odom" value-sep=","/>
      <param name="rate" value="$(var rate)"/>
      <!-- with a recorder, every replayed topic has two readers: wait for both -->
      <param name="min_subscribers" value="$(eval '2 if &quot;$(var record)&quot; != &quot;&quot; else 1')"/>
    </node>
  </group>
</launch>
