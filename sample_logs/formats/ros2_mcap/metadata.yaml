rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data: null
  duration:
    nanoseconds: 2999985772
  files:
  - duration:
      nanoseconds: 2999985772
    message_count: 6603
    path: ros2_mcap.mcap
    starting_time:
      nanoseconds_since_epoch: 1767225600000000000
  message_count: 6603
  relative_file_paths:
  - ros2_mcap.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 1767225600000000000
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 3001
    topic_metadata:
      name: /eps/column
      offered_qos_profiles: []
      serialization_format: cdr
      type: eps_msgs/msg/Column
      type_description_hash: 
        RIHS01_c23d28970676969a118224d69efbc997ec85ac6e35de9e4a4e555efe75f6f047
  - message_count: 3001
    topic_metadata:
      name: /eps/motor
      offered_qos_profiles: []
      serialization_format: cdr
      type: eps_msgs/msg/Motor
      type_description_hash: 
        RIHS01_7f7ae67e07a4b127bb8e9ee2b14c1d7c9e7e03730288e7118aaccfd5087dcad0
  - message_count: 601
    topic_metadata:
      name: /testbed/rack
      offered_qos_profiles: []
      serialization_format: cdr
      type: eps_msgs/msg/Rack
      type_description_hash: 
        RIHS01_6853013eb3ec786875a238162a24ee39fcae5b7ac594639faa6daf067d9791a3
  version: 9
