# Messages of one site's topics forwarded in one message to the recorder of the other site
# (telerehab_eval record_relay, issue #20): every sample of those topics crosses the
# processes once per batch instead of once each.
std_msgs/Header header       # stamp: when the relay sent the batch (system clock); frame_id: run id
string source                # the relaying node
string[] topics              # topic of each message, in the order taken
int64[] receive_times        # when the relay took each message (system clock) [ns]
uint32[] sizes               # CDR size of each message [bytes]
uint8[] data                 # the messages' CDR bytes, one after another
