# What the trial measured and learned (seed 4.3, eq. 4.1 and 4.2).
std_msgs/Header header
uint32 episode
uint32 trial
int32 action
float64 delta_theta_deg   # signed pitch change, lift minus grasp, clipped to +-90 deg
float64 delta_z_m         # signed vertical residual dz
float64 theta_deg         # |delta_theta_deg|
float64 z_m               # |delta_z_m|
uint32 n_lift             # points in the lift cloud
bool valid                # candidate was valid and executed
bool drop
bool stable
string regime             # invalid | drop | stable | unstable
string flag               # why metrics could not be measured; empty when measured
float64 reward
float64 q_before
float64 q_after
geometry_msgs/Point grasp_axis_start   # stability axes in link_tcp
geometry_msgs/Point grasp_axis_end
geometry_msgs/Point lift_axis_start
geometry_msgs/Point lift_axis_end
