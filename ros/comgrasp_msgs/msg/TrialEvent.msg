# A boundary or milestone of one grasp-and-lift trial.
# event is one of: episode_begin, trial_begin, grasp_closed, lift_done, trial_end, trial_aborted, episode_end
std_msgs/Header header
uint32 episode
uint32 trial
string phase        # train | validate
string event
string detail       # free text, e.g. why a trial was aborted
