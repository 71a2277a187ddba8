# ros2_control controllers of a differential-drive robot that RemotePlant (transport = "ros2") and
# `wmr-cosim emulate-hardware --transport ros2` match (docs/hil.md, "Pointing RemotePlant at a
# ROS 2 robot"). Load it with the controller_manager of the robot's ros2_control node, e.g.
#   ros2 run controller_manager ros2_control_node --ros-args --params-file diff_drive_effort_controllers.yaml
#   ros2 run controller_manager spawner joint_state_broadcaster effort_controller
#
# The robot's URDF declares the two wheel joints with an effort command interface and position,
# velocity (and, with torque sensing, effort) state interfaces:
#   <ros2_control name="wmr" type="system">
#     <hardware><plugin>your_hardware/WheelsSystem</plugin></hardware>
#     <joint name="right_wheel_joint">
#       <command_interface name="effort"/>
#       <state_interface name="position"/> <state_interface name="velocity"/> <state_interface name="effort"/>
#     </joint>
#     <joint name="left_wheel_joint"> ... the same ... </joint>
#   </ros2_control>
#
# Topics (absolute names without a namespace; with one, e.g. /robot1, they move under it and the
# plant's ros_namespace says so):
#   /effort_controller/commands  std_msgs/Float64MultiArray  in:  [right, left] wheel torque, N m
#   /joint_states                sensor_msgs/JointState       out: position rad, velocity rad/s, effort N m
#   /odom                        nav_msgs/Odometry            out: pose of base_link (axle midpoint) in odom
# The pose is not a ros2_control controller's here: diff_drive_controller claims the wheels'
# *velocity* command interfaces, which the effort controller holds. Publish it from a state-only
# source instead: Gazebo's OdometryPublisher system (through ros_gz_bridge), robot_localization's
# EKF (remap /odometry/filtered to /odom), or a motion-capture node as geometry_msgs/PoseStamped
# (the plant's ros_pose_type = "pose_stamped", ros_pose_topic = its topic).

controller_manager:
  ros__parameters:
    update_rate: 1000   # Hz: one control period per co-simulation step of 1 ms

    joint_state_broadcaster:
      type: joint_state_broadcaster/JointStateBroadcaster

    effort_controller:
      type: effort_controllers/JointGroupEffortController

joint_state_broadcaster:
  ros__parameters:
    joints:
      - right_wheel_joint
      - left_wheel_joint
    interfaces:
      - position
      - velocity
      - effort

effort_controller:
  ros__parameters:
    # The order of the commands' data: RemotePlant's ros_joints (right, left).
    joints:
      - right_wheel_joint
      - left_wheel_joint
