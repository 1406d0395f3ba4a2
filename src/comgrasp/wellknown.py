"""Format constants of a comgrasp session: version, topics, types, metadata and attachment names,
and the suffixes of the trial tables made from sessions.

The analysis side imports this module without pulling in the recorder.
"""

from __future__ import annotations

from typing import Final

#: Version of the on-disk session format described in docs/session-format.md.
FORMAT_VERSION: Final = "1.0"

PROFILE: Final = "ros2"
MESSAGE_ENCODING: Final = "cdr"
SCHEMA_ENCODING: Final = "ros2msg"

# Topics -------------------------------------------------------------------------------------
TOPIC_TF: Final = "/tf"
TOPIC_TF_STATIC: Final = "/tf_static"
TOPIC_CLOUD_GRASP: Final = "/in_hand/grasp/points"  # D415 in-hand cloud right after closing
TOPIC_CLOUD_LIFT: Final = "/in_hand/lift/points"  # D415 in-hand cloud at the lift pose
TOPIC_CLOUD_SCENE: Final = "/scene/points"  # D455 scene cloud, once per episode
TOPIC_OBJECT_POSE: Final = "/object/pose"  # estimated object pose (perception)
TOPIC_OBJECT_POSE_TRUE: Final = "/object/pose_ground_truth"  # twin only
TOPIC_TRIAL_EVENT: Final = "/comgrasp/trial_event"
TOPIC_CANDIDATES: Final = "/comgrasp/candidates"
TOPIC_ACTION: Final = "/comgrasp/action"
TOPIC_OUTCOME: Final = "/comgrasp/outcome"
#: Scene perception of an episode, JSON in a std_msgs/String (latched: in each of its trials).
TOPIC_DETECTION: Final = "/comgrasp/detection"

#: Cloud topic of each in-hand phase, as used by ``Session.cloud(trial, phase)``.
CLOUD_TOPIC_BY_PHASE: Final = {
    "grasp": TOPIC_CLOUD_GRASP,
    "lift": TOPIC_CLOUD_LIFT,
    "scene": TOPIC_CLOUD_SCENE,
}

# Message types ------------------------------------------------------------------------------
TYPE_POINTCLOUD2: Final = "sensor_msgs/msg/PointCloud2"
TYPE_TFMESSAGE: Final = "tf2_msgs/msg/TFMessage"
TYPE_POSE_STAMPED: Final = "geometry_msgs/msg/PoseStamped"
TYPE_TRIAL_EVENT: Final = "comgrasp_msgs/msg/TrialEvent"
TYPE_CANDIDATE: Final = "comgrasp_msgs/msg/GraspCandidate"
TYPE_CANDIDATE_ARRAY: Final = "comgrasp_msgs/msg/GraspCandidateArray"
TYPE_ACTION: Final = "comgrasp_msgs/msg/GraspAction"
TYPE_OUTCOME: Final = "comgrasp_msgs/msg/GraspOutcome"
TYPE_STRING: Final = "std_msgs/msg/String"

TOPIC_TYPES: Final = {
    TOPIC_TF: TYPE_TFMESSAGE,
    TOPIC_TF_STATIC: TYPE_TFMESSAGE,
    TOPIC_CLOUD_GRASP: TYPE_POINTCLOUD2,
    TOPIC_CLOUD_LIFT: TYPE_POINTCLOUD2,
    TOPIC_CLOUD_SCENE: TYPE_POINTCLOUD2,
    TOPIC_OBJECT_POSE: TYPE_POSE_STAMPED,
    TOPIC_OBJECT_POSE_TRUE: TYPE_POSE_STAMPED,
    TOPIC_TRIAL_EVENT: TYPE_TRIAL_EVENT,
    TOPIC_CANDIDATES: TYPE_CANDIDATE_ARRAY,
    TOPIC_ACTION: TYPE_ACTION,
    TOPIC_OUTCOME: TYPE_OUTCOME,
    TOPIC_DETECTION: TYPE_STRING,
}

# Trial events -------------------------------------------------------------------------------
EVENT_EPISODE_BEGIN: Final = "episode_begin"
EVENT_TRIAL_BEGIN: Final = "trial_begin"
EVENT_GRASP_CLOSED: Final = "grasp_closed"
EVENT_LIFT_DONE: Final = "lift_done"
EVENT_TRIAL_END: Final = "trial_end"
EVENT_TRIAL_ABORTED: Final = "trial_aborted"
EVENT_EPISODE_END: Final = "episode_end"

PHASE_TRAIN: Final = "train"
PHASE_VALIDATE: Final = "validate"

STRATEGY_MAJOR_AXIS: Final = "major-axis"
STRATEGY_GRID: Final = "grid"
#: The chunk compressions a session's trial files may be written with.
COMPRESSIONS: Final = ("none", "lz4", "zstd")

# Frames -------------------------------------------------------------------------------------
FRAME_WORLD: Final = "world"
FRAME_BASE: Final = "link_base"
FRAME_EEF: Final = "link_eef"
FRAME_TCP: Final = "link_tcp"
FRAME_IN_HAND_OPTICAL: Final = "d415_color_optical_frame"
FRAME_SCENE_OPTICAL: Final = "d455_color_optical_frame"
FRAME_OBJECT: Final = "object"

# Session-level MCAP metadata records (each value a string; nested values are canonical JSON) --
METADATA_SESSION: Final = "comgrasp.session"  # format_version, software_version, session_id, ...
METADATA_CONFIG: Final = "comgrasp.config"  # every constant and seed
METADATA_CALIBRATION: Final = "comgrasp.calibration"  # robot and camera calibration
METADATA_OBJECT: Final = "comgrasp.object"  # object id, mass, CoM (ground truth for the twin)
METADATA_TRIAL: Final = "comgrasp.trial"  # per-file: episode, trial, phase of this file

#: Prefix of attachment names holding object meshes: ``mesh/<object_id>.stl``.
ATTACHMENT_MESH_PREFIX: Final = "mesh/"

# Trial tables ---------------------------------------------------------------------------------
#: Suffixes of the tables read like a session (``comgrasp trials``, ``replay stability``).
TABLE_SUFFIXES: Final = (".parquet", ".csv")
