# Internal signals of one adaptive impedance controller step (ARII or RBFNN-I).
# All angles in rad, rates in rad/s, torques in N m. Arrays are per joint, in `name` order.
std_msgs/Header header
string controller                    # arii | rbfnn
string[] name
float64[] position_desired           # q_d
float64[] velocity_desired           # q_d'
float64[] acceleration_desired       # q_d''
float64[] position_impedance         # q_d,imp = q_d + q~_tau_net   (5.10)
float64[] velocity_impedance         # q_d,imp'                       (5.11)
float64[] impedance_error            # xi~ = q - q_d,imp             (5.13)
float64[] impedance_error_rate       # xi~'                           (5.14)
float64[] sliding_error              # r = xi~' + Lambda xi~          (5.19)
float64[] tau_net                    # net human torque fed to the impedance model
float64[] command_unsaturated        # u before saturation            (5.16)/(6.7)
float64[] command                    # u after saturation, sent to the plant
bool adapting                        # false once the adaptation period is over
bool saturated
bool fault
string fault_reason
bool rejected                        # an input of this sample was unusable: command zero,
                                     # the law not stepped, q_d,imp the last one (scored as such)
string rejected_reason
string[] estimate_names              # a1..a3 / m,c (ARII) or M_ij, C_ij network outputs (RBFNN-I)
float64[] estimates
