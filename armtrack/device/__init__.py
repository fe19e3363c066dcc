"""The sensor hardware: datasheet profiles, counts to SI, the device clock against the host's, sample timing,
and the devices capture speaks to (:mod:`armtrack.device.witmotion`, :mod:`armtrack.device.ximu3`).
"""

from armtrack.device.profiles import DeviceProfile, profile
from armtrack.device.wire_profile import WireProfile
from armtrack.device.host_clock import HostClock
from armtrack.device.timing import SampleTiming, sample_timing

__all__ = ["DeviceProfile", "profile", "WireProfile", "HostClock", "SampleTiming", "sample_timing"]
