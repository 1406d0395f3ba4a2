# One SAFE/GRASP pose pair proposed by a candidate generator (seed 4.1), in link_base.
uint32 index
geometry_msgs/Pose safe
geometry_msgs/Pose grasp
float64 offset_m      # signed offset along the major axis from the mesh centroid (major-axis strategy)
int32 cell_i          # grid cell index along x of the object frame (-1 for major-axis)
int32 cell_j          # grid cell index along y of the object frame (-1 for major-axis)
int32 nx              # grid size along x (0 for major-axis)
int32 ny              # grid size along y (0 for major-axis)
float64 yaw_rad       # yaw of the object axis in world (the gripper is at RPY (pi, 0, pi + yaw))
bool is_valid
string invalid_reason # empty when valid: reach | ik_safe | ik_grasp | collision_table | collision_object | ...
