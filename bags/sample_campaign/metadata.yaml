rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  duration:
    nanoseconds: 42200000000
  starting_time:
    nanoseconds_since_epoch: 1767225600000000000
  message_count: 265
  topics_with_message_count:
  - topic_metadata:
      name: /rps/kinematic_parameters
      type: rps_calib_msgs/msg/KinematicParameters
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 1
        reliability: reliable
        durability: transient_local
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_a525d0fb021bffa4b3e7ab6dca460fe158204dc974676d11b9389581842fc0d8
    message_count: 1
  - topic_metadata:
      name: /rps/measurements
      type: rps_calib_msgs/msg/Measurement
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 10
        reliability: reliable
        durability: volatile
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_4e6eb0a105e8cf2ce7892152c3239f0bda9ac84112d0db2cc3999279952328ec
    message_count: 21
  - topic_metadata:
      name: /joint_states
      type: sensor_msgs/msg/JointState
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 10
        reliability: reliable
        durability: volatile
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
    message_count: 201
  - topic_metadata:
      name: /rps/probe/contact
      type: std_msgs/msg/Bool
      serialization_format: cdr
      offered_qos_profiles:
      - history: keep_last
        depth: 10
        reliability: reliable
        durability: volatile
        deadline:
          sec: 9223372036
          nsec: 854775807
        lifespan:
          sec: 9223372036
          nsec: 854775807
        liveliness: automatic
        liveliness_lease_duration:
          sec: 9223372036
          nsec: 854775807
        avoid_ros_namespace_conventions: false
      type_description_hash: RIHS01_feb91e995ff9ebd09c0cb3d2aed18b11077585839fb5db80193b62d74528f6c9
    message_count: 42
  compression_format: ''
  compression_mode: ''
  relative_file_paths:
  - sample_campaign_0.mcap
  files:
  - path: sample_campaign_0.mcap
    starting_time:
      nanoseconds_since_epoch: 1767225600000000000
    duration:
      nanoseconds: 42200000000
    message_count: 265
  custom_data:
    campaign_ids: sample-0001
    machine: random machine, seed 7
    truth: sample_campaign.truth.yaml
    design: random, 20 poses, seed 11
    noise: gauss:0.2 mm, seed 13
    parameter_set_ids: nominal
    generator: bags/make_sample_bag.py
  ros_distro: jazzy
