# Live or final score of a run, published by the evaluation node.
std_msgs/Header header
string scenario
string controller
string strategy
string mode
uint32 seed
float64 duration_s          # simulated seconds covered by the score
bool final                  # true once the run's whole duration has been scored
uint64 rejected_samples     # samples the controller answered with zero torque (an input was
                            # rejected); scored with q_d,imp held, counted here
uint64 unscored_samples     # samples whose recorded signals were unusable (non-finite): not scored
JointScore[] joints
RegionScore[] regions      # per joint and region (empty: the evaluator scores no regions)
