# One decision of the motion monitor (issue 15), made on a new fabric box while a transport
# executes: the rest of the plan re-predicted from the last L observed boxes and, when its
# predicted clearance falls below the margin, the predicted safest of a replanned tail, a
# controlled stop and going on.

string ACTION_CONTINUE=continue
string ACTION_REPLAN=replan
string ACTION_STOP=stop

# stamp = capture time of the camera frame the decision is based on; frame_id = base_link.
std_msgs/Header header
# Time of that frame since the start of the running trajectory [s].
float64 time_from_start
# Predicted minimum distance between the fabric OBBs and the obstacle(s) for the rest of
# the running trajectory [m] (+inf: no obstacle).
float64 predicted_min_distance
# Predicted minimum distance of the chosen action [m] (= predicted_min_distance to continue).
float64 chosen_min_distance
# Safety margin the predicted distances are compared with [m].
float64 margin
# ACTION_CONTINUE, ACTION_REPLAN (a new tail spliced in) or ACTION_STOP.
string action
# Why, in words: the alternatives weighed and their predicted minimum distances.
string reason
# Time from the camera frame's stamp to the tail or stop handed to the bridge (for
# ACTION_CONTINUE: to the decision) [s].
float64 latency
# Time since the start of the running trajectory at which the tail or stop begins [s]
# (ACTION_CONTINUE: 0).
float64 splice_time
