# A joint-space torque vector and the role it plays in the graph.
# Torques are in N m (torque-like units on the 1-DOF QUBE testbed), one per joint,
# in the order of `name`. Sign convention (docs/design.md): a positive human torque
# resists positive joint motion, as tau_p in eq. (4.1).
std_msgs/Header header
string role         # patient | therapist | reflected | net | command
string[] name
float64[] torque
