<?xml version="1.0"?>
<!--
  cob_mpc_base: the MPC base velocity controller, and optionally the simulated base.

    ros2 launch cob_mpc_base cob_mpc_base.launch.xml
    ros2 launch cob_mpc_base cob_mpc_base.launch.xml namespace:=base use_mock_plant:=true
    ros2 launch cob_mpc_base cob_mpc_base.launch.xml params_file:=/path/to/my_robot.yaml \
        cmd_vel_topic:=cmd_vel_smoothed joint_states_topic:=/joint_states

  Every topic is relative (it gets the namespace) unless a remap names an absolute one.
-->
<launch>
  <arg name="params_file" default="$(find-pkg-share cob_mpc_base)/config/cob3.yaml"
       description="ROS parameter file: a /** section (geometry, limits) and /**/mpc_controller, /**/mock_plant"/>
  <arg name="namespace" default="" description="Namespace of the nodes (e.g. base)"/>
  <arg name="controller" default="mpc_route"
       description="Controller: mpc_route, mpc, mpc_paper, pf or per_wheel (overrides the parameter file)"/>
  <arg name="use_mock_plant" default="false"
       description="Also start mock_plant, a simulated base that takes the controller's commands"/>
  <arg name="cmd_vel_topic" default="cmd_vel" description="Velocity command input (Twist)"/>
  <arg name="joint_states_topic" default="joint_states"
       description="Measured wheel joint states (sensor_msgs/JointState)"/>
  <arg name="joint_command_topic" default="joint_command"
       description="Joint command output (sensor_msgs/JointState, joint_state output modes)"/>
  <arg name="odom_topic" default="odom" description="Odometry output (nav_msgs/Odometry)"/>
  <arg name="emergency_stop_topic" default="emergency_stop"
       description="E-stop input (std_msgs/Bool, transient local)"/>

  <node pkg="cob_mpc_base" exec="mpc_controller" name="mpc_controller"
        namespace="$(var namespace)" output="screen">
    <param from="$(var params_file)"/>
    <param name="controller" value="$(var controller)"/>
    <remap from="cmd_vel" to="$(var cmd_vel_topic)"/>
    <remap from="joint_states" to="$(var joint_states_topic)"/>
    <remap from="joint_command" to="$(var joint_command_topic)"/>
    <remap from="odom" to="$(var odom_topic)"/>
    <remap from="emergency_stop" to="$(var emergency_stop_topic)"/>
  </node>

  <node pkg="cob_mpc_base" exec="mock_plant" name="mock_plant" if="$(var use_mock_plant)"
        namespace="$(var namespace)" output="screen">
    <param from="$(var params_file)"/>
    <remap from="joint_states" to="$(var joint_states_topic)"/>
    <remap from="joint_command" to="$(var joint_command_topic)"/>
  </node>
</launch>
