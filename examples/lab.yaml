# Lab file of `comgrasp record --ros2 --config lab.yaml --out SESSION_DIR`.
# Every key is optional; docs/ros2-lab-guide.md explains each one.

session:
  name: lab-bar-a                 # default: the name of the output directory
  config:                         # stored as the comgrasp.config record of every trial file
    seed: 0
    object_id: bar_a
    strategy: major-axis          # major-axis | grid
    reward: {r_drop: -1000.0, r_base: 35.0}
    qlearning: {alpha: 0.05, gamma: 0.95}
  object: {object_id: bar_a, mass_kg: 0.21}
  # or by catalogue entry (comgrasp objects add): the same object record a twin session has
  # object: {entry: bar_a_center, filled: [center]}
  # catalog: objects/             # the catalogue folder, relative to this file (or COMGRASP_OBJECTS)
  calibration: {tcp_from_camera: [0.0, 0.0, 0.05, 0.0, 0.0, 0.0, 1.0]}

compression: none                 # none | lz4 | zstd (inside the MCAP chunks); none keeps up
                                  # with two D415s on two cores, zstd not with one
max_cache_mb: 512                 # received or queued in the middleware, not yet written (the
                                  # large topics' queues reserved from it): beyond it clouds,
                                  # /tf and extra topics are dropped and named per trial; the
                                  # recorder's peak RSS stays under this + 300 MB
flush_interval_s: 0.5             # the open trial's .partial is flushed this often (SIGKILL)
# qos_overrides: qos.yaml         # {topic or role: {reliability, durability, depth}}, as
                                  # ros2 bag record --qos-profile-overrides-path reads

# role: lab topic, or {topic, reliability, durability, depth}; false = do not subscribe.
# Left out: the session topic name (e.g. /in_hand/grasp/points).
topics:
  tf: /tf
  tf_static: /tf_static                        # transient local, reliable
  cloud_grasp: /in_hand/grasp/points           # sensor data: best effort
  cloud_lift: /in_hand/lift/points
  cloud_scene: {topic: /scene/points, depth: 2}
  object_pose: /object/pose
  detection: /comgrasp/detection               # std_msgs/String (JSON)
  trial_event: /comgrasp/trial_event
  candidates: /comgrasp/candidates
  action: /comgrasp/action
  outcome: /comgrasp/outcome

# Topics beyond the roles, recorded as received into the trial open when they arrive:
# by name and/or regular expression (like ros2 bag record --topics / --regex).
topics_extra:
  names: [/joint_states]
  regex: "/in_hand/camera_info|/wrist_cam/.*"
  reliability: best_effort        # matches reliable and best-effort publishers
  depth: 100

trials:
  boundaries: events              # events: from the trial_event topic | rule: begin_on/end_on
  begin_on: cloud_grasp           # rule only: this role's message opens a trial
  end_on: outcome                 # rule only: this role's message closes it
  settle_s: 0.5                   # wait for messages stamped before the end that arrive late
  reorder_s: 0.5                  # hold each message this long, route them in stamp order
  assign: auto                    # auto | id | stamp: how actions/outcomes find their trial
  outcome_grace_s: 2.0            # a trial ended without its outcome waits this long for it
  idle_timeout_s: 30.0            # no trial-protocol message for this long: aborted
  phase: train                    # rule only: phase of the trials

ros:
  node_name: comgrasp_recorder
  domain_id: null                 # null: ROS_DOMAIN_ID of the environment
  discovery_s: 2.0                # wait this long for publishers before subscribing
