"""MCAP files: whole topics read into arrays and written from them, CDR-encoded ROS 2 messages, recovery.
"""

from armtrack.formats.mcap.reader import Recording, read_mcap
from armtrack.formats.mcap.writer import McapWriter, WriterSettings
from armtrack.formats.mcap.recover import recover

__all__ = ["Recording", "read_mcap", "McapWriter", "WriterSettings", "recover"]
