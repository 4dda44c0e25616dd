# Statistics of one stream of the delay channel.
std_msgs/Header header
string stream               # master_to_slave | slave_to_master
uint64 received
uint64 delivered
uint64 dropped_loss
uint64 dropped_late
uint64 clipped              # delays clipped to the configured bound
float64 delay_min_s
float64 delay_mean_s
float64 delay_max_s
float64 delay_last_s
