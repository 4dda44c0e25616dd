# Master motion as seen on the slave site (SPEC section 5, /slave/reference): the master's
# measured joint positions/velocities and the desired trajectory of one master sample,
# after the delay channel. header.stamp is the receiver's sample this message is for;
# `sent` is the master sample it carries (zero with empty arrays while nothing has arrived).
# Angles in rad, rates in rad/s, in `name` order.
std_msgs/Header header
builtin_interfaces/Time sent
string[] name
float64[] position            # q_sd  (delayed q_m)
float64[] velocity            # q_sd' (delayed q_m')
float64[] desired_position    # q_desL (delayed q_d)
