"""ROS 2 bags as recordings: a bag folder (metadata.yaml and its files, split or not), the mcap and
sqlite3 storages, and rosbag2's file and message compression.
"""

from armtrack.formats.bag.folder import BagInfo, is_bag_folder, read_bag_info
from armtrack.formats.bag.reader import read_bag

__all__ = ["BagInfo", "is_bag_folder", "read_bag", "read_bag_info"]
