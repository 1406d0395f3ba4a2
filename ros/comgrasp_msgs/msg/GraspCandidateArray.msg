# The candidate set of one trial (or episode); actions index into candidates.
std_msgs/Header header
string object_id
string strategy       # major-axis | grid
GraspCandidate[] candidates
