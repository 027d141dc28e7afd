# Care-O-bot 3 undercarriage: parameters of cob_mpc_base.
# The /** section is read by every node (geometry and limits, once); each node has its own,
# written /**/<node> so that it also applies to a node started in a namespace (-r __ns:=/base).
/**:
  ros__parameters:
    wheel_names: [fl, bl, br, fr]
    steer_joints: [fl_caster_rotation_joint, bl_caster_rotation_joint,
                   br_caster_rotation_joint, fr_caster_rotation_joint]
    drive_joints: [fl_caster_r_wheel_joint, bl_caster_r_wheel_joint,
                   br_caster_r_wheel_joint, fr_caster_r_wheel_joint]
    wheel_x: [0.235, -0.235, -0.235, 0.235]      # steering axes in base_link [m]
    wheel_y: [0.185, 0.185, -0.185, -0.185]
    wheel_radius: 0.075                          # [m]
    caster_offset: 0.022                         # e [m]
    coupling: 0.5                                # gearbox steer -> drive coupling
    d_max: 0.0                                   # 0: largest steering-axis distance (0.299 m)
    steer_lower: [-1.0e9, -1.0e9, -1.0e9, -1.0e9]  # steer joint limits [rad]; +-1e9: none
    steer_upper: [1.0e9, 1.0e9, 1.0e9, 1.0e9]
    max_steer_rate: 24.4                         # [rad/s]
    max_drive_rate: 12.267                       # [rad/s]
    max_steer_acc: 120.0                         # [rad/s^2]
    max_drive_acc: 25.0                          # [rad/s^2]
    period: 0.02                                 # control period [s]

/**/mpc_controller:
  ros__parameters:
    controller: mpc_route                        # mpc_route (default), mpc, mpc_paper, pf, per_wheel
    cmd_vel_timeout: 0.2                         # [s]

/**/mock_plant:
  ros__parameters:
    rate: 100.0                                  # [Hz]
    transport_delay: 0.01                        # [s]
    # command_interface: velocity or forward_controllers (default joint_state) for the other
    # kinds of driver, see `mock_plant --help`
