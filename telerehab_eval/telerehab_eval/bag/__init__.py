"""rosbag2 bags of a run: write, open and check, read, repair. No ROS.

Everything goes through the rosbags library (rosbag2 writer and readers, typestore) and,
for the repair of an interrupted recording, the mcap library's stream reader; no file
format is written by hand here. One module per job, as rosbags splits its readers from
its writers:

- :mod:`.writer`: :class:`BagSink` writes raw CDR messages into a new bag (MCAP by
  default), in one file or split into pieces by duration or size; the recorder node
  writes from its subscription callbacks into it.
- :mod:`.pieces`: the files of a split bag, each piece's own metadata and the bag's
  metadata.yaml merged from them.
- :mod:`.lock`: the lock a writer holds while it writes (a bag being written is not a
  broken one).
- :mod:`.reader`: :class:`Bag` opens and checks a bag (rosbag2 folder with metadata.yaml,
  one file or several, or a bare .mcap/.db3 file), lists its topics and iterates decoded
  messages.
- :mod:`.repairer`: :func:`repair` rebuilds a complete bag from what its MCAP files hold
  up to their last complete chunk (a recorder killed with SIGKILL leaves no summary and
  no metadata.yaml).
- :mod:`.typestore`: the types (Jazzy + telerehab_msgs) and QoS records bags are written with.

Every failure is a :class:`BagError` (:mod:`.errors`) with a one-line message.
"""
from .errors import BagError
from .reader import Bag, TopicSummary
from .repairer import RepairResult, repair
from .typestore import DURATION_INFINITE_NS, make_qos, make_typestore
from .writer import BAG_VERSION, BagSink

__all__ = ["BagError", "BagSink", "Bag", "TopicSummary", "RepairResult", "make_typestore",
           "make_qos", "repair", "BAG_VERSION", "DURATION_INFINITE_NS"]
