"""What a bag is written with: the typestore (Jazzy + telerehab_msgs) and QoS records."""
from __future__ import annotations

import os
import sys
from pathlib import Path

from rosbags.interfaces import (Qos, QosDurability, QosHistory, QosLiveliness, QosReliability,
                                QosTime)
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from .errors import BagError

__all__ = ["make_typestore", "make_qos", "DURATION_INFINITE_NS"]

DURATION_INFINITE_NS = 2**63 - 1       # RMW_DURATION_INFINITE as nanoseconds
_MSG_PACKAGE = "telerehab_msgs"


def _msg_dirs() -> list[Path]:
    """Folders that may hold the telerehab_msgs .msg files: the install prefixes
    (AMENT_PREFIX_PATH, this interpreter's prefix), then the source tree."""
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes.append(sys.prefix)
    dirs = [Path(p) / "share" / _MSG_PACKAGE / "msg" for p in prefixes]
    # <repo>/telerehab_eval/telerehab_eval/bag/typestore.py -> <repo>/telerehab_msgs/msg
    dirs.append(Path(__file__).resolve().parents[3] / _MSG_PACKAGE / "msg")
    return dirs


def make_typestore(msg_dir: str | Path | None = None):
    """The ROS 2 Jazzy typestore of rosbags plus the telerehab_msgs types, registered
    from their .msg files (so a bag embeds their full definitions)."""
    store = get_typestore(Stores.ROS2_JAZZY)
    candidates = [Path(msg_dir)] if msg_dir is not None else _msg_dirs()
    folder = next((d for d in candidates if any(d.glob("*.msg"))), None)
    if folder is None:
        raise BagError(f"cannot find the {_MSG_PACKAGE} .msg files (looked in "
                       f"{', '.join(str(d) for d in candidates)})")
    types: dict = {}
    for path in sorted(folder.glob("*.msg")):
        types.update(get_types_from_msg(path.read_text(), f"{_MSG_PACKAGE}/msg/{path.stem}"))
    store.register(types)
    return store


def _ns_time(ns: int | None) -> QosTime:
    ns = DURATION_INFINITE_NS if ns is None else int(ns)
    sec, nsec = divmod(ns, 1_000_000_000)
    return QosTime(sec, nsec)


def make_qos(history: int | str, depth: int, reliability: int | str, durability: int | str, *,
             deadline_ns: int | None = None, lifespan_ns: int | None = None,
             liveliness: int | str = "automatic", liveliness_lease_ns: int | None = None,
             avoid_ros_namespace_conventions: bool = False) -> Qos:
    """A rosbags QoS record (as written into the bag's offered_qos_profiles).

    Policies are the rmw enum values (rclpy's ``QoSProfile.history.value`` etc. are
    the same numbers) or their names ("keep_last", "reliable", "transient_local", ...);
    durations are nanoseconds, None meaning infinite.
    """
    def enum(cls, value):
        return cls(value) if isinstance(value, int) else cls[str(value).upper()]

    return Qos(enum(QosHistory, history), int(depth), enum(QosReliability, reliability),
               enum(QosDurability, durability), _ns_time(deadline_ns), _ns_time(lifespan_ns),
               enum(QosLiveliness, liveliness), _ns_time(liveliness_lease_ns),
               bool(avoid_ros_namespace_conventions))
