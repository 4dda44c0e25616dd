# Heartbeat of one site of a two-host run (issue #5, `telerehab site`): the start-up
# handshake (both sites must agree on scenario, testbed, joints, mode and the hash of the
# shared parameters), peer liveness, and a round-trip clock probe (NTP-style: the sender
# echoes the newest heartbeat it received from the peer and when it arrived).
std_msgs/Header header                 # stamp: the sender's wall clock (system time) at sending
string site                            # master | slave
string state                           # waiting | running | done | refused
string scenario
string testbed
uint32 joints
string mode                            # lockstep | realtime
string params_hash                     # sha256 prefix of the parameters both sites share
string reason                          # state refused: why, one line
uint64 seq
builtin_interfaces/Time echo_sent      # header.stamp of the peer's newest heartbeat (t1; 0: none yet)
builtin_interfaces/Time echo_received  # when that heartbeat arrived here, on this clock (t2)
