# Lab file of `comgrasp record --cell xarm --config xarm-lab.yaml --out SESSION_DIR`.
# docs/xarm-lab-guide.md explains each key; every key not marked "required" is optional.
# Units: mm and degrees where the arm's SDK uses them, metres for the calibrations.

arm:
  address: 192.168.1.208          # required; --arm ADDRESS overrides it
  connect_timeout_s: 5            # nothing answers within this: one line naming the address
  joint_speed_deg_s: 20           # caps (the xArm6 allows 180 deg/s, 1145 deg/s^2,
  joint_acc_deg_s2: 200           #   1000 mm/s, 50000 mm/s^2; more is refused)
  tcp_speed_mm_s: 50
  tcp_acc_mm_s2: 500
  lift_m: 0.10                    # the thesis's lift height
  home_deg: [0.0, -20.1, -43.0, 0.0, 63.0, 0.0]
  workspace_mm:                   # the TCP's box in link_base: outside is refused, not clipped
    - [150, 700]                  # x
    - [-400, 400]                 # y
    - [5, 600]                    # z (above the table top)
  joint_limits_deg:               # inside the arm's own; tighten for cables and fixtures
    - [-360, 360]
    - [-118, 120]
    - [-225, 11]
    - [-360, 360]
    - [-97, 180]
    - [-360, 360]

gripper:                          # the xArm gripper's own units: 0 closed .. 850 open
  open_pos: 850
  closed_pos: 0
  speed: 1500
  min_travel: 20                  # closing moves the jaws less than this: the gripper failed

cameras:
  in_hand:                        # required: the D415 on the wrist
    serial: "012345678901"        # or `recording: file.db3` to rehearse without a camera
    width: 424                    # the thesis's mode: min-Z 160 mm (seed, Fig. 5.1)
    height: 240
    fps: 30
    resolution: exact             # exact: refuse another mode | any: take the stream's own
    frame_timeout_ms: 2000        # no frame within this: the trial is aborted
    clip_distance_m: 0.30
  scene:                          # required: the D455 over the table
    serial: "123456789012"
    width: 848
    height: 480
    colour: true

calibration:                      # required; parent_from_child, metres, quaternion x y z w
  hand_eye:                       # link_tcp -> the in-hand camera's DEPTH optical frame
    translation: [0.07, 0.0, -0.19]
    rotation_xyzw: [0.0, 0.0, 0.0, 1.0]
    source: "easy_handeye2, Tsai-Lenz, 15 poses, 2026-12-01 (replace with yours)"
  scene_camera:                   # link_base -> the scene camera's DEPTH optical frame
    translation: [0.75, 0.0, 0.60]
    rotation_xyzw: [-0.6812, -0.6812, 0.1896, 0.1896]
    source: "ArUco board on the table, 2026-12-01 (replace with yours)"

object: bar_a_center              # required: the catalogue's name of what lies on the table
# object: {entry: my_part, filled: [left]}   # or an entry with the slots that hold a slug
# catalog: objects                 # the lab's catalogue folder (relative to this file; else
#                                  # $COMGRASP_OBJECTS, else the built-ins): comgrasp objects add

session:
  seed: 0
  strategy: major-axis            # major-axis | grid
  trials: 25                      # training trials per episode
  validate: 5                     # validation trials of a*
  episodes: 1
  compression: zstd

operator:
  replaces_object: true           # wait for Enter after each trial while the object is put back
