"""Session recording and replay as rosbag2 bags (MCAP storage, metadata v9), and offline reports.

Pure Python (no rclpy): `BagWriter` writes, `open_bag` reads and checks, `recover_bag` repairs a
bag whose recorder was killed, `format_info` / `make_report` describe it, `playback.play` times a
replay. The ROS shells are `ctr_teleop.record_node` and `ctr_teleop.play_node`; the CLI is `ctr-bag`.
"""

from .errors import BagError, IncompleteBagError
from .info import format_info
from .reader import Bag, BagInfo, RawMessage, open_bag
from .recover import RecoveryReport, recover_bag
from .writer import BagWriter, SplitPolicy

__all__ = ["Bag", "BagError", "BagInfo", "BagWriter", "IncompleteBagError", "RawMessage", "RecoveryReport",
           "SplitPolicy", "format_info", "open_bag", "recover_bag"]
