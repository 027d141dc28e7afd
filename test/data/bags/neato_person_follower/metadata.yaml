rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data: null
  duration:
    nanoseconds: 27500087771
  files:
  - duration:
      nanoseconds: 27500087771
    message_count: 276
    path: neato_person_follower.db3
    starting_time:
      nanoseconds_since_epoch: 1758738609929426486
  message_count: 276
  relative_file_paths:
  - neato_person_follower.db3
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1758738609929426486
  storage_identifier: sqlite3
  topics_with_message_count:
  - message_count: 276
    topic_metadata:
      name: /cmd_vel
      offered_qos_profiles: []
      serialization_format: cdr
      type: geometry_msgs/msg/Twist
      type_description_hash: 
        RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a
  version: 9
