# The action chosen for one trial by the epsilon-greedy policy.
std_msgs/Header header
uint32 episode
uint32 trial
string phase          # train | validate
string state_key      # canonical text of the Q-table state
int32 action          # index into the trial's candidates
float64 epsilon
bool explored         # true when the choice was random
float64[] q_values    # Q(s, .) at the time of choice
